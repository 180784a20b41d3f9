"""NcServer's Modbus TCP against the specification, by a raw-socket client (no pymodbus on this side).

Each case is one an independent NC client found wrong (hardening issue, part 4):
pipelined requests, the exception function code, function codes we must not
answer, malformed MBAP headers, peers refused at accept.
"""
from __future__ import annotations

import asyncio
import dataclasses
import struct

from machine_interface.nc import NcLinkError, NcServer


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


def frame(tid: int, pdu: bytes, unit: int = 1, protocol: int = 0, length: int | None = None) -> bytes:
    return struct.pack(">HHHB", tid, protocol, len(pdu) + 1 if length is None else length, unit) + pdu


async def answer(reader) -> tuple[int, int, bytes]:
    """(transaction id, unit, PDU) of the next response."""
    tid, protocol, length, unit = struct.unpack(">HHHB", await reader.readexactly(7))
    assert protocol == 0
    return tid, unit, await reader.readexactly(length - 1)


async def closed(reader, within_s: float = 2.0) -> bool:
    """True when the server closes the connection (EOF) without sending anything first."""
    try:
        return await asyncio.wait_for(reader.read(1), within_s) == b""
    except (ConnectionError, asyncio.TimeoutError):
        return False


def read_pdu(fc: int, address: int, count: int) -> bytes:
    return struct.pack(">BHH", fc, address, count)


async def serving(config, register_map, body):
    server = NcServer(config, register_map, lambda cmd: None)
    await server.start()
    try:
        reader, writer = await asyncio.open_connection("127.0.0.1", config.port)
        try:
            await body(server, reader, writer)
        finally:
            writer.close()
    finally:
        await server.stop()


def test_pipelined_requests_each_answered_in_order(nc_config, register_map):
    async def body(server, reader, writer):
        for n in (2, 10):
            writer.write(b"".join(frame(100 + i, read_pdu(3, 19, 1)) for i in range(n)))
            for i in range(n):
                tid, unit, pdu = await answer(reader)
                assert (tid, unit) == (100 + i, 1)
                assert pdu == struct.pack(">BBH", 3, 2, register_map.version)
        # a write and the reads behind it in one segment: the reads see the write
        writer.write(frame(1, struct.pack(">BHH", 6, 1, 42)) + frame(2, read_pdu(3, 1, 1)))
        assert (await answer(reader))[2] == struct.pack(">BHH", 6, 1, 42)
        assert (await answer(reader))[2] == struct.pack(">BBH", 3, 2, 42)

    run(serving(nc_config, register_map, body))


def test_exception_function_code_is_the_request_plus_0x80(nc_config, register_map):
    async def body(server, reader, writer):
        cases = [
            (read_pdu(3, 10, 0), b"\x83\x03"), (read_pdu(3, 10, 126), b"\x83\x03"),
            (read_pdu(4, 10, 0), b"\x84\x03"), (read_pdu(4, 10, 126), b"\x84\x03"),
            (read_pdu(3, register_map.end - 1, 2), b"\x83\x02"), (read_pdu(4, 65535, 1), b"\x84\x02"),
            (b"\x03\x00\x0a", b"\x83\x03"),                               # PDU too short
            (struct.pack(">BHHB", 16, 0, 124, 0), b"\x90\x03"),                # quantity over 123
            (struct.pack(">BHHB", 16, 0, 2, 2) + bytes(2), b"\x90\x03"),   # byte count != 2 x quantity
            (struct.pack(">BHH", 6, 10, 1), b"\x86\x02"),                  # a status register
            (struct.pack(">BHH", 6, 0, 999), b"\x86\x03"),                 # no such command
        ]
        for i, (request, expected) in enumerate(cases):
            writer.write(frame(i, request))
            tid, _, pdu = await answer(reader)
            assert (tid, pdu) == (i, expected), request.hex()

    run(serving(nc_config, register_map, body))


def test_only_3_4_6_16_are_answered(nc_config, register_map):
    async def body(server, reader, writer):
        requests = [
            read_pdu(1, 0, 1), read_pdu(2, 0, 1), struct.pack(">BHH", 5, 0, 0xFF00),
            b"\x07", b"\x08\x00\x04\x00\x00",     # FC 8 sub-function 4: force listen-only mode
            b"\x08\x00\x00\x12\x34", b"\x0b", b"\x11", b"\x14\x07\x06\x00\x01\x00\x00\x00\x01",
            b"\x2b\x0e\x01\x00", b"\x41", b"\x00", b"\x7f",
        ]
        for i, request in enumerate(requests):
            writer.write(frame(i, request))
            tid, _, pdu = await answer(reader)
            assert (tid, pdu) == (i, bytes(((request[0] | 0x80) & 0xFF, 1))), request.hex()
        # listen-only was refused, not entered: the device still answers
        writer.write(frame(99, read_pdu(3, 19, 1)))
        assert (await answer(reader))[2] == struct.pack(">BBH", 3, 2, register_map.version)
        assert (await server.execute(3, 15, 1, None)) == [0]  # and no command was taken

    run(serving(nc_config, register_map, body))


def test_malformed_mbap_header_closes_that_connection_only(nc_config, register_map):
    async def body(server, reader, writer):
        for bad in (frame(1, read_pdu(3, 19, 1), protocol=7), frame(1, read_pdu(3, 19, 1), protocol=0xFFFF),
                    frame(1, b"", length=0), frame(1, b"", length=1), frame(1, read_pdu(3, 19, 1), length=300)):
            r, w = await asyncio.open_connection("127.0.0.1", nc_config.port)
            w.write(bad + frame(2, read_pdu(3, 19, 1)))
            assert await closed(r), bad.hex()
            w.close()
        # the first connection, open all along, is still served
        writer.write(frame(7, read_pdu(3, 19, 1)))
        assert (await answer(reader))[0] == 7

    run(serving(nc_config, register_map, body))


def test_half_sent_frame_stalls_only_its_own_connection(nc_config, register_map):
    async def body(server, reader, writer):
        r, w = await asyncio.open_connection("127.0.0.1", nc_config.port)
        w.write(frame(1, read_pdu(3, 19, 1))[:9])
        await asyncio.sleep(0.05)
        writer.write(frame(2, read_pdu(3, 19, 1)))
        assert (await answer(reader))[0] == 2
        w.write(frame(1, read_pdu(3, 19, 1))[9:])       # the rest arrives: answered then
        assert (await answer(r))[0] == 1
        w.close()

    run(serving(nc_config, register_map, body))


def test_refused_peers_are_closed_at_accept(nc_config, register_map):
    async def body():
        cfg = dataclasses.replace(nc_config, allow=("127.0.0.2",), max_connections=2)
        server = NcServer(cfg, register_map, lambda cmd: None)
        await server.start()
        try:
            r, w = await asyncio.open_connection("127.0.0.1", cfg.port)
            assert await closed(r)                     # not in the allow list: nothing read, nothing answered
            w.close()
            kept = [await asyncio.open_connection("127.0.0.1", cfg.port, local_addr=("127.0.0.2", 0))
                    for _ in range(2)]
            for i, (r, w) in enumerate(kept):
                w.write(frame(i, read_pdu(3, 19, 1)))
                assert (await answer(r))[0] == i
            r, w = await asyncio.open_connection("127.0.0.1", cfg.port, local_addr=("127.0.0.2", 0))
            assert await closed(r)                     # a third connection: over max_connections
            w.close()
            kept[0][1].close()
            await kept[0][1].wait_closed()
            for _ in range(100):                        # the server sees the close on its next read
                if server.connections < 2:
                    break
                await asyncio.sleep(0.01)
            r, w = await asyncio.open_connection("127.0.0.1", cfg.port, local_addr=("127.0.0.2", 0))
            w.write(frame(5, read_pdu(3, 19, 1)))
            assert (await answer(r))[0] == 5
            w.close()
            kept[1][1].close()
        finally:
            await server.stop()

    run(body())


def test_a_link_that_cannot_answer_fails_at_start(nc_config, register_map):
    class Broken(NcServer):                 # as the server was when a library release broke every request
        async def execute(self, *request):
            raise TypeError("handle_request() takes 1 positional argument but 3 were given")

    async def body():
        server = Broken(nc_config, register_map, lambda cmd: None)
        try:
            await server.start()
        except NcLinkError as exc:
            assert "self-check failed" in str(exc) and str(nc_config.port) in str(exc)
        else:
            await server.stop()
            raise AssertionError("a link that answers nothing started")
        # the port is free again: a working server starts there, its self-check passing through the allow list
        ok = NcServer(dataclasses.replace(nc_config, allow=("127.0.0.2",)), register_map, lambda cmd: None)
        await ok.start()
        await ok.stop()

    run(body())
