"""Wire format of the head MCU protocol (see ``docs/head_protocol.md``).

Pure functions over bytes, shared by the host (:mod:`.link`) and the emulated
firmware (:mod:`.emulator`) so both sides speak exactly one definition.

A frame on the wire is ``COBS(body) 0x00`` with::

    body = version:u8  type:u8  seq:u16le  cmd:u8  [boot_id:u32le]  payload  crc32:u32le

``boot_id`` is present in version 2 frames of every command but IDENTIFY
(whose frames keep one layout in every version). The CRC is CRC-32 (IEEE, as
``zlib.crc32`` and the STM32 CRC unit compute it) over everything before it.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "PROTOCOL_VERSIONS", "BOOT_ID_VERSIONS", "ILLUMINATION_VERSION", "MAX_PAYLOAD", "MAX_CHUNK", "Cmd", "FrameType", "ErrorCode", "Fault",
    "Frame", "FrameError", "encode_frame", "decode_frame", "cobs_encode", "cobs_decode",
    "Deframer", "pack_str", "unpack_str", "has_boot_id",
]

#: Protocol versions this host implementation speaks (inclusive range).
PROTOCOL_VERSIONS = (2, 3)
#: Versions whose frames (IDENTIFY's excepted) carry the boot id after ``cmd``.
BOOT_ID_VERSIONS = frozenset({2, 3})
#: The first version whose FIRE ``flags`` bit 1 lights the head's illumination (docs/head_protocol.md).
ILLUMINATION_VERSION = 3
#: Largest payload either side sends; firmware buffers are sized for it.
MAX_PAYLOAD = 512
#: Profile bytes one PROFILE_WRITE can carry: its payload is kind u8, slot u8, offset u32le, then the bytes.
MAX_CHUNK = MAX_PAYLOAD - 6
_HEADER = struct.Struct("<BBHB")


class FrameType(IntEnum):
    REQUEST = 0x01
    ACK = 0x02
    NAK = 0x03


class Cmd(IntEnum):
    IDENTIFY = 0x01
    HEARTBEAT = 0x02
    STATUS = 0x03
    LASER = 0x10
    FIRE = 0x11
    PROFILE_BEGIN = 0x20
    PROFILE_WRITE = 0x21
    PROFILE_READ = 0x22
    PROFILE_COMMIT = 0x23
    PROFILE_ACTIVATE = 0x24
    PROFILE_LIST = 0x25


class ErrorCode(IntEnum):
    """NAK codes; the NAK payload is ``code:u8`` followed by a UTF-8 message."""

    FRAME = 0x01        # undecodable frame (bad COBS/CRC/length): retransmit now
    VERSION = 0x02      # frame version not supported
    UNKNOWN_CMD = 0x03
    BAD_ARG = 0x04      # payload length or value out of range
    INTERLOCK = 0x05    # laser refused: interlock open
    OVERTEMP = 0x06     # laser refused: head too hot
    NO_SESSION = 0x07   # profile write/commit without a BEGIN (e.g. after a reset)
    FLASH = 0x08        # flash write failed
    VERIFY = 0x09       # CRC of the written data does not match BEGIN
    SIGNATURE = 0x0A    # signature missing, unknown key or wrong
    SLOT = 0x0B         # slot empty or invalid
    BOOT = 0x0C         # request addressed to another boot id (the head reset since): not executed


class Fault(IntEnum):
    """Last fault the firmware recorded (STATUS)."""

    NONE = 0
    POWER_ON = 1
    INTERLOCK_OPENED = 2
    HEARTBEAT_LOST = 3
    LASER_TIMEOUT = 4
    OVERTEMP = 5
    RESET = 6


def has_boot_id(version: int, cmd: int) -> bool:
    return version in BOOT_ID_VERSIONS and cmd != Cmd.IDENTIFY


class FrameError(ValueError):
    """Bytes that are not a valid frame (bad COBS, length or CRC)."""


@dataclass(frozen=True)
class Frame:
    version: int
    type: FrameType
    seq: int
    cmd: int
    payload: bytes = b""
    boot_id: int = 0   # 0: the frame carries none (IDENTIFY, version 1) or the host knows none yet


def cobs_encode(data: bytes) -> bytes:
    # COBS is a dozen lines; not worth a dependency. Output has no zero byte.
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n or 0 in data[i + 1:end]:
            raise FrameError("bad COBS block")
        out += data[i + 1:end]
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(frame: Frame) -> bytes:
    if len(frame.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds {MAX_PAYLOAD}")
    body = _HEADER.pack(frame.version, frame.type, frame.seq & 0xFFFF, frame.cmd)
    if has_boot_id(frame.version, frame.cmd):
        body += struct.pack("<I", frame.boot_id)
    body += frame.payload
    body += struct.pack("<I", zlib.crc32(body))
    return cobs_encode(body) + b"\x00"


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame without its trailing delimiter; raise :class:`FrameError`."""
    body = cobs_decode(encoded)
    if len(body) < _HEADER.size + 4 or len(body) > _HEADER.size + 4 + MAX_PAYLOAD + 4:
        raise FrameError(f"bad frame length {len(body)}")
    (crc,) = struct.unpack_from("<I", body, len(body) - 4)
    if zlib.crc32(body[:-4]) != crc:
        raise FrameError("CRC mismatch")
    version, ftype, seq, cmd = _HEADER.unpack_from(body)
    try:
        ftype = FrameType(ftype)
    except ValueError:
        raise FrameError(f"unknown frame type {ftype}") from None
    start, boot_id = _HEADER.size, 0
    if has_boot_id(version, cmd):
        if len(body) < _HEADER.size + 4 + 4:
            raise FrameError(f"bad frame length {len(body)}: no boot id")
        (boot_id,) = struct.unpack_from("<I", body, start)
        start += 4
    payload = bytes(body[start:-4])
    if len(payload) > MAX_PAYLOAD:
        raise FrameError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return Frame(version, ftype, seq, cmd, payload, boot_id)


class Deframer:
    """Splits a byte stream at zero delimiters; yields ``Frame`` or ``FrameError``."""

    def __init__(self, max_len: int = 2 * (MAX_PAYLOAD + 20)):
        self._buf = bytearray()
        self._max = max_len

    def feed(self, data: bytes) -> list[Frame | FrameError]:
        out: list[Frame | FrameError] = []
        for b in data:
            if b == 0:
                if self._buf:
                    try:
                        out.append(decode_frame(bytes(self._buf)))
                    except FrameError as exc:
                        out.append(exc)
                    self._buf.clear()
            elif len(self._buf) < self._max:
                self._buf.append(b)
        return out


def pack_str(text: str) -> bytes:
    raw = text.encode("utf-8")[:255]
    return bytes([len(raw)]) + raw


def unpack_str(data: bytes, offset: int) -> tuple[str, int]:
    n = data[offset]
    end = offset + 1 + n
    if end > len(data):
        raise FrameError("truncated string")
    return data[offset + 1:end].decode("utf-8", "replace"), end
