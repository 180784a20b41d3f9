"""NC side of the result handshake, as a reference and commissioning tool.

This is the routine of docs/nc_link.md written against a pymodbus client:
read valid + seq, read the block, read valid + seq again, retry if they
differ. Tests, the load benchmark and a service engineer checking a machine
use it; an NC programmer ports it to the NC's language.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from .errors import NcLinkError, NcRejected
from .register_map import Register, RegisterMap

__all__ = ["ResultRead", "read_words", "read_result", "MAX_READ"]

MAX_READ = 125  # registers in one Modbus read request


@dataclass(frozen=True)
class ResultRead:
    seq: int
    values: dict[str, Any]
    attempts: int


async def read_words(client, address: int, count: int, device_id: int = 1) -> list[int]:
    """``count`` holding registers from ``address``, in requests of at most 125."""
    out: list[int] = []
    while len(out) < count:
        n = min(MAX_READ, count - len(out))
        rr = await client.read_holding_registers(address + len(out), count=n, device_id=device_id)
        if rr.isError():
            raise NcRejected(f"read of {n} registers at {address + len(out)} answered exception "
                             f"{getattr(rr, 'exception_code', '?')}")
        out.extend(rr.registers)
    return out


async def read_result(client, register_map: RegisterMap, *, device_id: int = 1, base_address: int = 0,
                      registers: Iterable[Register] | None = None, attempts: int = 10) -> ResultRead | None:
    """A consistent published result (values by register name), or None if none is valid.

    Raises NcLinkError when the result changed under every one of ``attempts`` reads.
    """
    regs = list(registers) if registers is not None else list(register_map.result_registers())
    valid, seq = register_map.by_name["result.valid"], register_map.by_name["result.seq"]
    lo, hi = register_map.span(regs)
    head = valid.address
    for attempt in range(1, attempts + 1):
        before = await read_words(client, base_address + head, 2, device_id)
        if not before[0]:
            return None
        block = await read_words(client, base_address + lo, hi - lo, device_id)
        after = await read_words(client, base_address + head, 2, device_id)
        if after == before:
            words = {lo + i: w for i, w in enumerate(block)}
            return ResultRead(seq=before[seq.address - head], values=register_map.decode_words(words, regs),
                              attempts=attempt)
    raise NcLinkError(f"result changed during each of {attempts} reads")
