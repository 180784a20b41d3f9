"""Benchmark: every tool class of the twin, its accuracy against truth, its uncertainties' coverage,
and the trust gate's verdict.

    .venv/bin/python bench/bench_classes.py [--cache DIR] [--step 2] [--only LABEL ...] [--before]

Classes (twin tools on the 1280x960 head): the clean stripe; the stripe
saturated about 5.5x full scale with stray streaks and glints at random places
(``head_1280_shiny``); low signal (the stripe's peak about 24 DN over 6 DN of
ambient, 2 DN read noise: dark carbide, short exposure); the sheet through the
axis (only the clearance faces lit) with missed triggers (steps lacking one
camera's frame); strong distortion with a tilted, offset sheet that does not
light the rake faces (``head_1280_tilted``); straight flutes; worn teeth whose
chamfers leave primary lands of 0.05-0.3 mm; and stray light ten times denser,
which no rejection can undo and the gate must refuse. ``--before`` also
analyses each scan as the product did before the trust gate (every extracted
point kept, whatever comes out published). No class is given the tool's
family, as ``scanhead analyze`` of a scan from elsewhere is not: the gate's
checks on the scan alone. Per value: the largest and the rms error against
``truth.json`` over teeth and sections, the share of the values truth holds
that were reported, and the coverage: the share of reported values whose
error lies within twice their standard uncertainty (``NAME_u``). Scans are
rendered once into the cache (default ``$SCANHEAD_BENCH_DIR`` or
``/tmp/scanhead_bench``).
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

from scanner.analysis import AnalysisError, analyse_scan
from scanner.geometry import GeometryError
from scanner.result_format import TOOTH_KEYS
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool
from scanner.trust import ScanNotTrusted, TrustLimits
from scanner.twin import load_rig
from scanner.twin.rig import offset_rig
from scanner.twin.scan import render_scan, with_missed_triggers
from scanner.vision import build_cloud
from scanner.vision.stray import StrayParams

DENSE = {"stray_streaks_per_frame": 40.0, "stray_glints_per_frame": 40.0}
# 8-bit, full well 10000 e (39 e/DN): the stripe's peak ~24 DN (brightest 25-30), ambient ~6 DN, read noise 2 DN
DARK = {"laser_e": 4000.0, "ambient_e": 235.0, "read_noise_e": 78.0}
SHINY = {"laser_e": 55000.0, "stray_streaks_per_frame": 3.0, "stray_glints_per_frame": 4.0, "stray_peak_e": 2500.0}
MISSED = {"cam1": 7, "cam0": 11}   # every 7th step without cam1's frame, every 11th without cam0's
# label, tool, rig (name, or (name, sheet offset mm)), optics changes, missed triggers
CLASSES = [
    ("4f12 clean", "endmill_4f_12", "head_1280", {}, None),
    ("4f12 shiny", "endmill_4f_12", "head_1280_shiny", {}, None),
    ("4f12 dark", "endmill_4f_12", "head_1280", DARK, None),
    ("4f12 axis sheet missed", "endmill_4f_12", ("head_1280", 0.0), {}, MISSED),
    ("4f12 axis sheet dark missed", "endmill_4f_12", ("head_1280", 0.0), DARK, MISSED),
    ("3f8 shiny", "endmill_3f_8", "head_1280_shiny", {}, None),
    ("3f8h35 tilted", "endmill_3f_8_h35", "head_1280_tilted", {}, None),
    ("3f8h35 tilted shiny", "endmill_3f_8_h35", "head_1280_tilted", SHINY, None),
    ("3f8h35 tilted missed", "endmill_3f_8_h35", "head_1280_tilted", {}, MISSED),
    ("2f10 straight", "endmill_2f_10_straight", "head_1280", {}, None),
    ("2f10 straight dark", "endmill_2f_10_straight", "head_1280", DARK, None),
    ("2f10 straight shiny", "endmill_2f_10_straight", "head_1280_shiny", {}, None),
    ("2f10 straight missed", "endmill_2f_10_straight", "head_1280", {}, MISSED),
    ("3f8h35 tilted dark", "endmill_3f_8_h35", "head_1280_tilted", DARK, None),
    ("4f12 short lands", "endmill_4f_12_short_lands", "head_1280", {}, None),
    ("4f12 short lands shiny", "endmill_4f_12_short_lands", "head_1280_shiny", {}, None),
    ("4f12 short lands dark", "endmill_4f_12_short_lands", "head_1280", DARK, None),
    ("4f12 short lands missed", "endmill_4f_12_short_lands", "head_1280", {}, MISSED),
    ("5f16 clean", "endmill_5f_16", "head_1280", {}, None),
    ("5f16 shiny", "endmill_5f_16", "head_1280_shiny", {}, None),
    ("3f10 runout clean", "endmill_3f_10_runout", "head_1280", {}, None),
    ("4f12 shiny dense", "endmill_4f_12", "head_1280_shiny", DENSE, None),
]
VALUES = [("edge_distance_mm", 1000.0, "edge um"), ("diameter_mm", 1000.0, "diam um"),
          ("rake_deg", 1.0, "rake"), ("clearance_deg", 1.0, "clear"), ("wedge_deg", 1.0, "wedge"),
          ("helix_deg", 1.0, "helix")]
NO_GATE = TrustLimits(max_contradicted=1.0, max_stray=1.0, max_runout_rel=math.inf, max_helix_dev_deg=math.inf,
                      max_pitch_dev_deg=math.inf, family_helix_deg=math.inf, family_diameter_rel=math.inf)


def scan_for(cache: Path, tool: str, rig: str | tuple, changes: dict, missed: dict | None, step: float,
             seed: int) -> Path:
    name, offset = (rig, None) if isinstance(rig, str) else rig
    tag = "".join(f"_{k.split('_')[1]}{v:g}" for k, v in sorted(changes.items()))
    folder = cache / f"{tool}__{name}{'' if offset is None else f'@{offset:g}'}{tag}__{step:g}deg__seed{seed}"
    if not (folder / "truth.json").exists():
        t0 = time.perf_counter()
        print(f"  rendering {folder.name} ...", file=sys.stderr, flush=True)
        r = load_rig(name) if offset is None else offset_rig(load_rig(name), offset)
        render_scan(load_tool(tool), r.with_optics(**changes) if changes else r, folder.with_suffix(".part"),
                    step_deg=step, seed=seed, workers=2)
        folder.with_suffix(".part").rename(folder)
        print(f"  rendered in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return folder if not missed else _with_missed_triggers(folder, missed)


def _with_missed_triggers(folder: Path, every: dict) -> Path:
    """The same recording with steps lacking a camera's frame (``every``: camera -> one step in N)."""
    out = folder.with_name(folder.name + "__missed" + "".join(f"_{c}of{n}" for c, n in sorted(every.items())))
    return out if (out / "scan.json").exists() else with_missed_triggers(folder, out, every)


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def compare(result: dict, truth: dict) -> dict:
    """Per value: (max |error|, rms error, reported, observable, within 2 u, with a u) against truth,
    teeth matched by edge angle."""
    errs: dict[str, list[tuple[float, float | None]]] = {k: [] for k, _, _ in VALUES}
    held = {k: 0 for k, _, _ in VALUES}
    for s, u in zip(result["sections"], truth["sections"]):
        if u.get("diameter_mm") is not None:
            held["diameter_mm"] += 1
            if s.get("diameter_mm") is not None:
                errs["diameter_mm"].append((s["diameter_mm"] - u["diameter_mm"], s.get("diameter_mm_u")))
        for v in u["teeth"]:
            near = [t for t in s["teeth"] if t["edge_angle_deg"] is not None
                    and abs(_wrap(t["edge_angle_deg"] - v["edge_angle_deg"])) < 180.0 / max(len(u["teeth"]), 1)]
            t = min(near, key=lambda t: abs(_wrap(t["edge_angle_deg"] - v["edge_angle_deg"]))) if near else None
            for k in TOOTH_KEYS:
                if k not in held or v.get(k) is None:
                    continue
                held[k] += 1
                if t is not None and t.get(k) is not None:
                    errs[k].append((t[k] - v[k], t.get(f"{k}_u")))
    for v in truth["teeth"]:
        if v.get("helix_deg") is not None:
            held["helix_deg"] += 1
    for t in result["teeth"]:
        if t.get("helix_deg") is not None and truth["teeth"]:
            errs["helix_deg"].append((t["helix_deg"] - truth["tool"]["helix_deg"], t.get("helix_deg_u")))
    out = {}
    for k, pairs in errs.items():
        e = np.array([p[0] for p in pairs])
        with_u = [(abs(err) <= 2 * u) for err, u in pairs if u is not None]
        out[k] = (float(np.abs(e).max()) if len(e) else None, float(np.sqrt(np.mean(e ** 2))) if len(e) else None,
                  min(len(e), held[k]), held[k], int(sum(with_u)), len(with_u))
    return out


def run(folder: Path, before: bool) -> tuple[str, dict | None, float]:
    truth = json.loads((folder / "truth.json").read_text())
    heights = [s["z_mm"] for s in truth["sections"]]
    t0 = time.perf_counter()
    cloud = build_cloud(open_scan(folder), stray=StrayParams(enabled=not before))
    try:
        doc = analyse_scan(folder, heights, cloud=cloud, trust=NO_GATE if before else TrustLimits())
    except ScanNotTrusted as exc:
        return "refused: " + "; ".join(exc.reasons), None, time.perf_counter() - t0
    except (GeometryError, AnalysisError) as exc:  # what scanhead analyze exits 1 with
        return f"not analysable: {exc}", None, time.perf_counter() - t0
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
    ap.add_argument("--before", action="store_true", help="also run each scan as before the trust gate")
    args = ap.parse_args(argv)
    args.cache.mkdir(parents=True, exist_ok=True)
    classes = [c for c in CLASSES if not args.only or any(o in c[0] for o in args.only)]
    scans = [(c[0], scan_for(args.cache, c[1], c[2], c[3], c[4], args.step, args.seed)) for c in classes]
    print(f"{args.step:g} deg steps, seed {args.seed}; per value: max / rms error over teeth and sections, "
          "reported of observable; cov: error within 2 u, of the reported")
    print(f"{'class':28s} {'run':6s} " + " ".join(f"{c[2]:>17s}" for c in VALUES) + "    cov  outcome")
    inside = total = 0
    per_value = {k: [0, 0] for k, _, _ in VALUES}
    for label, folder in scans:
        for before in ((True, False) if args.before else (False,)):
            outcome, cmp_, seconds = run(folder, before)
            cells, ins, tot = [], 0, 0
            for k, scale, _ in VALUES:
                if cmp_ is None:
                    cells.append(f"{'-':>17s}")
                    continue
                mx, rms, got, held, within, with_u = cmp_[k]
                ins, tot = ins + within, tot + with_u
                if not before:
                    per_value[k][0] += within
                    per_value[k][1] += with_u
                cells.append(f"{'-':>9s} {got:3d}/{held:<3d}" if mx is None else
                             f"{mx * scale:5.2f}/{rms * scale:5.2f} {got:3d}/{held:<3d}".rjust(17))
            if not before:
                inside, total = inside + ins, total + tot
            cov = f"{100 * ins / tot:5.1f}%" if tot else "    - "
            print(f"{label:28s} {'before' if before else 'after':6s} " + " ".join(cells) + f" {cov}  {outcome} "
                  f"({seconds:.1f} s)", flush=True)
    if total:
        print(f"coverage over the published classes: {inside}/{total} = {100 * inside / total:.1f} % of the "
              "reported values lie within 2 u of the truth; per value: " +
              ", ".join(f"{lab} {100 * a / b:.1f} %" for (k, _, lab), (a, b) in
                        zip(VALUES, per_value.values()) if b))
    return 0


if __name__ == "__main__":
    sys.exit(main())
