"""``scanhead sim``: render twin scans, list presets, print observability maps."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    sim = subparsers.add_parser("sim", help="the optical twin: render scans of tool models",
                                description="The optical twin: ray-cast laser frames of a tool model on a rig.")
    sub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")

    render = sub.add_parser("render", help="render a regrind-scan/1 folder and truth.json",
                            description="Render a twin scan (regrind-scan/1) with truth.json beside scan.json.")
    render.add_argument("--tool", help="tool preset name or tool TOML file")
    render.add_argument("--out", type=Path, help="scan folder to write (must not exist or be empty)")
    render.add_argument("--step-deg", type=float, default=1.0, help="axis step (deg), default 1")
    render.add_argument("--rig", default=None, help="rig preset or rig TOML file (default: the product rig)")
    render.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    render.add_argument("--workers", type=int, default=2, help="render processes (default 2)")
    render.add_argument("--list", action="store_true", help="list tool presets and rigs and exit")
    render.set_defaults(func=_render)

    observe = sub.add_parser("observe", help="which tooth faces the laser lights and the cameras see",
                             description="Observability map of a tool on a rig: per tooth face, the % lit "
                                         "and the % lit and seen per camera.")
    observe.add_argument("--tool", help="tool preset name or tool TOML file")
    observe.add_argument("--rig", default=None, help="rig preset or rig TOML file (default: the product rig)")
    observe.add_argument("--study", action="store_true",
                         help="instead: sweep the sheet offset over 6..25 mm tools with rakes 0..15 deg")
    observe.set_defaults(func=_observe)


def _fail(message: str) -> int:
    print(f"scanhead sim: {message}", file=sys.stderr)
    return 2


def _load(tool_name: str | None, rig_name: str | None):
    from scanner.tool_model import load_tool
    from scanner.twin.rig import DEFAULT_RIG, load_rig

    if not tool_name:
        raise ValueError("--tool is required")
    return load_tool(tool_name), load_rig(rig_name or DEFAULT_RIG)


def _render(args: argparse.Namespace) -> int:
    from scanner.tool_model import list_tools
    from scanner.twin.rig import DEFAULT_RIG, list_rigs, load_rig

    if args.list:
        print("tools:")
        for name in list_tools():
            print(f"  {name}")
        print("rigs:")
        for name in list_rigs():
            mark = "  (default)" if name == DEFAULT_RIG else ""
            print(f"  {name:<12} {load_rig(name).description}{mark}")
        return 0
    if args.out is None:
        return _fail("--out is required")
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        return _fail(f"{args.out}: exists and is not an empty folder; choose another --out")
    try:
        tool, rig = _load(args.tool, args.rig)
    except (ValueError, OSError) as exc:  # SchemaError and ToolModelError are ValueErrors
        return _fail(str(exc))
    if not args.step_deg > 0 or not args.workers > 0:
        return _fail("--step-deg and --workers must be > 0")
    from scanner.twin.scan import render_scan, truth_heights_mm

    try:
        truth_heights_mm(tool, rig)  # the rig must see the fluted zone; checked before any frame
    except ValueError as exc:
        return _fail(str(exc))

    def progress(done: int, total: int) -> None:
        if done == total or done % max(total // 20, 1) == 0:
            print(f"\rrendering {done}/{total} steps", end="\n" if done == total else "", file=sys.stderr, flush=True)

    out = render_scan(tool, rig, args.out, step_deg=args.step_deg, seed=args.seed, workers=args.workers,
                      progress=progress)
    print(f"{out}: {tool.name} on rig {rig.name}, truth in {out / 'truth.json'}")
    return 0


def _observe(args: argparse.Namespace) -> int:
    from scanner.twin.observe import format_observability, format_study, observability, sheet_offset_study

    try:
        tool, rig = _load(args.tool or ("endmill_4f_12" if args.study else None), args.rig)
    except (ValueError, OSError) as exc:
        return _fail(str(exc))
    if args.study:
        study = sheet_offset_study(tool, rig, [0.5, 0.0, -0.5, -1.0, -1.5, -2.0, -2.25, -2.5, -2.75, -3.0])
        print(f"sheet offset study on {rig.name} (tools: {tool.name} scaled; % of rake faces / lands measured)")
        print("\n".join(format_study(study)))
        return 0
    print(f"{tool.name} on rig {rig.name} (sheet {rig.calibration.laser.to_list()})")
    print("\n".join(format_observability(observability(tool, rig), list(rig.calibration.cameras))))
    return 0
