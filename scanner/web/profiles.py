"""The service pages' profile actions: list, validate, flash into the head, activate a slot.

The same functions as ``scanhead profile ...`` (firmware_host.profiles) on the station's own head link.
"""
from __future__ import annotations

from pathlib import Path

from firmware_host.profiles.flashing import activate_slot, flash_profile, list_slots
from firmware_host.profiles.schemas import PROFILE_FOLDERS, parse_profile
from firmware_host.profiles.signing import load_public_keys, split_signed, verify_profile
from scanner.paths import profiles_dir

__all__ = ["ProfileActionError", "list_profiles", "validate", "flash", "activate", "slots"]


class ProfileActionError(Exception):
    """What the engineer reads when an action is refused or fails."""


def list_profiles() -> list[dict]:
    """Every flashable profile in the profiles folder: kind, path (relative), size."""
    root = profiles_dir()
    out = []
    for folder, kind in sorted(PROFILE_FOLDERS.items()):
        for p in sorted((root / folder).glob("*.toml")):
            out.append({"kind": kind, "path": str(p.relative_to(root)), "bytes": p.stat().st_size})
    return out


def _resolve(rel: str) -> tuple[Path, str]:
    """A profile named by the form: only the listed files (no path from outside the profiles folder)."""
    known = {p["path"]: p["kind"] for p in list_profiles()}
    if rel not in known:
        raise ProfileActionError(f"{rel!r} is not one of the station's profiles")
    return profiles_dir() / rel, known[rel]


def validate(rel: str) -> str:
    path, kind = _resolve(rel)
    data = path.read_bytes()
    try:
        parse_profile(kind, data, rel)
        kid = split_signed(data)[1]
        verify_profile(data, load_public_keys(profiles_dir() / "keys"))
    except Exception as exc:  # SchemaError, SignatureError: the text says what is wrong
        raise ProfileActionError(f"{rel}: {exc}") from None
    return f"{rel}: valid {kind} profile, signed by {kid}"


def flash(head, rel: str, activate: bool) -> str:
    path, kind = _resolve(rel)
    try:
        e = flash_profile(head, kind, path.read_bytes(), load_public_keys(profiles_dir() / "keys"), source=rel,
                          activate=activate)
    except Exception as exc:
        raise ProfileActionError(f"{rel}: not flashed: {type(exc).__name__}: {exc}") from None
    return f"{rel}: flashed into {kind} slot {e.slot}, {e.length} bytes, crc {e.crc32:08x}, " \
           f"{'active' if e.active else 'not active'}"


def activate(head, kind: str, slot: str) -> str:
    try:
        activate_slot(head, kind, slot)
    except Exception as exc:
        raise ProfileActionError(f"{kind} slot {slot}: not activated: {type(exc).__name__}: {exc}") from None
    return f"{kind} slot {slot} active"


def slots(head) -> list | str:
    try:
        return list_slots(head)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
