"""The ``scanhead`` command: one entry point, sub-commands contributed by the packages.

Each package that has commands exposes ``add_commands(subparsers)``; every
sub-command sets ``func(args) -> exit code``. Errors the user can fix are
printed as one line on standard error with a non-zero exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Modules that contribute sub-commands, in the order ``scanhead --help`` lists them.
COMMAND_MODULES = (
    "scanner.controller.cli",     # scan, serve
    "scanner.analyze_cli",        # analyze
    "scanner.wear.calibrate_cli",  # calibrate-corners
    "scanner.calibrate.cli",      # calibrate, capture-calibration
    "scanner.twin.cli",           # sim
    "firmware_host.cli",          # profile, firmware
    "firmware_host.cameras.cli",  # camera
    "scanner.web.cli",            # web-user
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scanhead", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("scanhead: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
