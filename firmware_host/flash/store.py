"""What the head firmware keeps in flash: A/B slots and the boot record.

Layout (all offsets in bytes; see ``docs/profiles.md``)::

    0x00000  boot record copy 0 (one page)
    0x00100  boot record copy 1 (one page)
    0x00200  profile slots: kind FAMILY, HEAD, DRIVE x slot A, B (32 KiB each)
    0x30200  firmware slots A, B (96 KiB each)

A slot is a header page (magic, kind, length, CRC-32 of the data, CRC of the
header) followed by the data. The header is programmed only after the data
has been written and its CRC and signature verified, so a slot is either
valid or recognisably not.

The boot record names the active slot of every kind. Two copies alternate
and carry a sequence number and a CRC; activation writes the copy *not*
holding the current state, so a power cut at any byte leaves the newest
intact copy, i.e. either the previous or the new activation, never neither.
Slots are only ever erased when inactive.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable

from .memory import PAGE_SIZE, Flash

__all__ = ["Kind", "SlotState", "SlotInfo", "StoreError", "FlashStore", "SLOT_CAPACITY"]


class Kind(IntEnum):
    FAMILY = 1
    HEAD = 2
    DRIVE = 3
    FIRMWARE = 4


class SlotState(IntEnum):
    EMPTY = 0
    VALID = 1
    INVALID = 2


_RECORDS = (0x00000, 0x00100)
_PROFILE_BASE = 0x00200
_PROFILE_SLOT = 32 * 1024
_FIRMWARE_BASE = _PROFILE_BASE + 6 * _PROFILE_SLOT
_FIRMWARE_SLOT = 96 * 1024
#: Bytes of data a slot of each kind holds (the header page excluded).
SLOT_CAPACITY = {k: (_FIRMWARE_SLOT if k is Kind.FIRMWARE else _PROFILE_SLOT) - PAGE_SIZE for k in Kind}

_REC = struct.Struct("<4sI4B")      # magic, seq, active slot per kind (0xFF = none)
_HDR = struct.Struct("<4sBBHII")    # magic, kind, slot, reserved, length, data crc
_REC_MAGIC, _HDR_MAGIC, _NONE = b"BOOT", b"SLOT", 0xFF


class StoreError(Exception):
    """A slot operation the firmware refuses; ``reason`` is one of the NAK names."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


@dataclass(frozen=True)
class SlotInfo:
    kind: Kind
    slot: int
    state: SlotState
    active: bool
    length: int
    crc32: int


def _slot_base(kind: Kind, slot: int) -> int:
    if slot not in (0, 1):
        raise StoreError("BAD_ARG", f"slot {slot} is not 0 (A) or 1 (B)")
    if kind is Kind.FIRMWARE:
        return _FIRMWARE_BASE + slot * _FIRMWARE_SLOT
    return _PROFILE_BASE + ((kind - 1) * 2 + slot) * _PROFILE_SLOT


class FlashStore:
    """Slots and boot record over a :class:`Flash`.

    ``verify(kind, data)`` returns ``None`` when the data may become active
    (signature and, for firmware, hardware id checked) or the reason not.
    """

    def __init__(self, flash: Flash, verify: Callable[[Kind, bytes], str | None]):
        self.flash = flash
        self._verify = verify

    # -- boot record -------------------------------------------------------
    def _records(self) -> list[tuple[int, int, list[int]]]:
        out = []
        for i, addr in enumerate(_RECORDS):
            raw = self.flash.read(addr, _REC.size + 4)
            (crc,) = struct.unpack_from("<I", raw, _REC.size)
            magic, seq, *active = _REC.unpack_from(raw)
            if magic == _REC_MAGIC and zlib.crc32(raw[:_REC.size]) == crc:
                out.append((seq, i, active))
        return sorted(out, reverse=True)

    def active_slot(self, kind: Kind) -> int | None:
        recs = self._records()
        if not recs:
            return None
        slot = recs[0][2][kind - 1]
        return None if slot == _NONE else slot

    def activate(self, kind: Kind, slot: int) -> None:
        info = self.slot_info(kind, slot)
        if info.state is not SlotState.VALID:
            raise StoreError("SLOT", f"{kind.name} slot {'AB'[slot]} is {info.state.name.lower()}")
        recs = self._records()
        seq, current, active = recs[0] if recs else (0, 1, [_NONE] * len(Kind))
        active = list(active)
        active[kind - 1] = slot
        target = _RECORDS[1 - current]
        body = _REC.pack(_REC_MAGIC, seq + 1, *active)
        self.flash.erase(target, PAGE_SIZE)
        self.flash.program(target, body + struct.pack("<I", zlib.crc32(body)))

    # -- slots -------------------------------------------------------------
    def inactive_slot(self, kind: Kind) -> int:
        return 1 if self.active_slot(kind) == 0 else 0

    def erase(self, kind: Kind, slot: int, offset: int, length: int) -> None:
        """Erase the pages holding data ``offset .. offset + length`` of an inactive
        slot, and its header page when ``offset`` is 0 (a new image starts)."""
        if self.active_slot(kind) == slot:
            raise StoreError("SLOT", f"{kind.name} slot {'AB'[slot]} is active; not erased")
        if offset % PAGE_SIZE or length <= 0:
            raise StoreError("BAD_ARG", f"erase of {length} bytes at {offset} is not page aligned")
        self._range(kind, offset, length)
        start = 0 if offset == 0 else PAGE_SIZE + offset
        end = PAGE_SIZE + offset + -(-length // PAGE_SIZE) * PAGE_SIZE
        self.flash.erase(_slot_base(kind, slot) + start, end - start)

    def write(self, kind: Kind, slot: int, offset: int, data: bytes) -> None:
        if self.active_slot(kind) == slot:
            raise StoreError("SLOT", f"{kind.name} slot {'AB'[slot]} is active; not written")
        self._range(kind, offset, len(data))
        self.flash.program(_slot_base(kind, slot) + PAGE_SIZE + offset, data)

    def read(self, kind: Kind, slot: int, offset: int, length: int) -> bytes:
        self._range(kind, offset, length)
        return self.flash.read(_slot_base(kind, slot) + PAGE_SIZE + offset, length)

    def commit(self, kind: Kind, slot: int, length: int, crc32: int) -> None:
        """Check the written data and program the header that makes the slot valid."""
        self._range(kind, 0, length)
        data = self.read(kind, slot, 0, length)
        if zlib.crc32(data) != crc32:
            raise StoreError("VERIFY", f"data CRC {zlib.crc32(data):08x} != announced {crc32:08x}")
        reason = self._verify(kind, data)
        if reason:
            raise StoreError("SIGNATURE", reason)
        hdr = _HDR.pack(_HDR_MAGIC, kind, slot, 0, length, crc32)
        self.flash.program(_slot_base(kind, slot), hdr + struct.pack("<I", zlib.crc32(hdr)))

    def slot_info(self, kind: Kind, slot: int) -> SlotInfo:
        state, length, crc = self._check_slot(kind, slot)
        return SlotInfo(kind, slot, state, self.active_slot(kind) == slot, length, crc)

    def active_data(self, kind: Kind) -> bytes | None:
        """The active slot's data if it is valid, else ``None``."""
        slot = self.active_slot(kind)
        if slot is None:
            return None
        state, length, _ = self._check_slot(kind, slot)
        return self.read(kind, slot, 0, length) if state is SlotState.VALID else None

    def _check_slot(self, kind: Kind, slot: int) -> tuple[SlotState, int, int]:
        raw = self.flash.read(_slot_base(kind, slot), _HDR.size + 4)
        if raw == b"\xff" * len(raw):
            return SlotState.EMPTY, 0, 0
        magic, k, s, _, length, crc = _HDR.unpack_from(raw)
        (hcrc,) = struct.unpack_from("<I", raw, _HDR.size)
        if (magic != _HDR_MAGIC or zlib.crc32(raw[:_HDR.size]) != hcrc or k != kind or s != slot
                or not 0 < length <= SLOT_CAPACITY[kind]):
            return SlotState.INVALID, 0, 0
        data = self.read(kind, slot, 0, length)
        if zlib.crc32(data) != crc or self._verify(kind, data):
            return SlotState.INVALID, length, crc
        return SlotState.VALID, length, crc

    def _range(self, kind: Kind, offset: int, length: int) -> None:
        if offset < 0 or length < 0 or offset + length > SLOT_CAPACITY[kind]:
            raise StoreError("BAD_ARG", f"{offset}+{length} outside the {kind.name} slot")
