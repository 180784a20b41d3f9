"""``scanhead profile ...`` and ``scanhead firmware update``: the service engineer's commands.

Every command returns an exit code; a problem the user can fix is one line on
standard error (exit 1).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

from .dfu import DfuError, DfuUpdater, ImageError, PyUsbTransport
from .head import HeadError, HeadLink
from .profiles.flashing import KINDS, FlashError, activate_slot, flash_profile, list_slots, pull_profile
from .profiles.schemas import kind_of_path, parse_profile
from .profiles.signing import SignatureError, load_private_key, load_public_keys, sign_profile, split_signed, verify_profile

__all__ = ["add_commands"]

#: udev names the head's CDC-ACM port so (deploy/udev/90-scanhead.rules).
DEFAULT_PORT = "/dev/scanhead-mcu"
#: USB ids of the head: vendor, runtime product, DFU-mode product (same udev rules).
USB_VENDOR, USB_PRODUCTS = 0x1209, (0x5C4E, 0x5C4F)
_ERRORS = (SchemaError, SignatureError, HeadError, FlashError, DfuError, ImageError, OSError, ValueError)


def add_commands(subparsers) -> None:
    port = argparse.ArgumentParser(add_help=False)
    port.add_argument("--port", default=os.environ.get("SCANHEAD_HEAD_PORT", DEFAULT_PORT),
                      help=f"head serial port or pyserial URL (default $SCANHEAD_HEAD_PORT or {DEFAULT_PORT})")
    kinds = sorted(KINDS)

    prof = subparsers.add_parser("profile", help="validate, sign and flash profiles into the head")
    psub = prof.add_subparsers(dest="profile_command", metavar="ACTION", required=True)
    p = psub.add_parser("validate", help="check schema and signature of profile files")
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--kind", choices=kinds, help="default: from the folder (families/heads/drives)")
    p.set_defaults(func=_guard(_validate))
    p = psub.add_parser("sign", help="sign profile files in place with a private key")
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--key", type=Path, required=True, help="Ed25519 private key (PEM)")
    p.add_argument("--kind", choices=kinds)
    p.set_defaults(func=_guard(_sign))
    p = psub.add_parser("flash", parents=[port], help="write a signed profile into the head and activate it")
    p.add_argument("file", type=Path)
    p.add_argument("--kind", choices=kinds)
    p.add_argument("--no-activate", action="store_true", help="write and verify only")
    p.set_defaults(func=_guard(_flash))
    p = psub.add_parser("list", parents=[port], help="show the head's profile slots")
    p.set_defaults(func=_guard(_list))
    p = psub.add_parser("activate", parents=[port], help="make a valid slot active (roll back)")
    p.add_argument("kind", choices=kinds)
    p.add_argument("slot", choices=["A", "B"])
    p.set_defaults(func=_guard(_activate))
    p = psub.add_parser("pull", parents=[port], help="read a profile back from the head")
    p.add_argument("kind", choices=kinds)
    p.add_argument("--slot", choices=["A", "B"], help="default: the active slot")
    p.add_argument("--out", type=Path, help="default: standard output")
    p.set_defaults(func=_guard(_pull))

    fw = subparsers.add_parser("firmware", help="head firmware")
    fsub = fw.add_subparsers(dest="firmware_command", metavar="ACTION", required=True)
    p = fsub.add_parser("update", parents=[port], help="install a signed firmware image over USB DFU")
    p.add_argument("image", type=Path)
    p.add_argument("--hardware-id", help="default: ask the head over --port")
    p.set_defaults(func=_guard(_firmware_update))


def _guard(fn):
    def run(args) -> int:
        try:
            return fn(args)
        except _ERRORS as exc:
            print(f"scanhead: {exc}", file=sys.stderr)
            return 1
    return run


def _trusted():
    return load_public_keys(profiles_dir() / "keys")


def _kind(args, path: Path) -> str:
    return args.kind or kind_of_path(path)


def _validate(args) -> int:
    trusted, bad = _trusted(), 0
    for path in args.files:
        try:
            data = path.read_bytes()
            parse_profile(_kind(args, path), data, str(path))
            kid = split_signed(data)[1]
            verify_profile(data, trusted)
            print(f"{path}: ok ({_kind(args, path)}, signed by {kid})")
        except (SchemaError, SignatureError, OSError) as exc:
            bad += 1
            print(f"{path}: {exc}" if isinstance(exc, SignatureError) else str(exc), file=sys.stderr)
    return 1 if bad else 0


def _sign(args) -> int:
    key = load_private_key(args.key)
    for path in args.files:
        data = path.read_bytes()
        parse_profile(_kind(args, path), data, str(path))  # never sign a broken profile
        path.write_bytes(sign_profile(data, key))
        print(f"{path}: signed")
    return 0


def _flash(args) -> int:
    kind = _kind(args, args.file)
    with HeadLink(args.port) as head:
        e = flash_profile(head, kind, args.file.read_bytes(), _trusted(), source=str(args.file),
                          activate=not args.no_activate)
    print(f"{args.file}: {kind} slot {e.slot}, {e.length} bytes, crc {e.crc32:08x}, "
          f"{'active' if e.active else 'not active'}")
    return 0


def _list(args) -> int:
    with HeadLink(args.port) as head:
        for e in list_slots(head):
            mark = "*" if e.active else " "
            print(f"{mark} {e.kind:<7} {e.slot}  {e.state.name.lower():<8} {e.length:6d} bytes  crc {e.crc32:08x}")
    return 0


def _activate(args) -> int:
    with HeadLink(args.port) as head:
        activate_slot(head, args.kind, args.slot)
    print(f"{args.kind} slot {args.slot} active")
    return 0


def _pull(args) -> int:
    with HeadLink(args.port) as head:
        data = pull_profile(head, args.kind, args.slot)
    if args.out:
        args.out.write_bytes(data)
    else:
        sys.stdout.write(data.decode("utf-8", "replace"))
    return 0


def _firmware_update(args) -> int:
    image = args.image.read_bytes()
    hwid = args.hardware_id
    if hwid is None:
        with HeadLink(args.port) as head:
            hwid = head.identity.hardware_id
    installed = DfuUpdater(PyUsbTransport(USB_VENDOR, USB_PRODUCTS), _trusted(), hwid).update(image)
    print(f"firmware {'.'.join(map(str, installed.version))} installed on {hwid}")
    return 0
