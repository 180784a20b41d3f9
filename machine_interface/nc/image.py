"""The register image: every word of the map, with the status and result semantics.

Shared by the server (which answers the NC from it) and push mode (which
copies it into the NC's own server), so both publish exactly the same words.
"""
from __future__ import annotations

from typing import Any, Mapping

from .register_map import RegisterMap

__all__ = ["RegisterImage"]


class RegisterImage:
    """Words from the map's lowest address to its end; all updates are synchronous."""

    def __init__(self, register_map: RegisterMap):
        self.map = register_map
        self.lo = min(r.address for r in register_map.registers)
        self.words = [0] * (register_map.end - self.lo)
        self.state = "idle"
        self.result_seq = 0
        self.put("status.map_version", register_map.version)
        self.put("status.state", register_map.code("state", "idle"))
        self.apply(register_map.encode_result({}))

    def put(self, name: str, value: Any) -> None:
        reg = self.map.by_name[name]
        for i, w in enumerate(self.map.encode(reg, value)):
            self.words[reg.address - self.lo + i] = w

    def get(self, name: str) -> Any:
        reg = self.map.by_name[name]
        off = reg.address - self.lo
        return self.map.decode(reg, self.words[off:off + reg.words])

    def apply(self, words: Mapping[int, int]) -> None:
        for address, w in words.items():
            self.words[address - self.lo] = w

    def read(self, address: int, count: int) -> list[int]:
        return self.words[address - self.lo:address - self.lo + count]

    def set_status(self, state: str, error_code: int, progress_pct: float, scan_seq: int | None) -> None:
        names = self.map.enums["state"]
        if state not in names:
            raise ValueError(f"unknown controller state {state!r}; the map knows {list(names)}")
        if not 0 <= error_code <= 0xFFFF:
            raise ValueError(f"error_code must be 0..65535, got {error_code}")
        if not 0.0 <= progress_pct <= 100.0:
            raise ValueError(f"progress_pct must be 0..100, got {progress_pct}")
        self.state = state
        self.put("status.state", names[state])
        self.put("status.error_code", error_code)
        self.put("status.progress", progress_pct)
        if scan_seq is not None:
            self.put("status.scan_seq", scan_seq & 0xFFFF)

    def publish(self, result: Mapping[str, Any]) -> int:
        """Handshake order: valid 0, block, seq + 1 (1..65535), valid 1; returns the seq.

        Encoding comes first, so a result that does not fit (ResultDoesNotFit)
        leaves the published one untouched.
        """
        words = self.map.encode_result(result)
        self.put("result.valid", 0)
        self.apply(words)
        self.result_seq = self.result_seq % 0xFFFF + 1
        self.put("result.seq", self.result_seq)
        self.put("result.valid", 1)
        return self.result_seq

    def invalidate(self) -> None:
        """valid 0 and every result value null; the seq stays."""
        self.put("result.valid", 0)
        self.apply(self.map.encode_result({}))
