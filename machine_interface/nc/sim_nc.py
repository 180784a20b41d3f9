"""The grinder NC's side of the link, as a real Modbus TCP client: the NC twin.

What an NC program does with scanhead (docs/nc_link.md): write a command with
its parameters, watch the status registers, read the result with the
handshake, acknowledge it. The demo and the end-to-end tests drive the
controller only through this client.
"""
from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

from pymodbus.client import AsyncModbusTcpClient

from .errors import NcLinkError, NcRejected
from .reader import ResultRead, read_result, read_words
from .register_map import RegisterMap, load_register_map

__all__ = ["SimulatedNc", "NcStatus"]


@dataclass(frozen=True)
class NcStatus:
    state: str
    error_code: int
    progress_pct: float
    scan_seq: int
    command_error: str


class SimulatedNc:
    def __init__(self, host: str, port: int, unit_id: int = 1, register_map: RegisterMap | None = None):
        self.map = register_map or load_register_map()
        self.unit_id = unit_id
        self.client = AsyncModbusTcpClient(host, port=port, timeout=2, retries=1)

    async def __aenter__(self) -> "SimulatedNc":
        if not await self.client.connect():
            raise NcLinkError(f"NC twin cannot connect to {self.client.comm_params.host}:{self.client.comm_params.port}")
        return self

    async def __aexit__(self, *exc) -> None:
        self.client.close()

    def _addr(self, name: str) -> int:
        return self.map.by_name[name].address

    async def _write(self, name: str, value: int) -> None:
        rr = await self.client.write_register(self._addr(name), value, device_id=self.unit_id)
        if rr.isError():
            raise NcRejected(f"write {name}={value} answered exception {getattr(rr, 'exception_code', '?')}")

    async def command(self, kind: str, **params: int) -> None:
        """Write the parameter registers, then the command register (one write = one command)."""
        for name, value in params.items():
            await self._write(f"cmd.{name}", value)
        await self._write("cmd.command", self.map.code("command", kind))

    async def status(self) -> NcStatus:
        lo = self._addr("status.state")
        words = await read_words(self.client, lo, self._addr("status.command_error") - lo + 1, self.unit_id)
        get = lambda name: words[self._addr(name) - lo]  # noqa: E731
        return NcStatus(self.map.name_of("state", get("status.state")) or "?", get("status.error_code"),
                        get("status.progress") / 10.0, get("status.scan_seq"),
                        self.map.name_of("command_error", get("status.command_error")) or "?")

    async def wait_state(self, *states: str, timeout_s: float, on_status=None) -> NcStatus:
        """Poll the status (as an NC does) until the state is one of ``states``."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = await self.status()
            if on_status:
                on_status(st)
            if st.state in states:
                return st
            if time.monotonic() > deadline:
                raise TimeoutError(f"NC twin: state still {st.state} after {timeout_s} s, waited for {states}")
            await asyncio.sleep(0.1)

    async def result(self) -> ResultRead | None:
        return await read_result(self.client, self.map, device_id=self.unit_id)
