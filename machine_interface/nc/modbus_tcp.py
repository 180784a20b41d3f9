"""Modbus TCP server transport: MBAP framing, connections, the allowlist.

Written here rather than taken from pymodbus' server because what the NC link
promises an integrator (docs/nc_link.md, "Modbus TCP: what the scanner does
with every frame") is exactly the layer pymodbus' server gives no public hook
for: refusing peers at accept, answering every pipelined request of a
connection in order, the exception function code always the request's plus
0x80, illegal function for everything but 3, 4, 6 and 16 (no diagnostics, no
listen-only mode), and closing a connection on a malformed MBAP header
instead of wedging it. The PDUs (four function codes) are modbus_pdu.py's,
shared with RTU; the application (addresses, values, commands) is the
``execute`` callable the NcServer passes.

Reference: Modbus Messaging on TCP/IP Implementation Guide v1.0b (MBAP
header, unit identifier, pipelining).
"""
from __future__ import annotations

import asyncio
import ipaddress
import logging
import socket
import struct

from .modbus_pdu import MAX_PDU, Execute, ExceptionCode, answer, exception_response

__all__ = ["ModbusTcpListener"]

log = logging.getLogger(__name__)

_MBAP = struct.Struct(">HHHB")   # transaction id, protocol id (0), length (unit id + PDU), unit id


class ModbusTcpListener:
    """Accepts NC connections and answers their requests through ``execute``.

    ``units``: the unit identifiers this device answers as; a request for any
    other gets exception 11 (no device behind us answers). ``allow``: peer
    addresses accepted (empty: any); others are closed at accept, before a
    byte is read. Beyond ``max_connections`` open connections a new one is
    closed at accept too. Requests of one connection are answered one after
    the other, in the order received, however many arrive in one segment.
    """

    def __init__(self, execute: Execute, *, host: str, port: int, units: frozenset[int],
                 allow: frozenset = frozenset(), max_connections: int = 16):
        self._execute = execute
        self.host, self.port = host, port
        self.units = units
        self.allow = frozenset(ipaddress.ip_address(a) for a in allow)
        self.max_connections = max_connections
        self._server: asyncio.base_events.Server | None = None
        self._connections: set[asyncio.Task] = set()
        self._self_check_peers: set[tuple[str, int]] = set()

    async def start(self) -> None:
        """Listen; OSError (address in use, no such interface) as the OS says it."""
        self._server = await asyncio.start_server(self._serve, self.host, self.port)

    async def stop(self) -> None:
        if self._server is None:
            return
        self._server.close()
        for task in list(self._connections):
            task.cancel()
        await asyncio.gather(*self._connections, return_exceptions=True)
        await self._server.wait_closed()
        self._server = None

    @property
    def connections(self) -> int:
        return len(self._connections)

    async def self_check(self, read: tuple[int, int, int], expect: list[int], timeout_s: float = 2.0) -> None:
        """Read ``read`` = (unit, address, count) through the listening socket, as an NC would; raise
        ConnectionError unless the answer is ``expect``. The check's own connection (loopback, a port
        chosen here) is admitted whatever the allow list says, that connection only."""
        unit, address, count = read
        host = self.host if self.host not in ("", "0.0.0.0", "::") else "127.0.0.1"
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0))
            me = sock.getsockname()[:2]
            self._self_check_peers.add(me)
            sock.setblocking(False)
            await asyncio.wait_for(asyncio.get_running_loop().sock_connect(sock, (host, self.port)), timeout_s)
            reader, writer = await asyncio.open_connection(sock=sock)
        except BaseException:
            sock.close()
            raise
        try:
            writer.write(_MBAP.pack(0x5C5C, 0, 6, unit) + struct.pack(">BHH", 3, address, count))
            header = await asyncio.wait_for(reader.readexactly(_MBAP.size), timeout_s)
            tid, _, length, _ = _MBAP.unpack(header)
            pdu = await asyncio.wait_for(reader.readexactly(length - 1), timeout_s)
        except (asyncio.TimeoutError, asyncio.IncompleteReadError) as exc:
            raise ConnectionError(f"no answer to a read of {count} register(s) at {address} "
                                  f"({type(exc).__name__})") from None
        finally:
            writer.close()
            self._self_check_peers.discard(me)
        if tid != 0x5C5C or pdu != struct.pack(f">BB{count}H", 3, 2 * count, *expect):
            raise ConnectionError(f"a read of {count} register(s) at {address} answered {pdu.hex()}, "
                                  f"expected {expect}")

    def _admit(self, peer) -> str | None:
        if peer and tuple(peer[:2]) in self._self_check_peers:
            return None
        if self.allow:
            try:
                addr = ipaddress.ip_address(peer[0])
            except (TypeError, ValueError, IndexError):
                return "peer address unknown"
            if getattr(addr, "ipv4_mapped", None):
                addr = addr.ipv4_mapped
            if addr not in self.allow:
                return "not in the allow list"
        if len(self._connections) >= self.max_connections:
            return f"{self.max_connections} connections open already"
        return None

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        refused = self._admit(peer)
        if refused:
            log.warning("NC link: refused connection from %s (%s)", peer and peer[0], refused)
            writer.close()
            return
        task = asyncio.current_task()
        self._connections.add(task)
        try:
            await self._requests(reader, writer, peer)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass  # the client went away, in a frame or between frames
        except asyncio.CancelledError:
            pass  # stop(): the top of this connection's own task, nothing above it to tell
        except Exception:  # a fault of ours answering: this connection ends, the log says why, the rest go on
            log.exception("NC link: connection from %s closed on an internal error", peer and peer[0])
        finally:
            self._connections.discard(task)
            writer.close()

    async def _requests(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, peer) -> None:
        while True:
            header = await reader.readexactly(_MBAP.size)
            tid, protocol, length, unit = _MBAP.unpack(header)
            if protocol != 0 or not 2 <= length <= MAX_PDU + 1:
                # The length cannot be trusted, so neither can where the next frame starts: close.
                log.warning("NC link: malformed MBAP header from %s (protocol id %d, length %d): connection closed",
                            peer and peer[0], protocol, length)
                return
            pdu = await reader.readexactly(length - 1)
            answer = await self._answer(unit, pdu)
            writer.write(_MBAP.pack(tid, 0, len(answer) + 1, unit) + answer)
            await writer.drain()

    async def _answer(self, unit: int, pdu: bytes) -> bytes:
        if unit not in self.units:
            return exception_response(pdu[0], ExceptionCode.GATEWAY_NO_RESPONSE)
        return await answer(self._execute, pdu)
