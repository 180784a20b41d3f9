"""Property tests: whatever bytes appear on the RS-485 line of the Modbus RTU server.

Each example ends as docs/nc_link.md ("Modbus RTU: what the scanner does with
every frame") says: a frame for this unit with a good CRC answered with the
PDU table's answer, everything else (CRC errors, other unit ids, broadcasts,
noise) unanswered; never a traceback or a hang, and the next request after
the noise is answered. ``NC_FUZZ_EXAMPLES`` sets the number of examples.
"""
from __future__ import annotations

import dataclasses
import os
import struct
import time

import pytest
import serial
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from machine_interface.nc import load_nc_config, load_register_map
from machine_interface.nc.modbus_rtu import split_frame
from tests.nc.serving import expected_answer, linked_ptys, serve_in_thread
from tests.nc.test_rtu_conformance import UNIT, adu, crc16

EXAMPLES = int(os.environ.get("NC_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MAP = load_register_map()
PROBE = adu(struct.pack(">BHH", 4, MAP.by_name["status.command_echo"].address, 4))


@pytest.fixture(scope="module")
def rtu_line():
    """A serial line (pyserial, the master's end) to a running NcServer answering as unit 3."""
    with linked_ptys() as (server_end, client_end):
        cfg = dataclasses.replace(load_nc_config(), transport="rtu", serial_port=server_end, parity="N",
                                  unit_id=UNIT, alive_period_s=0.05)
        with serve_in_thread(cfg, MAP):
            line = serial.Serial(client_end, baudrate=cfg.baudrate, parity="N", timeout=0.2)
            try:
                yield line
            finally:
                line.close()


def responses(raw: bytes) -> list[bytes]:
    """``raw`` as the RTU answer frames it must consist of (unit 3, good CRC); their PDUs."""
    out, i = [], 0
    while i < len(raw):
        assert raw[i] == UNIT, f"an answer from unit {raw[i]}: {raw[i:].hex()}"
        fc = raw[i + 1]
        size = 5 if fc & 0x80 else 5 + raw[i + 2] if fc in (3, 4) else 8 if fc in (6, 16) else None
        assert size is not None and i + size <= len(raw), f"not an answer frame: {raw[i:].hex()}"
        frame = raw[i:i + size]
        assert crc16(frame[:-2]) == frame[-2:], f"answer with a bad CRC: {frame.hex()}"
        out.append(frame[1:-2])
        i += size
    return out


def read_until(line: serial.Serial, done, what: str) -> bytes:
    got, deadline = b"", time.monotonic() + 10
    while not done(got):
        assert time.monotonic() < deadline, f"no {what} within 10 s ({got.hex()})"
        got += line.read(line.in_waiting or 1)
    return got


def probe(line: serial.Serial) -> bytes:
    """Send the probe request; everything answered before its answer (which must come)."""
    line.write(PROBE)
    got = read_until(line, lambda b: len(b) >= 13 and b[-13:-11] == bytes((UNIT, 4)) and
                     crc16(b[-13:-2]) == b[-2:], "answer to a valid request after the noise")
    return got[:-13]


def answered(frame: bytes) -> bool:
    """Whether the documented device answers ``frame`` sent alone between silences."""
    return 4 <= len(frame) <= 256 and frame[0] == UNIT and crc16(frame[:-2]) == frame[-2:]


# ------------------------------------------------------------------ strategies
reads = st.builds(lambda fc, a, n: struct.pack(">BHH", fc, a, n), st.sampled_from((3, 4)),
                  st.integers(0, 520), st.integers(0, 130))
writes_one = st.builds(lambda a, v: struct.pack(">BHH", 6, a, v), st.integers(0, 20), st.integers(0, 12))
writes_many = st.builds(lambda a, vs: struct.pack(">BHHB", 16, a, len(vs), 2 * len(vs)) +
                        struct.pack(f">{len(vs)}H", *vs), st.integers(0, 20), st.lists(st.integers(0, 12), max_size=6))
pdus = st.one_of(reads, writes_one, writes_many, st.binary(min_size=1, max_size=60))
units = st.sampled_from((UNIT, UNIT, UNIT, 0, 1, 4, 247, 255))


@st.composite
def frames(draw):
    raw = adu(draw(pdus), draw(units))
    spoil = draw(st.sampled_from(("none", "none", "crc", "cut", "extra")))
    if spoil == "crc":
        raw = raw[:-1] + bytes((raw[-1] ^ draw(st.integers(1, 255)),))
    elif spoil == "cut":
        raw = raw[:draw(st.integers(0, len(raw) - 1))]
    elif spoil == "extra":
        raw += draw(st.binary(min_size=1, max_size=4))
    return raw


@FUZZ
@given(sent=st.lists(frames(), min_size=1, max_size=6))
@example(sent=[adu(b"\x08\x00\x04\x00\x00"), adu(struct.pack(">BHH", 3, 19, 1))])
def test_each_frame_between_silences_ends_as_documented(rtu_line, sent):
    rtu_line.reset_input_buffer()
    for frame in sent:
        if answered(frame):
            rtu_line.write(frame)
            (pdu,) = responses(read_until(rtu_line, lambda b: _complete(b), "answer"))
            expected_answer(frame[1:-2], pdu, MAP.end)
        else:
            rtu_line.write(frame)
            time.sleep(0.005)   # the silence that ends the frame (t3.5 is 2 ms at 19200)
            assert probe(rtu_line) == b"", f"{frame.hex()} was answered"


def _complete(raw: bytes) -> bool:
    if len(raw) < 5:
        return False
    size = 5 if raw[1] & 0x80 else 5 + raw[2] if raw[1] in (3, 4) else 8
    return len(raw) >= size


@FUZZ
@given(noise=st.lists(st.one_of(st.binary(max_size=80), frames()), max_size=8),
       gaps=st.lists(st.booleans(), max_size=8))
def test_any_noise_then_a_request_is_answered(rtu_line, noise, gaps):
    rtu_line.reset_input_buffer()
    for i, chunk in enumerate(noise):
        rtu_line.write(chunk)
        if i < len(gaps) and gaps[i]:
            time.sleep(0.003)
    time.sleep(0.005)
    for pdu in responses(probe(rtu_line)):  # whatever noise was taken for a request was answered as one
        assert pdu[0] in (3, 4, 6, 16) or pdu[1] in (1, 2, 3, 4), pdu.hex()


@FUZZ
@given(noise=st.binary(max_size=300), pdu=pdus, unit=st.sampled_from((UNIT, 0)))
def test_the_frame_splitter_takes_a_good_request_behind_any_noise(noise, pdu, unit):
    found = split_frame(noise, frozenset({UNIT, 0}))
    if found is not None:   # noise that ends like a request: it is a whole one, with its CRC
        assert noise.endswith(found) and found[0] in (UNIT, 0) and crc16(found[:-2]) == found[-2:]
    request = adu(pdu, unit)
    if len(request) == (8 if pdu[0] in (3, 4, 6) else 9 + pdu[5] if pdu[0] == 16 and len(pdu) >= 6 else -1):
        assert split_frame(noise + request, frozenset({UNIT, 0})) is not None
