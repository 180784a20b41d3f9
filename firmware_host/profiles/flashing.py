"""Profiles into the head: chunked, CRC-checked, read back, A/B, atomic activation.

The host checks schema and signature before sending anything; the firmware
checks CRC and signature again before it marks the slot valid, and only a
valid slot can be activated (one boot-record write, see
:mod:`firmware_host.flash.store`). A failure or power cut anywhere leaves the
previously active profile active.
"""
from __future__ import annotations

import logging
import struct
import zlib
from dataclasses import dataclass

from ..head.link import HeadLink, HeadProtocolError, HeadRefused, HeadReset
from ..head.protocol import MAX_CHUNK, Cmd, ErrorCode
from ..flash import Kind, SlotState
from .schemas import parse_profile
from .signing import TrustedKeys, verify_profile

__all__ = ["FlashError", "SlotEntry", "KINDS", "flash_profile", "list_slots", "activate_slot", "pull_profile"]

log = logging.getLogger(__name__)

KINDS = {"family": Kind.FAMILY, "head": Kind.HEAD, "drive": Kind.DRIVE}
_NAMES = {v: k for k, v in KINDS.items()}
_LIST_ENTRY = struct.Struct("<BBBBII")
_LIST_ORDER = tuple((kind, slot) for kind in KINDS.values() for slot in (0, 1))  # docs/head_protocol.md


class FlashError(Exception):
    """The profile was not flashed; the previously active one stays active."""


@dataclass(frozen=True)
class SlotEntry:
    kind: str          # family | head | drive
    slot: str          # A | B
    state: SlotState
    active: bool
    length: int
    crc32: int


def _slot_index(slot: str | int) -> int:
    if slot in ("A", "a", 0):
        return 0
    if slot in ("B", "b", 1):
        return 1
    raise ValueError(f"slot must be A or B, got {slot!r}")


def flash_profile(head: HeadLink, kind: str, data: bytes, trusted: TrustedKeys, *, source: str = "<profile>",
                  activate: bool = True, attempts: int = 3) -> SlotEntry:
    """Write a signed profile into the inactive slot of ``kind`` and (by default)
    activate it; return the slot as the head reports it afterwards."""
    parse_profile(kind, data, source)
    verify_profile(data, trusted)
    code, crc = KINDS[kind], zlib.crc32(data)
    for attempt in range(1, attempts + 1):
        try:
            slot = _transfer(head, code, data, crc)
            break
        except (HeadRefused, HeadReset) as exc:  # a reset loses the open transfer: BEGIN again
            if isinstance(exc, HeadRefused) and exc.code != ErrorCode.NO_SESSION or attempt == attempts:
                raise
            log.warning("head lost the transfer (%s); starting again (%d/%d)", exc, attempt, attempts)
        except FlashError:
            if attempt == attempts:
                raise
            log.warning("read-back mismatch; writing again (%d/%d)", attempt, attempts)
    if activate:
        head.request(Cmd.PROFILE_ACTIVATE, struct.pack("<BB", code, slot))
    entry = next(e for e in list_slots(head) if e.kind == kind and e.slot == "AB"[slot])
    if entry.state is not SlotState.VALID or entry.crc32 != crc or entry.active != activate:
        raise FlashError(f"head reports {kind} slot {entry.slot} as {entry.state.name}, "
                         f"active={entry.active}, crc {entry.crc32:08x} (expected {crc:08x})")
    return entry


def _transfer(head: HeadLink, code: Kind, data: bytes, crc: int) -> int:
    answer = head.request(Cmd.PROFILE_BEGIN, struct.pack("<BII", code, len(data), crc))
    if len(answer) != 3:
        raise HeadProtocolError(f"PROFILE_BEGIN answer of {len(answer)} bytes, not 3")
    slot, chunk = struct.unpack("<BH", answer)
    if not 1 <= chunk <= MAX_CHUNK:
        raise HeadProtocolError(f"head answered PROFILE_BEGIN with chunk {chunk}: a frame carries 1..{MAX_CHUNK}")
    for off in range(0, len(data), chunk):
        head.request(Cmd.PROFILE_WRITE, struct.pack("<BBI", code, slot, off) + data[off:off + chunk])
    back = _read(head, code, slot, len(data), chunk)
    if back != data:
        bad = next(i for i, (a, b) in enumerate(zip(back, data)) if a != b)
        raise FlashError(f"read back differs from the profile at byte {bad}")
    head.request(Cmd.PROFILE_COMMIT, struct.pack("<BB", code, slot))
    return slot


def _read(head: HeadLink, code: Kind, slot: int, length: int, chunk: int) -> bytes:
    out = bytearray()
    while len(out) < length:
        n = min(chunk, length - len(out))
        got = head.request(Cmd.PROFILE_READ, struct.pack("<BBIH", code, slot, len(out), n))
        if len(got) != n:  # a short answer would have this loop ask forever
            raise HeadProtocolError(f"head answered a PROFILE_READ of {n} bytes with {len(got)}")
        out += got
    return bytes(out)


def list_slots(head: HeadLink) -> list[SlotEntry]:
    p = head.request(Cmd.PROFILE_LIST)
    if len(p) != _LIST_ENTRY.size * len(_LIST_ORDER):
        raise HeadProtocolError(f"PROFILE_LIST answer of {len(p)} bytes, not {len(_LIST_ORDER)} entries")
    entries = []
    for (kind, slot, state, active, length, crc), expected in zip(_LIST_ENTRY.iter_unpack(p), _LIST_ORDER):
        if (kind, slot) != expected or state not in SlotState._value2member_map_:
            raise HeadProtocolError(f"PROFILE_LIST entry kind {kind} slot {slot} state {state}: the order is "
                                    f"{_LIST_ORDER}, states 0..2")
        entries.append(SlotEntry(_NAMES[Kind(kind)], "AB"[slot], SlotState(state), bool(active), length, crc))
    return entries


def activate_slot(head: HeadLink, kind: str, slot: str | int) -> None:
    """Make ``slot`` of ``kind`` active (roll back/forward); refused unless it is valid."""
    head.request(Cmd.PROFILE_ACTIVATE, struct.pack("<BB", KINDS[kind], _slot_index(slot)))


def pull_profile(head: HeadLink, kind: str, slot: str | int | None = None) -> bytes:
    """The bytes of a valid slot (the active one by default), exactly as flashed."""
    entries = [e for e in list_slots(head) if e.kind == kind]
    entry = next((e for e in entries if e.active), None) if slot is None else entries[_slot_index(slot)]
    if entry is None or entry.state is not SlotState.VALID:
        raise FlashError(f"no valid {kind} profile {'active' if slot is None else f'in slot {slot}'} on the head")
    data = _read(head, KINDS[kind], _slot_index(entry.slot), entry.length, head.identity.max_chunk)
    if zlib.crc32(data) != entry.crc32:
        raise FlashError(f"pulled {kind} profile does not match its CRC")
    return data
