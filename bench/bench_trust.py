"""Benchmark: shiny tools with stray light, before and after its rejection, and the trust gate's verdict.

    .venv/bin/python bench/bench_trust.py [--cache DIR] [--step 2] [--only LABEL ...]

Classes (twin tools on the 1280x960 head): the clean stripe, the stripe
saturated about 5.5x full scale with stray streaks and glints at random places
(``head_1280_shiny``), the same on other tools, and stray light ten times
denser, which no rejection can undo and the gate must refuse. Each scan is
analysed twice from the same frames: "before" keeps every extracted point and
publishes whatever comes out (the product before the trust gate), "after" is
the product (stray light rejected, then the gate). Neither is given the tool's
family, as ``scanhead analyze`` of a scan from elsewhere is not: the gate's
checks on the scan alone. Per value: the largest and the rms error against ``truth.json``
over teeth and sections, and the share of the values truth holds that were
reported. Scans are rendered once into the cache (default
``$SCANHEAD_BENCH_DIR`` or ``/tmp/scanhead_bench``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from scanner.analysis import analyse_scan
from scanner.result_format import TOOTH_KEYS
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool
from scanner.trust import ScanNotTrusted, TrustLimits
from scanner.twin import load_rig
from scanner.twin.scan import render_scan
from scanner.vision import build_cloud
from scanner.vision.stray import StrayParams

DENSE = {"stray_streaks_per_frame": 40.0, "stray_glints_per_frame": 40.0}
# label, tool, rig, optics changes
CLASSES = [
    ("4f12 clean", "endmill_4f_12", "head_1280", {}),
    ("4f12 shiny", "endmill_4f_12", "head_1280_shiny", {}),
    ("3f8 shiny", "endmill_3f_8", "head_1280_shiny", {}),
    ("5f16 clean", "endmill_5f_16", "head_1280", {}),
    ("3f10 runout clean", "endmill_3f_10_runout", "head_1280", {}),
    ("5f16 shiny", "endmill_5f_16", "head_1280_shiny", {}),
    ("4f12 shiny dense", "endmill_4f_12", "head_1280_shiny", DENSE),
]
VALUES = [("edge_distance_mm", 1000.0, "edge um"), ("diameter_mm", 1000.0, "diam um"),
          ("rake_deg", 1.0, "rake"), ("clearance_deg", 1.0, "clear"), ("wedge_deg", 1.0, "wedge"),
          ("helix_deg", 1.0, "helix")]
NO_GATE = TrustLimits(max_contradicted=1.0, max_stray=1.0, max_runout_rel=math.inf, max_helix_dev_deg=math.inf,
                      max_pitch_dev_deg=math.inf, family_helix_deg=math.inf, family_diameter_rel=math.inf)


def scan_for(cache: Path, tool: str, rig: str, changes: dict, step: float, seed: int) -> Path:
    tag = "".join(f"_{k.split('_')[1]}{v:g}" for k, v in sorted(changes.items()))
    folder = cache / f"{tool}__{rig}{tag}__{step:g}deg__seed{seed}"
    if (folder / "truth.json").exists():
        return folder
    t0 = time.perf_counter()
    print(f"  rendering {folder.name} ...", file=sys.stderr, flush=True)
    r = load_rig(rig)
    render_scan(load_tool(tool), r.with_optics(**changes) if changes else r, folder.with_suffix(".part"),
                step_deg=step, seed=seed, workers=2)
    folder.with_suffix(".part").rename(folder)
    print(f"  rendered in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return folder


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def compare(result: dict, truth: dict) -> dict:
    """Per value: errors against truth (teeth matched by edge angle), how many truth holds, how many reported."""
    errs: dict[str, list[float]] = {k: [] for k, _, _ in VALUES}
    held = {k: 0 for k, _, _ in VALUES}
    for s, u in zip(result["sections"], truth["sections"]):
        if u.get("diameter_mm") is not None:
            held["diameter_mm"] += 1
            if s.get("diameter_mm") is not None:
                errs["diameter_mm"].append(s["diameter_mm"] - u["diameter_mm"])
        for v in u["teeth"]:
            near = [t for t in s["teeth"] if t["edge_angle_deg"] is not None
                    and abs(_wrap(t["edge_angle_deg"] - v["edge_angle_deg"])) < 180.0 / max(len(u["teeth"]), 1)]
            t = min(near, key=lambda t: abs(_wrap(t["edge_angle_deg"] - v["edge_angle_deg"]))) if near else None
            for k in TOOTH_KEYS:
                if k not in held or v.get(k) is None:
                    continue
                held[k] += 1
                if t is not None and t.get(k) is not None:
                    errs[k].append(t[k] - v[k])
    for v in truth["teeth"]:
        if v.get("helix_deg") is not None:
            held["helix_deg"] += 1
    for t in result["teeth"]:
        if t.get("helix_deg") is not None and truth["teeth"]:
            errs["helix_deg"].append(t["helix_deg"] - truth["tool"]["helix_deg"])
    return {k: (np.abs(e).max() if e else None, float(np.sqrt(np.mean(np.square(e)))) if e else None,
                min(len(e), held[k]), held[k]) for k, e in errs.items()}


def run(folder: Path, before: bool) -> tuple[str, dict | None, float]:
    truth = json.loads((folder / "truth.json").read_text())
    heights = [s["z_mm"] for s in truth["sections"]]
    t0 = time.perf_counter()
    cloud = build_cloud(open_scan(folder), stray=StrayParams(enabled=not before))
    try:
        doc = analyse_scan(folder, heights, cloud=cloud, trust=NO_GATE if before else TrustLimits())
    except ScanNotTrusted as exc:
        return "refused: " + "; ".join(exc.reasons), None, time.perf_counter() - t0
    tool = doc["tool"]
    d, h = tool["diameter_mm"], tool["helix_deg"]
    return (f"published: {tool['flutes']} flutes, D {'null' if d is None else f'{d:.3f}'} mm, "
            f"helix {'null' if h is None else f'{h:.2f}'}"), compare(doc, truth), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("SCANHEAD_BENCH_DIR", "/tmp/scanhead_bench")))
    ap.add_argument("--step", type=float, default=2.0, help="axis step of the rendered scans (deg)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", nargs="*", help="labels (substrings) of the classes to run")
    args = ap.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    classes = [c for c in CLASSES if not args.only or any(o in c[0] for o in args.only)]
    scans = [(c[0], scan_for(args.cache, c[1], c[2], c[3], args.step, args.seed)) for c in classes]
    print(f"{args.step:g} deg steps, seed {args.seed}; per value: max / rms error over teeth and sections, "
          "reported of observable")
    print(f"{'class':18s} {'run':6s} " + " ".join(f"{c[2]:>17s}" for c in VALUES) + "  outcome")
    for label, folder in scans:
        for before in (True, False):
            outcome, cmp_, seconds = run(folder, before)
            cells = []
            for k, scale, _ in VALUES:
                if cmp_ is None:
                    cells.append(f"{'-':>17s}")
                    continue
                mx, rms, got, held = cmp_[k]
                cells.append(f"{'-':>9s} {got:3d}/{held:<3d}" if mx is None else
                             f"{mx * scale:5.2f}/{rms * scale:5.2f} {got:3d}/{held:<3d}".rjust(17))
            print(f"{label:18s} {'before' if before else 'after':6s} " + " ".join(cells) + f"  {outcome} "
                  f"({seconds:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
