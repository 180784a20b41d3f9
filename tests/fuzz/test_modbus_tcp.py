"""Property tests: whatever bytes an NC (or anything else) sends to the Modbus TCP port.

Each example ends as docs/nc_link.md says: every complete frame before the
first malformed MBAP header answered in order with the PDU table's answer,
then the connection closed; never a traceback, a hang or a wedged connection,
and a new connection is served afterwards. ``NC_FUZZ_EXAMPLES`` sets the
number of examples (default quick).
"""
from __future__ import annotations

import dataclasses
import os
import socket
import struct
import time

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from machine_interface.nc import load_nc_config, load_register_map
from machine_interface.nc.modbus_pdu import ExceptionCode, parse_request
from tests.nc.conftest import _free_port
from tests.nc.serving import expected_answer, serve_in_thread

EXAMPLES = int(os.environ.get("NC_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
UNITS = (0, 1, 255)
MAP = load_register_map()
MBAP = struct.Struct(">HHHB")


@pytest.fixture(scope="module")
def tcp_port():
    cfg = dataclasses.replace(load_nc_config(), host="127.0.0.1", port=_free_port(), alive_period_s=0.05)
    with serve_in_thread(cfg, MAP):
        yield cfg.port


def model(stream: bytes) -> tuple[list[tuple[int, int, bytes]], str]:
    """The frames the documented server answers in ``stream``, and how the stream ends for it."""
    frames, i = [], 0
    while len(stream) - i >= MBAP.size:
        tid, protocol, length, unit = MBAP.unpack_from(stream, i)
        if protocol != 0 or not 2 <= length <= 254:
            return frames, "malformed"
        if len(stream) - i - MBAP.size < length - 1:
            break
        frames.append((tid, unit, stream[i + MBAP.size:i + 6 + length]))
        i += 6 + length
    return frames, "eof"


def exchange(port: int, chunks: list[bytes], pause_s: float) -> tuple[bytes, bool]:
    """Send ``chunks`` on a new connection, then EOF; everything answered until the server closed,
    and whether the close was a reset."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            for chunk in chunks:
                sock.sendall(chunk)
                if pause_s:
                    time.sleep(pause_s)
            sock.shutdown(socket.SHUT_WR)
        except OSError:  # EPIPE, ECONNRESET, ENOTCONN
            pass  # the server closed already (a malformed header): what it answered is still read
        got, reset = b"", False
        while True:
            try:
                data = sock.recv(65536)
            except ConnectionResetError:
                reset = True
                break
            except socket.timeout:
                raise AssertionError(f"connection wedged: no close 10 s after EOF, {len(got)} bytes answered")
            if not data:
                break
            got += data
    return got, reset


def answers(raw: bytes) -> list[tuple[int, int, bytes]]:
    out, i = [], 0
    while i < len(raw):
        tid, protocol, length, unit = MBAP.unpack_from(raw, i)
        assert protocol == 0 and 2 <= length <= 254, raw[i:].hex()
        out.append((tid, unit, raw[i + MBAP.size:i + 6 + length]))
        assert len(out[-1][2]) == length - 1, "truncated answer"
        i += 6 + length
    return out


def still_served(port: int) -> None:
    version = MAP.by_name["status.map_version"]
    got, _ = exchange(port, [MBAP.pack(0x4242, 0, 6, 1) + struct.pack(">BHH", 3, version.address, 1)], 0)
    assert got == MBAP.pack(0x4242, 0, 5, 1) + struct.pack(">BBH", 3, 2, MAP.version)


def check(port: int, stream: bytes, cuts: list[int], pause_s: float) -> None:
    edges = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    chunks = [stream[a:b] for a, b in zip(edges, edges[1:])]
    got, reset = exchange(port, chunks, pause_s)
    frames, end = model(stream)
    seen = answers(got)
    # A close with requests unread resets the connection, and a reset may cost answers already sent:
    # only after a malformed header (the one close with data left unread) may the list be cut short.
    if reset or end == "malformed":
        assert end == "malformed", "reset without a malformed header"
        assert len(seen) <= len(frames)
    else:
        assert len(seen) == len(frames), (len(seen), len(frames))
    for (tid, unit, pdu), (atid, aunit, answer) in zip(frames, seen):
        assert (atid, aunit) == (tid, unit)
        if unit in UNITS:
            expected_answer(pdu, answer, MAP.end)
        else:
            assert answer == bytes(((pdu[0] | 0x80) & 0xFF, ExceptionCode.GATEWAY_NO_RESPONSE))
    still_served(port)


# ------------------------------------------------------------------ strategies
def mbap(tid, unit, pdu, protocol=0, length=None) -> bytes:
    return MBAP.pack(tid, protocol, len(pdu) + 1 if length is None else length, unit) + pdu


tids = st.integers(0, 0xFFFF)
units = st.sampled_from(UNITS + (2, 7, 247, 254))
reads = st.builds(lambda fc, a, n: struct.pack(">BHH", fc, a, n), st.sampled_from((3, 4)),
                  st.integers(0, 520), st.integers(0, 130))
writes_one = st.builds(lambda a, v: struct.pack(">BHH", 6, a, v), st.integers(0, 20), st.integers(0, 12))
writes_many = st.builds(lambda a, vs: struct.pack(">BHHB", 16, a, len(vs), 2 * len(vs)) +
                        struct.pack(f">{len(vs)}H", *vs), st.integers(0, 20), st.lists(st.integers(0, 12), max_size=6))
any_pdu = st.binary(min_size=1, max_size=253)
pdus = st.one_of(reads, writes_one, writes_many, any_pdu)
good_frames = st.builds(mbap, tids, units, pdus)
bad_headers = st.builds(lambda tid, unit, pdu, protocol, length: mbap(tid, unit, pdu, protocol, length),
                        tids, units, pdus, st.integers(0, 0xFFFF), st.sampled_from((0, 1, 255, 256, 0xFFFF)))
streams = st.lists(st.one_of(good_frames, good_frames, good_frames, bad_headers, st.binary(max_size=12)),
                   max_size=12).map(b"".join)
cuts = st.lists(st.integers(0, 4096), max_size=6)


@FUZZ
@given(stream=st.binary(max_size=400), cuts=cuts, pause=st.booleans())
def test_any_bytes_end_as_documented(tcp_port, stream, cuts, pause):
    check(tcp_port, stream, cuts, 0.001 if pause else 0.0)


@FUZZ
@given(stream=streams, cuts=cuts, pause=st.booleans())
def test_pipelined_valid_and_invalid_frames_end_as_documented(tcp_port, stream, cuts, pause):
    check(tcp_port, stream, cuts, 0.001 if pause else 0.0)


@FUZZ
@given(pdu=any_pdu)
def test_the_request_decoder_takes_exactly_the_well_formed_pdus(pdu):
    request = parse_request(pdu)
    if isinstance(request, ExceptionCode):
        assert request in (ExceptionCode.ILLEGAL_FUNCTION, ExceptionCode.ILLEGAL_VALUE)
        assert (request == ExceptionCode.ILLEGAL_FUNCTION) == (pdu[0] not in (3, 4, 6, 16))
        return
    fc, address, count, values = request
    # a decoded request is the PDU it came from: nothing ignored, nothing made up
    if fc in (3, 4):
        assert struct.pack(">BHH", fc, address, count) == pdu and 1 <= count <= 125
    elif fc == 6:
        assert struct.pack(">BHH", fc, address, values[0]) == pdu and count == 1
    else:
        assert struct.pack(f">BHHB{count}H", fc, address, count, 2 * count, *values) == pdu and 1 <= count <= 123
