"""Property tests of every decoder of outside bytes in firmware_host (issue 17, part 5).

- the head link: COBS, the frame decoder (lengths, CRC, boot id), the stream
  deframer, and the host's parsers of every answer payload (IDENTIFY, STATUS,
  FIRE, NAK, PROFILE_BEGIN / READ / LIST), the latter through the real
  pseudo-terminal transport against the emulated firmware answering what
  Hypothesis chooses; the firmware's profile store under any request sequence;
- DFU: firmware images (``parse_image`` / ``check_image``), the bootloader's
  own check of what was downloaded, the functional descriptor, GETSTATUS
  answers;
- signed profiles: the signature line, the schemas on bytes, and flashing.

Every input must end in the documented outcome (a frame or ``FrameError``;
``HeadError`` / ``FlashError`` from the host; ``ImageError``, a refusal reason,
``StoreError``, ``ValueError`` for the descriptor, ``DfuError``;
``SignatureError``, ``SchemaError``), never another exception or a hang (a
hang shows as this file not finishing; no wall-clock deadline, the machine is
shared), and never a half-written store: the active profile or firmware stays
what it was or becomes the new one entirely.

Quick by default; ``SCANHEAD_FUZZ_EXAMPLES=N`` sets the examples per property
(the long run: ``SCANHEAD_FUZZ_EXAMPLES=20000 pytest tests/fuzz/test_head_fuzz.py
--hypothesis-show-statistics``).
"""
from __future__ import annotations

import os
import struct
import zlib

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from firmware_host.dfu import DfuError, DfuRefused, DfuUpdater, ImageError, build_image, check_image, parse_image
from firmware_host.dfu.protocol import Functional, State, Status
from firmware_host.flash import Kind, StoreError
from firmware_host.head import HeadEmulator, HeadError, HeadLink
from firmware_host.head.protocol import (
    MAX_PAYLOAD, Cmd, Deframer, Frame, FrameError, FrameType, cobs_decode, cobs_encode, decode_frame,
    encode_frame, has_boot_id,
)
from firmware_host.profiles.flashing import FlashError, flash_profile, list_slots, pull_profile
from firmware_host.profiles.schemas import parse_profile
from firmware_host.profiles.signing import (
    SignatureError, load_private_key, load_public_keys, sign_profile, split_signed, verify_profile,
)
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

EXAMPLES = int(os.environ.get("SCANHEAD_FUZZ_EXAMPLES", "0"))
KEYS = profiles_dir() / "keys"
TRUSTED = load_public_keys(KEYS)
KEY = load_private_key(KEYS / "TEST-KEY-NOT-SECRET.pem")
HWID = "scanhead-r2"
SOURCES = {
    "family": (profiles_dir() / "families" / "endmill-2f-d20.toml").read_bytes(),
    "head": (profiles_dir() / "heads" / "EMU-0001.toml").read_bytes(),
}
SIGNED = {kind: sign_profile(data, KEY) for kind, data in SOURCES.items()}
D12 = sign_profile((profiles_dir() / "families" / "endmill-4f-d12.toml").read_bytes(), KEY)
D20 = SIGNED["family"]


def fuzz(quick: int):
    return settings(max_examples=EXAMPLES or quick, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def mutations(max_at: int, values=st.binary(min_size=1, max_size=4)):
    return st.lists(st.tuples(st.sampled_from(["flip", "insert", "delete", "truncate"]), st.integers(0, max_at),
                              values), min_size=1, max_size=4)


def mutate(data: bytes, ops) -> bytes:
    """``data`` with each ``(op, at, value)`` applied: flip xors ``value[0]`` in, insert puts
    ``value`` in, delete removes ``len(value)`` bytes, truncate cuts at ``at``."""
    b = bytearray(data)
    for op, at, value in ops:
        i = at % (len(b) + 1)
        if op == "flip" and i < len(b):
            b[i] ^= value[0] or 1
        elif op == "insert":
            b[i:i] = value
        elif op == "delete":
            del b[i:i + len(value)]
        elif op == "truncate":
            del b[i:]
    return bytes(b)

frames = st.builds(
    Frame,
    version=st.integers(0, 255),
    type=st.sampled_from(FrameType),
    seq=st.integers(0, 0xFFFF),
    cmd=st.one_of(st.sampled_from(Cmd), st.integers(0, 255)),
    payload=st.binary(max_size=MAX_PAYLOAD),
    boot_id=st.integers(1, 0xFFFFFFFF),
)


def as_decoded(frame: Frame) -> Frame:
    """What a receiver gets from ``frame``: no boot id where the layout has none."""
    return frame if has_boot_id(frame.version, frame.cmd) else Frame(*[getattr(frame, f) for f in (
        "version", "type", "seq", "cmd", "payload")])


# -- COBS and frames -------------------------------------------------------------
@fuzz(300)
@given(st.binary(max_size=2000))
@example(bytes(254))
@example(bytes(range(1, 255)) * 2)
def test_cobs_round_trip(data):
    enc = cobs_encode(data)
    assert 0 not in enc and cobs_decode(enc) == data


@fuzz(300)
@given(st.binary(max_size=1200))
def test_cobs_decode_takes_any_bytes(data):
    try:
        cobs_decode(data)
    except FrameError:
        pass


@fuzz(300)
@given(frames)
def test_frame_round_trip(frame):
    wire = encode_frame(frame)
    assert wire.endswith(b"\x00") and 0 not in wire[:-1]
    assert decode_frame(wire[:-1]) == as_decoded(frame)


@fuzz(500)
@given(st.binary(max_size=1200))
@example(b"")
@example(cobs_encode(bytes([2, 2, 0, 0, 3, 1, 2]) + struct.pack("<I", zlib.crc32(bytes([2, 2, 0, 0, 3, 1, 2])))))
def test_decode_frame_takes_any_bytes(data):
    try:
        frame = decode_frame(data)
    except FrameError:
        return
    assert isinstance(frame.type, FrameType) and len(frame.payload) <= MAX_PAYLOAD


@fuzz(500)
@given(frames, mutations(600))
def test_a_mutated_frame_is_refused_or_unchanged(frame, ops):
    wire = encode_frame(frame)[:-1]
    bad = mutate(wire, ops)
    try:
        got = decode_frame(bad)
    except FrameError:
        return
    # CRC-32 lets a changed frame through with odds of 2^-32; COBS has non-canonical spellings of one body
    assert got == as_decoded(frame)


@fuzz(200)
@given(st.lists(st.tuples(st.binary(max_size=3000), frames), max_size=6),
       st.lists(st.integers(0, 20_000), max_size=12))
def test_the_deframer_finds_every_frame_in_noise_whatever_the_split(items, cuts):
    stream = b"".join(noise.replace(b"\x00", b"") + b"\x00" + encode_frame(f) for noise, f in items)
    whole = Deframer().feed(stream)
    d, parts, last = Deframer(), [], 0
    for cut in sorted(c % (len(stream) + 1) for c in cuts) + [len(stream)]:
        parts += d.feed(stream[last:cut])
        last = cut
    assert [x for x in parts if isinstance(x, Frame)] == [as_decoded(f) for _, f in items]
    assert [type(x) for x in parts] == [type(x) for x in whole]
    assert all(isinstance(x, (Frame, FrameError)) for x in parts)


# -- the host's parsers, through the pseudo-terminal ------------------------------
@pytest.fixture(scope="module")
def pty_head(tmp_path_factory):
    emu = HeadEmulator(tmp_path_factory.mktemp("fuzz") / "flash.bin")
    path = emu.start()
    link = HeadLink(path, heartbeat_period_s=0)
    yield emu, link, path
    link.close()
    emu.close()


def resync(emu: HeadEmulator, link: HeadLink) -> None:
    """Real answers again, and the link on the head's boot id (a fuzzed IDENTIFY may have moved it)."""
    for cmd in Cmd:
        emu.replace_answer(cmd, None)
    for _ in range(3):
        try:
            link.status()
            return
        except HeadError:
            continue
    raise AssertionError("link did not recover")


@fuzz(60)
@given(st.binary(max_size=600))
@example(b"\x01\x02\x03")                     # noise without a delimiter: glued to the answer
@example(b"\x00" * 50)                        # empty frames
@example(bytes(range(1, 256)) * 5)            # longer than any frame, no delimiter
def test_the_host_takes_its_answer_behind_any_line_noise(pty_head, noise):
    emu, link, _ = pty_head
    emu.inject("tx", noise=noise)
    assert link.status().boot_id == link.identity.boot_id


answers = st.one_of(st.binary(max_size=MAX_PAYLOAD),
                    st.binary(min_size=13, max_size=40).map(lambda b: bytes([2, 2]) + b))  # IDENTIFY-like


@fuzz(150)
@given(answers, st.booleans())
@example(b"\x02\x02\x01\x00\x00\xf4\x01\x00\x01\x01\x00\x00\x00\x01", False)  # strings cut short
def test_any_identify_answer(pty_head, payload, nak):
    emu, _, path = pty_head
    emu.replace_answer(Cmd.IDENTIFY, payload, nak)
    try:
        HeadLink(path, timeout_s=0.05, retries=1, heartbeat_period_s=0).close()
    except HeadError:
        pass
    finally:
        emu.replace_answer(Cmd.IDENTIFY, None)


CALLS = {
    Cmd.STATUS: lambda link: link.status(),
    Cmd.FIRE: lambda link: link.fire(1, 100, strobe=False),
    Cmd.HEARTBEAT: lambda link: link.request(Cmd.HEARTBEAT),
    Cmd.PROFILE_LIST: lambda link: list_slots(link),
    Cmd.PROFILE_READ: lambda link: pull_profile(link, "family"),
    Cmd.PROFILE_BEGIN: lambda link: flash_profile(link, "family", D20, TRUSTED),
}


@fuzz(300)
@given(st.sampled_from(sorted(CALLS)), st.binary(max_size=MAX_PAYLOAD), st.booleans())
@example(Cmd.PROFILE_LIST, bytes(12), False)                   # kind 0: no such kind
@example(Cmd.PROFILE_LIST, bytes([1, 2, 0, 0]) + bytes(8), False)  # slot 2
@example(Cmd.PROFILE_LIST, bytes([1, 0, 7, 0]) + bytes(8), False)  # state 7
@example(Cmd.PROFILE_LIST, bytes(5), False)                    # not whole entries
@example(Cmd.PROFILE_READ, b"", False)                         # a READ answered with nothing: no endless loop
@example(Cmd.PROFILE_BEGIN, b"\x00", False)                    # BEGIN answered short
@example(Cmd.FIRE, b"", True)                                  # NAK without a code
@example(Cmd.FIRE, b"\x06\x01", True)                          # OVERTEMP without its temperatures
def test_any_answer_payload(pty_head, cmd, payload, nak):
    emu, link, _ = pty_head
    if cmd is Cmd.PROFILE_READ:
        emu.replace_answer(Cmd.PROFILE_LIST, _VALID_LIST)      # a valid profile, to make pull_profile read
    emu.replace_answer(cmd, payload, nak)
    try:
        CALLS[cmd](link)
    except (HeadError, FlashError):
        pass
    finally:
        resync(emu, link)


_VALID_LIST = b"".join(struct.pack("<BBBBII", kind, slot, 1 if (kind, slot) == (1, 0) else 0,
                                   (kind, slot) == (1, 0), 300 if (kind, slot) == (1, 0) else 0, 0x1234)
                       for kind in (1, 2, 3) for slot in (0, 1))


# -- the firmware's profile store: no request sequence leaves it half-written ------

requests = st.one_of(
    st.tuples(st.just(Cmd.PROFILE_BEGIN), st.builds(lambda k, n, c: struct.pack("<BII", k, n, c),
              st.integers(0, 4), st.one_of(st.integers(0, 40_000), st.integers(0, 0xFFFFFFFF)),
              st.integers(0, 0xFFFFFFFF))),
    st.tuples(st.just(Cmd.PROFILE_WRITE), st.builds(lambda k, s, o, d: struct.pack("<BBI", k, s, o) + d,
              st.integers(0, 4), st.integers(0, 2), st.integers(0, 40_000), st.binary(max_size=300))),
    st.tuples(st.just(Cmd.PROFILE_COMMIT), st.builds(lambda k, s: struct.pack("<BB", k, s),
              st.integers(0, 4), st.integers(0, 2))),
    st.tuples(st.just(Cmd.PROFILE_ACTIVATE), st.builds(lambda k, s: struct.pack("<BB", k, s),
              st.integers(0, 4), st.integers(0, 2))),
    st.tuples(st.just(Cmd.PROFILE_READ), st.builds(lambda k, s, o, n: struct.pack("<BBIH", k, s, o, n),
              st.integers(0, 4), st.integers(0, 2), st.integers(0, 40_000), st.integers(0, 600))),
    st.tuples(st.sampled_from([Cmd.PROFILE_BEGIN, Cmd.PROFILE_WRITE, Cmd.PROFILE_COMMIT]),
              st.binary(max_size=20)),  # any length
)


@fuzz(60)
@given(st.lists(requests, max_size=8))
def test_no_profile_request_sequence_breaks_the_active_profile(tmp_path_factory, seq):
    emu = HeadEmulator(tmp_path_factory.mktemp("store") / "flash.bin", trusted_keys=TRUSTED)
    try:
        emu.store.erase(Kind.FAMILY, 0, 0, len(D20))
        emu.store.write(Kind.FAMILY, 0, 0, D20)
        emu.store.commit(Kind.FAMILY, 0, len(D20), zlib.crc32(D20))
        emu.store.activate(Kind.FAMILY, 0)
        with HeadLink(emu.start(), timeout_s=0.2, heartbeat_period_s=0) as link:
            for cmd, payload in seq:
                try:
                    link.request(cmd, payload)
                except HeadError as exc:
                    assert hasattr(exc, "code"), exc  # a NAK, never a head that stopped answering
            assert emu.store.active_data(Kind.FAMILY) == D20
            for e in list_slots(link):  # every slot the head calls valid holds signed, intact data
                assert e.state.name != "VALID" or (e.kind, e.slot) == ("family", "A")
    finally:
        emu.close()


# -- DFU ------------------------------------------------------------------------------
IMAGE = build_image(bytes(i * 7 % 251 for i in range(3000)), HWID, (2, 0, 0), KEY)
NEWER = build_image(bytes(i * 5 % 241 for i in range(2500)), HWID, (3, 0, 0), KEY)



header = st.builds(lambda magic, fmt, hwid, ver, n, crc, rest: struct.pack(
    "<4sHH16sHHHHII", magic, fmt, 0, hwid, *ver, 0, n, crc) + rest,
    st.sampled_from([b"SHFW", b"SHFX"]), st.integers(0, 3), st.binary(max_size=16),
    st.tuples(*[st.integers(0, 0xFFFF)] * 3), st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF),
    st.binary(max_size=300))


@fuzz(500)
@given(st.one_of(st.binary(max_size=400), header))
@example(b"SHFW" + bytes(108))                          # a well-formed empty payload, all-zero trailer
@example(IMAGE[:40] + b"\xff" * (len(IMAGE) - 40))      # header right, the rest erased flash
def test_parse_image_takes_any_bytes(data):
    try:
        image = parse_image(data)
    except ImageError:
        return
    assert len(image.signature) == 64 and len(image.key_id) == 16
    assert check_image(data, TRUSTED, HWID) is not None  # nothing here is signed by a trusted key


@fuzz(500)
@given(mutations(len(IMAGE) + 10))
def test_a_mutated_image_is_refused(ops):
    bad = mutate(IMAGE, ops)
    reason = check_image(bad, TRUSTED, HWID)
    assert (reason is None) == (bad == IMAGE), reason


@pytest.fixture(scope="module")
def dfu_head(tmp_path_factory):
    emu = HeadEmulator(tmp_path_factory.mktemp("dfu") / "flash.bin", trusted_keys=TRUSTED)
    DfuUpdater(emu.usb, TRUSTED, HWID).update(IMAGE)
    yield emu
    emu.close()


def installed(emu: HeadEmulator) -> bytes | None:
    return emu.store.active_data(Kind.FIRMWARE)


@fuzz(150)
@given(mutations(len(IMAGE) + 10))
def test_the_host_refuses_a_mutated_image_before_touching_the_device(dfu_head, ops):
    bad = mutate(IMAGE, ops)
    before = len(dfu_head.usb.requests)
    if bad == IMAGE:
        return
    with pytest.raises(DfuRefused):
        DfuUpdater(dfu_head.usb, TRUSTED, HWID).update(bad)
    assert len(dfu_head.usb.requests) == before and installed(dfu_head) == IMAGE


@fuzz(150)
@given(mutations(len(IMAGE) + 10))
def test_the_bootloader_refuses_a_mutated_image_and_keeps_the_active_one(dfu_head, ops):
    # what a host that skipped its own check would download: the bootloader's commit is the last word
    bad = mutate(IMAGE, ops)
    store = dfu_head.store
    slot = store.inactive_slot(Kind.FIRMWARE)
    try:
        store.erase(Kind.FIRMWARE, slot, 0, max(len(bad), 1))
        store.write(Kind.FIRMWARE, slot, 0, bad)
        store.commit(Kind.FIRMWARE, slot, len(bad), zlib.crc32(bad))
    except StoreError as exc:
        assert exc.reason in ("BAD_ARG", "SIGNATURE"), exc
    else:
        assert bad == IMAGE
    assert installed(dfu_head) == IMAGE
    assert bad == IMAGE or store.slot_info(Kind.FIRMWARE, slot).state.name != "VALID"


@fuzz(300)
@given(st.binary(max_size=40))
@example(bytes([9, 0x21, 0x01, 0, 0, 0, 0, 0x10, 0x01]))   # wTransferSize 0: blocks of nothing
def test_the_functional_descriptor_parser_takes_any_bytes(extra):
    try:
        f = Functional.find(extra)
    except ValueError:
        return
    assert f.transfer_size >= 1


@fuzz(80)
@given(st.binary(max_size=8), st.booleans())
@example(bytes([Status.OK, 0, 0, 0, State.DFU_DNBUSY, 0]), False)          # busy forever, poll 0 ms
@example(bytes([Status.OK, 0xFF, 0xFF, 0xFF, State.DFU_DNBUSY, 0]), False)  # busy, poll 4.6 h
def test_any_getstatus_answer_ends_in_dfu_error_and_a_whole_firmware(tmp_path_factory, status, newer):
    emu = HeadEmulator(tmp_path_factory.mktemp("status") / "flash.bin", trusted_keys=TRUSTED)
    try:
        DfuUpdater(emu.usb, TRUSTED, HWID).update(IMAGE)
        emu.usb.poll_ms = 0  # never busy itself: only the answers say it is
        emu.usb.status_answer = status
        image = NEWER if newer else IMAGE
        try:
            DfuUpdater(emu.usb, TRUSTED, HWID, sleep=lambda s: None, reconnect_s=0, busy_limit_s=1).update(image)
        except DfuError:
            pass
        emu.usb.status_answer = None
        assert installed(emu) in (IMAGE, image)
    finally:
        emu.close()


# -- signed profiles ----------------------------------------------------------------
# insertions of TOML-ish and signature-ish text hit the parsers' branches more often than random bytes
snippets = st.one_of(st.binary(min_size=1, max_size=8), st.sampled_from([
    b"\n", b"=", b"[", b"]", b'"', b"\\u0000", b"nan", b"inf", b"-", b"1e400", b"9" * 40, b"[[x]]\n", b"\xff",
    b"\n# scanhead-signature: ed25519 key=0123456789abcdef sig=AAAA\n", b"{a = 1}", b"'''", b"\r\n", b"#",
]))
text_mutations = mutations(5000, snippets)


@fuzz(400)
@given(st.binary(max_size=400))
@example(b"x\n# scanhead-signature: ed25519 key=0123456789abcdef sig=!!!!\n")
@example(b"x\n# scanhead-signature: ed25519 key=0123456789abcdef sig=AAA\n")   # bad base64 padding
def test_any_bytes_are_unsigned_or_wrongly_signed(data):
    with pytest.raises(SignatureError):
        verify_profile(data, TRUSTED)


@fuzz(400)
@given(st.sampled_from(sorted(SIGNED)), text_mutations)
def test_a_mutated_signed_profile_is_refused_or_says_the_same(kind, ops):
    good = SIGNED[kind]
    bad = mutate(good, ops)
    try:
        body = verify_profile(bad, TRUSTED)
    except SignatureError:
        return
    assert body == split_signed(good)[0]  # only the line's spelling changed (e.g. base64 padding bits)


@fuzz(250)
@given(st.sampled_from(["family", "head", "drive", "rig"]), st.one_of(st.binary(max_size=300), st.sampled_from(
    sorted(SOURCES)).flatmap(lambda k: text_mutations.map(lambda ops, k=k: mutate(SOURCES[k], ops)))))
@example("family", b"[scan]\nstep_deg = nan\n")
@example("head", b"[cameras]\nc = 1\n")
def test_parse_profile_takes_any_bytes(kind, data):
    try:
        parse_profile(kind, data, "<fuzz>")
    except SchemaError as exc:
        assert str(exc).startswith("<fuzz>: ") and "\n" not in str(exc)


@pytest.fixture(scope="module")
def profile_head(tmp_path_factory):
    emu = HeadEmulator(tmp_path_factory.mktemp("profiles") / "flash.bin", trusted_keys=TRUSTED)
    link = HeadLink(emu.start(), timeout_s=0.2, heartbeat_period_s=0)
    flash_profile(link, "family", D12, TRUSTED)
    yield emu, link
    link.close()
    emu.close()


@fuzz(150)
@given(text_mutations)
def test_a_refused_profile_sends_nothing_and_keeps_the_active_one(profile_head, ops):
    emu, link = profile_head
    bad = mutate(SIGNED["family"], ops)
    sent = len(emu.executed)
    try:
        flash_profile(link, "family", bad, TRUSTED)
    except (SchemaError, SignatureError):
        assert len(emu.executed) == sent  # refused before anything went to the head
        assert pull_profile(link, "family") == D12
        return
    except (HeadError, FlashError) as exc:  # the head must accept what the host accepted
        raise AssertionError(f"host accepted, head refused: {exc}") from exc
    # accepted: the signed body is the original one; put D12 back for the next example
    assert verify_profile(bad, TRUSTED) == split_signed(SIGNED["family"])[0]
    flash_profile(link, "family", D12, TRUSTED)
