"""Helpers for tests that play the NC with blocking sockets or serial ports (raw clients, fuzzers).

``serve_in_thread`` runs an NcServer on its own event loop in a thread;
``linked_ptys`` is a null-modem cable between two pseudo-terminals; the
``expected_answer`` check is the PDU table of docs/nc_link.md written out
once for every transport.
"""
from __future__ import annotations

import asyncio
import contextlib
import os
import select
import struct
import threading
import tty

from machine_interface.nc import NcServer


@contextlib.contextmanager
def serve_in_thread(config, register_map, on_command=lambda cmd: None):
    """A started NcServer on an event loop of its own, in a thread; stopped on exit."""
    started = threading.Event()
    box: dict = {}

    def run():
        async def main():
            box["loop"], box["stop"] = asyncio.get_running_loop(), asyncio.Event()
            try:
                async with NcServer(config, register_map, on_command) as server:
                    box["server"] = server
                    started.set()
                    await box["stop"].wait()
            except BaseException as exc:
                box["error"] = exc
                started.set()
                raise
        asyncio.run(main())

    thread = threading.Thread(target=run, name="nc-server", daemon=True)
    thread.start()
    assert started.wait(15), "the NC server did not start"
    if "error" in box:
        raise box["error"]
    try:
        yield box["server"]
    finally:
        box["loop"].call_soon_threadsafe(box["stop"].set)
        thread.join(15)
        assert not thread.is_alive(), "the NC server did not stop"


@contextlib.contextmanager
def linked_ptys():
    """Two device paths joined like a null-modem cable (two ptys, bytes copied between masters)."""
    m1, s1 = os.openpty()
    m2, s2 = os.openpty()
    for fd in (s1, s2):
        tty.setraw(fd)  # no echo before the real user opens the slave
    stop_r, stop_w = os.pipe()

    def pump():
        while True:
            ready, _, _ = select.select([m1, m2, stop_r], [], [])
            if stop_r in ready:
                return
            for src, dst in ((m1, m2), (m2, m1)):
                if src in ready:
                    try:
                        os.write(dst, os.read(src, 4096))
                    except OSError:
                        pass

    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    try:
        yield os.ttyname(s1), os.ttyname(s2)
    finally:
        os.write(stop_w, b"x")
        thread.join(2)
        for fd in (m1, s1, m2, s2, stop_r, stop_w):
            os.close(fd)


def expected_answer(pdu: bytes, answer: bytes, map_end: int) -> None:
    """Assert that ``answer`` is what docs/nc_link.md promises for the request ``pdu`` (unit id admitted)."""
    fc = pdu[0]
    exc = bytes(((fc | 0x80) & 0xFF,))
    if fc not in (3, 4, 6, 16):
        assert answer == exc + b"\x01", (pdu.hex(), answer.hex())
    elif fc in (3, 4):
        if len(pdu) != 5 or not 1 <= struct.unpack(">H", pdu[3:5])[0] <= 125:
            assert answer == exc + b"\x03", (pdu.hex(), answer.hex())
            return
        address, count = struct.unpack(">HH", pdu[1:5])
        if address + count > map_end:
            assert answer == exc + b"\x02", (pdu.hex(), answer.hex())
        else:
            assert answer[:2] == bytes((fc, 2 * count)) and len(answer) == 2 + 2 * count, (pdu.hex(), answer.hex())
    else:
        if fc == 6:
            malformed = len(pdu) != 5
        else:
            count = struct.unpack(">H", pdu[3:5])[0] if len(pdu) >= 5 else 0
            malformed = len(pdu) < 6 or not 1 <= count <= 123 or pdu[5] != 2 * count or len(pdu) != 6 + pdu[5]
        if malformed:
            assert answer == exc + b"\x03", (pdu.hex(), answer.hex())
        else:  # done (the echo) or refused by address, value or the controller
            assert answer == pdu[:5] or (answer[:1] == exc and answer[1:] in (b"\x02", b"\x03", b"\x04")), \
                (pdu.hex(), answer.hex())
