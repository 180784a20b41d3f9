"""Push mode: write our status and result block into the NC's own Modbus server.

Same words as the server (one :class:`RegisterImage`), at
``base_address + map address`` in the NC, in the handshake order: valid 0,
block, seq, valid 1. Every request is retried; an NC that never answers is a
clear :class:`NcUnreachable`, one that answers with an exception (wrong base
address, write-protected area) a :class:`NcRejected` without retries.
"""
from __future__ import annotations

import asyncio
import logging
from typing import Any, Mapping

from pymodbus.client import AsyncModbusTcpClient
from pymodbus.exceptions import ModbusException

from .config import PushConfig
from .errors import NcRejected, NcUnreachable
from .image import RegisterImage
from .register_map import RegisterMap

__all__ = ["NcPushClient"]

log = logging.getLogger(__name__)
MAX_WRITE = 123  # registers in one Modbus write-multiple request


class NcPushClient:
    """Client for the NC's server; same controller-side calls as NcServer."""

    def __init__(self, config: PushConfig, register_map: RegisterMap):
        self.config = config
        self.map = register_map
        self.image = RegisterImage(register_map)
        # retries are ours (clear fault after the last); pymodbus' own reconnect is off
        self._client = AsyncModbusTcpClient(config.host, port=config.port, timeout=config.timeout_s,
                                            retries=0, reconnect_delay=0)
        status = [r for r in register_map.registers if r.name.startswith("status.")]
        self._status_span = register_map.span(status)

    @property
    def result_seq(self) -> int:
        return self.image.result_seq

    async def close(self) -> None:
        self._client.close()

    async def __aenter__(self) -> NcPushClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def set_status(self, state: str, error_code: int = 0, progress_pct: float = 0.0,
                         scan_seq: int | None = None) -> None:
        self.image.set_status(state, error_code, progress_pct, scan_seq)
        await self._write_span(*self._status_span)

    async def publish_result(self, result: Mapping[str, Any]) -> int:
        """Write the result with the handshake; returns its sequence number."""
        seq = self.image.publish(result)
        await self._write_name("result.valid", 0)
        await self._write_result_block()
        await self._write_name("result.seq", seq)
        await self._write_name("result.valid", 1)
        return seq

    async def invalidate_result(self) -> None:
        self.image.invalidate()
        await self._write_name("result.valid", 0)
        await self._write_result_block()

    async def _write_result_block(self) -> None:
        regs = self.map.result_registers()
        lo, hi = self.map.span(regs)
        await self._write_span(lo, hi)

    async def _write_name(self, name: str, value: int) -> None:
        reg = self.map.by_name[name]
        await self._write(reg.address, self.map.encode(reg, value))

    async def _write_span(self, lo: int, hi: int) -> None:
        for a in range(lo, hi, MAX_WRITE):
            await self._write(a, self.image.read(a, min(MAX_WRITE, hi - a)))

    async def _write(self, address: int, words: list[int]) -> None:
        cfg = self.config
        target = cfg.base_address + address
        what = f"write of {len(words)} registers at {target} to NC {cfg.host}:{cfg.port}"
        attempts = cfg.retries + 1
        for attempt in range(1, attempts + 1):
            try:
                if not self._client.connected and not await self._client.connect():
                    raise ConnectionError("no connection")
                rr = await self._client.write_registers(target, words, device_id=cfg.unit_id)
            except (ModbusException, ConnectionError, OSError, asyncio.TimeoutError) as exc:
                log.warning("%s: attempt %d/%d failed: %s", what, attempt, attempts, exc)
                self._client.close()
                if attempt < attempts:
                    await asyncio.sleep(cfg.retry_delay_s)
                continue
            if rr.isError():
                raise NcRejected(f"{what}: NC answered Modbus exception {rr.exception_code}")
            return
        raise NcUnreachable(f"{what}: no answer after {attempts} attempts")
