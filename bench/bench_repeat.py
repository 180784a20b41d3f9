"""Benchmark: repeatability -- one tool scanned several times, the spread of every value.

    .venv/bin/python bench/bench_repeat.py [--cache DIR] [--tool NAME] [--rig NAME] [--step-deg S] [--scans K]
        [--wear [--corner-response FILE]]

The same twin tool rendered ``K`` times with different seeds (sensor noise,
speckle) is analysed as the station does; per value the largest spread
(max - min over the scans) of its per-section readings and of the per-tooth
values the NC reads, the largest error against truth, and the values left
null. A measuring product is judged on its repeatability first: a value that
jumps between two scans of one tool (one run of the demo read a rake face
0.57 deg off, another not at all: docs/geometry.md) is a defect even when each
reading is within the floor. Scans are cached in DIR (default
``$SCANHEAD_BENCH_DIR`` or ``/tmp/scanhead_bench``; about 1 min each to render
on ``head_1280``, 1.5-2.5 min on the 2560x1920 ``default``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_geometry import _wrap, errors, scan_for  # noqa: E402  (bench_geometry's cache and truth matching)

from scanner.analysis import analyse_scan  # noqa: E402
from scanner.result_format import TOOTH_KEYS  # noqa: E402
from scanner.tool_model import load_tool, truth_stock_removal  # noqa: E402

_FIRST_SEED = 11   # bench_geometry's scans use seed 1


def _values(result: dict) -> dict[tuple, float | None]:
    """(section z or None, tooth index or None, key) -> value, for every value of the result."""
    out: dict[tuple, float | None] = {}
    for s in result["sections"]:
        for k in ("diameter_mm", "envelope_diameter_mm", "runout_mm"):
            out[(s["z_mm"], None, k)] = s.get(k)
        for t in s["teeth"]:
            for k in TOOTH_KEYS:
                out[(s["z_mm"], t["index"], k)] = t[k]
    for t in result["teeth"]:   # what the NC reads: per tooth, over the sections
        for k in ("edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg", "helix_deg"):
            out[(None, t["index"], k)] = t.get(k)
    for name, block in _depths(result.get("stock_removal")).items():
        out[(None, name[0], name[1])] = block
    return out


def _depths(stock_removal: dict | None) -> dict[tuple[int, str], float | None]:
    """(tooth index, "strategy rake/clearance_depth_mm") -> depth, from a ``stock_removal`` block."""
    out = {}
    for strategy, block in ((stock_removal or {}).get("strategies") or {}).items():
        for t in block["teeth"]:
            for k in ("rake_depth_mm", "clearance_depth_mm"):
                out[(t["index"], f"{strategy} {k}")] = t.get(k)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("SCANHEAD_BENCH_DIR", "/tmp/scanhead_bench")))
    ap.add_argument("--tool", default="endmill_4f_12")
    ap.add_argument("--rig", default="head_1280")
    ap.add_argument("--step-deg", type=float, default=2.0)
    ap.add_argument("--scans", type=int, default=4)
    ap.add_argument("--wear", action="store_true",
                    help="also the stock removal against the tool's own unworn faces (a worn --tool)")
    ap.add_argument("--corner-response", type=Path, metavar="FILE",
                    help="with --wear: the head's corner response, as scanhead analyze --corner-response")
    args = ap.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)

    readings, worst, nulls = [], {}, []
    for seed in range(_FIRST_SEED, _FIRST_SEED + args.scans):
        folder = scan_for(args.cache, f"seed {seed}", args.tool, args.rig, None, args.step_deg, seed)
        truth = json.loads((folder / "truth.json").read_text())
        heights = [s["z_mm"] for s in truth["sections"]]
        result = analyse_scan(folder, heights, reference=folder / "truth.json" if args.wear else None,
                              corner_response=args.corner_response)
        e = errors(result, truth)
        if args.wear:
            exact = _depths(truth_stock_removal(load_tool(args.tool), heights))
            for key, v in _depths(result["stock_removal"]).items():
                if v is not None and exact.get(key) is not None:
                    worst[key[1]] = max(worst.get(key[1], 0.0), abs(v - exact[key]))
        for k, v in e["err"].items():
            worst[k] = max(worst.get(k, 0.0), v)
        nulls.append(e["nulls"])
        readings.append(_values(result))
    keys = sorted(set().union(*readings), key=str)
    spread: dict[tuple[str, str], float] = {}   # (level, key) -> largest spread
    for key in keys:
        vals = [r.get(key) for r in readings]
        got = [v for v in vals if v is not None]
        if len(got) < 2:
            continue
        a = np.array([_wrap(x - got[0]) for x in got]) if key[2] == "edge_angle_deg" else np.array(got)
        r = float(np.ptp(a))
        level = "tooth" if key[0] is None else "section"
        spread[level, key[2]] = max(spread.get((level, key[2]), 0.0), r)
    print(f"repeatability, {args.tool} on {args.rig} at {args.step_deg:g} deg, {args.scans} scans "
          f"(seeds {_FIRST_SEED}-{_FIRST_SEED + args.scans - 1}): largest spread (max - min over the scans) per "
          "section value, per tooth value (what the NC reads), and the largest error against truth")
    for k in sorted({k for _, k in spread} | set(worst)):
        unit, scale = ("um", 1000.0) if k.endswith("_mm") else ("deg", 1.0)
        def cell(v: float | None) -> str:
            return "      -" if v is None else f"{scale * v:7.3f}"
        print(f"  {k.rsplit('_', 1)[0]:18s} spread per section {cell(spread.get(('section', k)))}, per tooth "
              f"{cell(spread.get(('tooth', k)))} {unit:3s} | error {cell(worst.get(k))} {unit}")
    print(f"  values left null per scan: {nulls}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
