import random
import struct
import zlib

import pytest

from firmware_host.head.protocol import (
    Cmd, Deframer, Frame, FrameError, FrameType, cobs_decode, cobs_encode, decode_frame, encode_frame,
)


@pytest.mark.parametrize("n", [0, 1, 2, 253, 254, 255, 256, 508, 600])
def test_cobs_round_trip_has_no_zero(n):
    rng = random.Random(n)
    for data in (bytes(n), bytes(rng.randrange(256) for _ in range(n)), b"\x01" * n):
        enc = cobs_encode(data)
        assert 0 not in enc
        assert cobs_decode(enc) == data


def test_cobs_reference_vectors():
    # vectors from the COBS paper / Wikipedia
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


def test_frame_layout_is_as_documented():
    wire = encode_frame(Frame(1, FrameType.REQUEST, 0x1234, Cmd.FIRE, b"\x03"))
    assert wire.endswith(b"\x00")
    body = cobs_decode(wire[:-1])
    assert body[:6] == bytes([1, 1, 0x34, 0x12, 0x11, 0x03])
    assert struct.unpack("<I", body[-4:])[0] == zlib.crc32(body[:-4])


def test_version_2_frames_carry_the_boot_id_after_cmd_except_identify():
    body = cobs_decode(encode_frame(Frame(2, FrameType.ACK, 0x0102, Cmd.FIRE, b"\xaa", 0xDEADBEEF))[:-1])
    assert body[:10] == bytes([2, 2, 0x02, 0x01, 0x11, 0xEF, 0xBE, 0xAD, 0xDE, 0xAA]) and len(body) == 14
    assert decode_frame(cobs_encode(body)) == Frame(2, FrameType.ACK, 0x0102, Cmd.FIRE, b"\xaa", 0xDEADBEEF)
    ident = cobs_decode(encode_frame(Frame(2, FrameType.REQUEST, 1, Cmd.IDENTIFY, b"", 0xDEADBEEF))[:-1])
    assert len(ident) == 9  # IDENTIFY keeps one layout in every version
    short = bytes([2, 2, 0, 0, 0x03, 1, 2])
    with pytest.raises(FrameError, match="no boot id"):
        decode_frame(cobs_encode(short + struct.pack("<I", zlib.crc32(short))))


def test_every_single_byte_error_is_detected():
    wire = encode_frame(Frame(1, FrameType.ACK, 7, Cmd.STATUS, bytes(range(40))))[:-1]
    for i in range(len(wire)):
        for flip in (0x01, 0x80, 0xFF):
            bad = bytearray(wire)
            bad[i] ^= flip
            with pytest.raises(FrameError):
                decode_frame(bytes(bad).replace(b"\x00", b""))


def test_deframer_splits_stream_and_reports_garbage():
    a = encode_frame(Frame(1, FrameType.REQUEST, 1, Cmd.IDENTIFY))
    b = encode_frame(Frame(1, FrameType.REQUEST, 2, Cmd.STATUS, b"xy"))
    d = Deframer()
    out = d.feed(a[:3]) + d.feed(a[3:] + b"\x05\x07\x00" + b)
    assert [type(x) for x in out] == [Frame, FrameError, Frame]
    assert out[0].seq == 1 and out[2].payload == b"xy"
