"""File-backed NOR flash of the emulated head, with power loss at any byte.

The emulated firmware (:mod:`firmware_host.head.emulator`) and the simulated DFU bootloader
(:mod:`firmware_host.dfu.sim`) keep their persistent state here, so a test can
cut the power in the middle of any write and boot a fresh firmware from what
the file then holds.
"""
from __future__ import annotations

import os
import random
from pathlib import Path

__all__ = ["Flash", "PowerCut", "PAGE_SIZE", "FLASH_SIZE"]

#: Erase granularity of the emulated part (bytes).
PAGE_SIZE = 256
#: Size of the emulated flash; the layout in :mod:`.store` fits in it.
FLASH_SIZE = 512 * 1024


class PowerCut(Exception):
    """The supply failed during a flash operation; nothing more is written."""


class Flash:
    """NOR semantics: erased bytes read 0xFF, programming only clears bits.

    ``cut_power_after(n)`` arms a power cut: the ``n``-th next programmed or
    erased byte is left torn (random value) and :class:`PowerCut` is raised;
    every later write raises too until :meth:`restore_power`.
    """

    def __init__(self, path: str | os.PathLike, size: int = FLASH_SIZE, seed: int = 0):
        self.path = Path(path)
        self.size = size
        if not self.path.exists() or self.path.stat().st_size != size:
            old = self.path.read_bytes()[:size] if self.path.exists() else b""
            self.path.write_bytes(old + b"\xff" * (size - len(old)))
        self._file = open(self.path, "r+b")
        self._rng = random.Random(seed)
        self._budget: int | None = None
        self.bytes_written = 0  # programmed + erased bytes since creation

    def close(self) -> None:
        self._file.close()

    def cut_power_after(self, n_bytes: int | None) -> None:
        self._budget = n_bytes

    def restore_power(self) -> None:
        self._budget = None

    @property
    def powered(self) -> bool:
        return self._budget is None or self._budget > 0

    def read(self, offset: int, length: int) -> bytes:
        self._check(offset, length)
        self._file.seek(offset)
        return self._file.read(length)

    def program(self, offset: int, data: bytes) -> None:
        old = self.read(offset, len(data))
        self._store(offset, bytes(a & b for a, b in zip(old, data)))

    def erase(self, offset: int, length: int) -> None:
        if offset % PAGE_SIZE or length % PAGE_SIZE:
            raise ValueError(f"erase of {length} bytes at {offset:#x} is not page aligned")
        self._check(offset, length)
        self._store(offset, b"\xff" * length)

    def _store(self, offset: int, data: bytes) -> None:
        n = len(data)
        if self._budget == 0:
            raise PowerCut("flash written without power")
        if self._budget is not None and self._budget <= n:
            keep = self._budget
            torn = bytes([self._rng.randrange(256)]) if keep < n else b""
            self._budget = 0
            self._write(offset, data[:keep] + torn)
            raise PowerCut(f"power lost at byte {keep} of a {n}-byte write at {offset:#x}")
        if self._budget is not None:
            self._budget -= n
        self._write(offset, data)

    def _write(self, offset: int, data: bytes) -> None:
        self._file.seek(offset)
        self._file.write(data)
        self._file.flush()
        self.bytes_written += len(data)

    def _check(self, offset: int, length: int) -> None:
        if offset < 0 or length < 0 or offset + length > self.size:
            raise ValueError(f"flash access {offset:#x}+{length} outside {self.size:#x}")
