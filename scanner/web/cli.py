"""``scanhead web-user``: add or replace a service user in the station's users file (scrypt hash only)."""
from __future__ import annotations

import getpass
import sys

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    p = subparsers.add_parser("web-user", help="add or replace a service user of the web pages",
                              description="Store USER's password, hashed (scrypt), in the station's users file "
                                          "(its [web] credentials). The password is asked twice on the terminal, "
                                          "or read as one line from standard input when that is not a terminal.")
    p.add_argument("user")
    p.add_argument("--station", required=True, help="station configuration TOML (names the users file)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from scanner.controller.station_config import load_station
    from scanner.toml_schema import SchemaError
    from scanner.web.auth import Users

    try:
        cfg = load_station(args.station)
    except (SchemaError, ValueError) as exc:
        print(f"scanhead web-user: {exc}", file=sys.stderr)
        return 2
    rel = cfg.raw["web"]["credentials"]
    if not rel:
        print(f"scanhead web-user: {cfg.source}: web.credentials names no users file", file=sys.stderr)
        return 2
    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {args.user}: ")
        if getpass.getpass("again: ") != password:
            print("scanhead web-user: the two passwords differ", file=sys.stderr)
            return 2
    else:
        password = sys.stdin.readline().rstrip("\n")
    if len(password) < 8:
        print("scanhead web-user: a password needs at least 8 characters", file=sys.stderr)
        return 2
    path = cfg.path(rel)
    Users(path).set(args.user, password)
    print(f"{path}: {args.user} stored")
    return 0
