"""Benchmark: the whole analysis on twin scans, largest error per value against truth.json.

    .venv/bin/python bench/bench_geometry.py [--cache DIR] [--only LABEL ...] [--render-only]

A suite of twin tools (2-6 flutes, 6-25 mm, helix 0-45 deg, rake -10..+15 deg,
lens distortion, a tilted laser plane, saturation with false reflections,
runout, both heads) and the reference paper's Table 1 tool on the 2560x1920
head at 1 degree steps, whose analysis is also the timing run (target < 10 s; with
the stock removal against an earlier result, as the station runs it).
Scans are rendered by the twin once into the cache folder (default
``$SCANHEAD_BENCH_DIR`` or ``/tmp/scanhead_bench``) and reused: rendering
is the slow part (about 0.6 s per 1280x960 frame, 1.2 s per 2560x1920 frame);
the analyses themselves take a few minutes for the suite.

Errors are measured at the heights of ``truth.json``; teeth are matched to
truth by edge angle. A value the analysis leaves null where truth has one is
counted in ``nulls``; a value truth holds null (not observable) but the
analysis reports is counted in ``madeup`` -- both should be 0 on a sharp tool.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from scanner.analysis import analyse_scan
from scanner.result_format import TOOTH_KEYS
from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.rig import offset_rig
from scanner.twin.scan import render_scan

FLOOR = {"length_um": 50.0, "angle_deg": 1.0}
TARGET = {"edge_distance_um": 10.0, "diameter_um": 10.0, "angle_deg": 0.25, "helix_deg": 0.15}


def _tilted(rig, deg: float = 0.5):
    """The head with its laser sheet tilted by ``deg`` about the machine x axis (calibrated so)."""
    a = math.radians(deg)
    n = np.array([0.0, math.cos(a), math.sin(a)])
    z_aim = float(rig.optics.projector_mm[2])
    d = float(n @ np.array([0.0, rig.calibration.laser.d_mm, z_aim]))  # the sheet still passes the aim point
    laser = dataclasses.replace(rig.calibration.laser, normal=n, d_mm=d)
    cal = dataclasses.replace(rig.calibration, laser=laser)
    return dataclasses.replace(rig, name=f"{rig.name}+tilt{deg:g}", calibration=cal)


def _glare(rig):
    """The head with the laser saturating the stripe and a false reflection beside it.

    Kept as it is on purpose: a ghost at 0.2 gain is milder than vision's own
    reflection case (0.5 gain, 14 px; bench_vision.py), only farther (30 px),
    so it lands where the real stripe is cut off or shadowed -- where a real
    secondary reflection off a ground face does. Fusion drops the points the
    cameras contradict each other on (a third), but keeps the ghost where
    only one camera sees the spot: ~10 % of the fused points lie > 20 um off
    the surface. Geometry must survive that (faces fitted near their line,
    faces that cannot place the edge refused), not be spared it.
    """
    optics = dataclasses.replace(rig.optics, laser_e=rig.optics.laser_e * 2.5, false_reflection_gain=0.2,
                                 false_reflection_offset_px=(30.0, 4.0))
    return dataclasses.replace(rig, name=f"{rig.name}+glare", optics=optics)


# label, tool preset, rig preset, variant, step (deg)
SUITE = [
    ("4f12 +8 rake", "endmill_4f_12", "head_1280", None, 2.0),
    ("2f6 +10 rake", "endmill_2f_6", "head_1280", None, 2.0),
    ("3f8 tilted sheet", "endmill_3f_8", "head_1280", "tilted", 2.0),
    ("3f10 runout", "endmill_3f_10_runout", "head_1280", None, 2.0),
    # straight flutes: carrying along the helix adds nothing, so finer steps
    ("4f20 straight -10", "endmill_4f_20_straight", "head_1280", "on_axis", 1.0),
    ("5f16 glare", "endmill_5f_16", "head_1280", "glare", 2.0),
    ("6f25 +15 rake", "endmill_6f_25", "head_1280", None, 2.0),
    ("4f12 worn", "endmill_4f_12_worn", "head_1280", None, 2.0),
    ("paper Table 1", "paper_table1", "paper_2560", None, 1.0),
]
TIMING_LABEL = "paper Table 1"


def _rig(name: str, variant: str | None):
    rig = load_rig(name)
    if variant == "tilted":
        return _tilted(rig)
    if variant == "glare":
        return _glare(rig)
    if variant == "on_axis":
        return offset_rig(rig, 0.0)
    return rig


def scan_for(cache: Path, label: str, tool_name: str, rig_name: str, variant: str | None, step: float,
             seed: int = 1) -> Path:
    """The cached twin scan (rendered into ``cache`` when missing); ``seed`` other than 1 in its name."""
    folder = cache / (f"{tool_name}__{rig_name}{'_' + variant if variant else ''}__{step:g}deg"
                      + (f"__seed{seed}" if seed != 1 else ""))
    if (folder / "scan.json").exists() and (folder / "truth.json").exists():
        return folder
    t0 = time.perf_counter()
    print(f"  rendering {label}: {tool_name} on {rig_name}{' (' + variant + ')' if variant else ''}, "
          f"{step:g} deg steps ...", file=sys.stderr, flush=True)
    tmp = folder.with_name(folder.name + ".part")
    if tmp.exists():
        import shutil
        shutil.rmtree(tmp)
    render_scan(load_tool(tool_name), _rig(rig_name, variant), tmp, step_deg=step, seed=seed, workers=2)
    tmp.rename(folder)
    print(f"  rendered in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return folder


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def errors(result: dict, truth: dict) -> dict:
    """Largest absolute error per value; counts of nulls and made-up values."""
    err: dict[str, float] = {}
    nulls = madeup = 0

    def put(key, e):
        err[key] = max(err.get(key, 0.0), abs(e))

    for s, u in zip(result["sections"], truth["sections"]):
        for k in ("diameter_mm", "envelope_diameter_mm", "runout_mm"):
            if s.get(k) is not None and u.get(k) is not None:
                put(k, s[k] - u[k])
            elif u.get(k) is not None:
                nulls += 1
        for t in s["teeth"]:
            if t["edge_angle_deg"] is None:
                nulls += len(TOOTH_KEYS)
                continue
            v = min(u["teeth"], key=lambda v: abs(_wrap((v["edge_angle_deg"] or 0) - t["edge_angle_deg"])))
            for k in TOOTH_KEYS:
                if t[k] is None and v[k] is not None:
                    nulls += 1
                elif t[k] is not None and v[k] is None:
                    madeup += 1
                elif t[k] is not None:
                    put(k, _wrap(t[k] - v[k]) if k == "edge_angle_deg" else t[k] - v[k])
        nulls += max(0, len(u["teeth"]) - len(s["teeth"])) * len(TOOTH_KEYS)
    by_index = {t["index"]: t for t in truth["teeth"]}
    first = {t["index"]: t for t in result["sections"][0]["teeth"]} if result["sections"] else {}
    for t in result["teeth"]:
        ft = first.get(t["index"])
        if ft is None or ft["edge_angle_deg"] is None:
            continue
        v = min(truth["sections"][0]["teeth"], key=lambda v: abs(_wrap((v["edge_angle_deg"] or 0) - ft["edge_angle_deg"])))
        h = by_index.get(v["index"], {}).get("helix_deg")
        if t["helix_deg"] is not None and h is not None:
            put("helix_deg", t["helix_deg"] - h)
        elif h is not None:
            nulls += 1
    return {"err": err, "nulls": nulls, "madeup": madeup}


def _analyze_command(folder: Path, heights: list[float]) -> dict:
    """``scanhead analyze FOLDER --sections ... --reference`` in a fresh interpreter; the result
    document. The reference (an earlier result of the tool: its twin's truth) makes it the
    station's analysis, wear and stock removal included."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.json"
        subprocess.run([sys.executable, "-m", "scanner.cli", "analyze", str(folder), "--sections",
                        ",".join(f"{z:g}" for z in heights), "--reference", str(folder / "truth.json"),
                        "--out", str(out)], check=True)
        return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("SCANHEAD_BENCH_DIR", "/tmp/scanhead_bench")))
    ap.add_argument("--only", nargs="*", help="labels (substrings) of the suite to run")
    ap.add_argument("--render-only", action="store_true", help="render missing scans, analyse nothing")
    args = ap.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    suite = [s for s in SUITE if not args.only or any(o in s[0] for o in args.only)]
    scans = [(s[0], scan_for(args.cache, *s)) for s in suite]
    if args.render_only:
        return 0
    cols = [("edge_distance_mm", 1000, "edge um"), ("diameter_mm", 1000, "diam um"),
            ("envelope_diameter_mm", 1000, "env um"), ("runout_mm", 1000, "runout um"),
            ("edge_angle_deg", 1, "edge ang"), ("rake_deg", 1, "rake"), ("clearance_deg", 1, "clear"),
            ("wedge_deg", 1, "wedge"), ("helix_deg", 1, "helix")]
    print(f"{'tool':20s} " + " ".join(f"{c[2]:>9s}" for c in cols) + f" {'nulls':>5s} {'madeup':>6s} {'time s':>6s}")
    worst: dict[str, float] = {}
    timing, timing_wall = None, 0.0
    for label, folder in scans:
        truth = json.loads((folder / "truth.json").read_text())
        heights = [s["z_mm"] for s in truth["sections"]]
        t0 = time.perf_counter()
        if label == TIMING_LABEL:
            # timed as the operator runs it: `scanhead analyze` in a process of its own
            result = _analyze_command(folder, heights)
            timing, timing_wall = result["analysis"]["timing_s"], time.perf_counter() - t0
        else:
            result = analyse_scan(folder, heights)
        dt = time.perf_counter() - t0
        e = errors(result, truth)
        cells = []
        for key, scale, _ in cols:
            v = e["err"].get(key)
            cells.append(f"{v * scale:9.3f}" if v is not None else f"{'-':>9s}")
            if v is not None:
                worst[key] = max(worst.get(key, 0.0), v * scale)
        print(f"{label:20s} " + " ".join(cells) + f" {e['nulls']:5d} {e['madeup']:6d} {dt:6.1f}", flush=True)
    print(f"{'largest':20s} " + " ".join(f"{worst[k]:9.3f}" if k in worst else f"{'-':>9s}" for k, _, _ in cols))
    print(f"floor: {FLOOR['length_um']:g} um on lengths, {FLOOR['angle_deg']:g} deg on angles; target: "
          f"{TARGET['edge_distance_um']:g} um edge distance and diameter, {TARGET['angle_deg']:g} deg rake/clearance/"
          f"wedge, {TARGET['helix_deg']:g} deg helix")
    if timing:
        print(f"timing, {TIMING_LABEL} (360 steps, 2 cameras, 2560x1920, with the stock removal): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in timing.items() if v is not None)
              + f"; wall of the whole command {timing_wall:.2f} s"
              + "  (read/extract/triangulate/fuse: CPU seconds summed over the vision workers)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
