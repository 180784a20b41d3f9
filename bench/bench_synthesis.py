"""Benchmark: a worn chamfer's legs corrected by analysis by synthesis, with the twin as the
forward model (``docs/wear.md``, "Decisions"; in full: ``git show 037eb2d:docs/wear.md``).

The corner fit reads a short chamfer's legs off by up to 15 um (the sheet's thickness;
``bench_corner_shift.py``). Here the fitted corner is rendered back: the tool model with
that tooth's chamfer set to the measured legs, on the same rig and step with another
noise seed. That scan is analysed like the first, and the legs are corrected by the
difference, ``h <- h + (measured - what h reads)``. This repeats ``--steps`` times.
Printed per step: the legs fed in, what the analysis reads from them, and the truth; then
the tooth's three strategies as measured, with the corrected legs and with the truth's
legs put into every worn section (what is left then is not the legs' error), against the
truth. ``--steps 0`` renders nothing and prints the first and the last.

This is a diagnosis of the method, not the product: the hypothesis borrows the tool
model's own base geometry (a product would build it from the measurement), and it needs
the twin's optics to be the head's. Each step renders a whole scan (about 2 minutes on the
2560 head at 2 deg on this machine).

    .venv/bin/python bench/bench_synthesis.py --scan DIR --tool NAME --tooth K
        [--z 40,50,54] [--rig default] [--step-deg 2] [--steps 2] [--renders 1] [--work DIR]

``--tooth`` is the tool model's tooth index (its ``[[wear]]`` tables' ``tooth``); its
chamfer's legs are the mean over the analysed sections it covers.
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from scanner.geometry import analyse_geometry
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool, result_index, truth_stock_removal
from scanner.twin.rig import load_rig
from scanner.twin.scan import render_scan
from scanner.vision import build_cloud
from scanner.wear import WearParams
from scanner.wear.faces import tooth_faces
from scanner.wear.stock_removal import _resolve, measured_teeth, solve_tooth


def _worn(t, heights: tuple[float, float]) -> bool:
    return heights[0] <= t.z_mm <= heights[1] and t.corner is not None and t.corner.a_mm > 0


def measured_legs_mm(scan_dir: Path, z_mm: list[float], result_tooth: int, heights: tuple[float, float],
                     params: WearParams):
    """The mean fitted chamfer legs (a, b) of one tooth over the analysed sections within
    ``heights``, how many sections gave them, and the analysis (fits, measured teeth)."""
    _, fits = analyse_geometry(build_cloud(open_scan(scan_dir), None), z_mm)
    measured = measured_teeth(fits, None, params)
    ts = measured.per_tooth[result_tooth]
    if isinstance(ts, str):
        raise SystemExit(f"bench_synthesis: {ts}")
    legs = [(t.corner.a_mm, t.corner.b_mm) for t in ts if _worn(t, heights)]
    if not legs:
        raise SystemExit(f"bench_synthesis: tooth {result_tooth} reads sharp in every section within {heights} mm")
    a, b = np.mean(legs, axis=0)
    return float(a), float(b), len(legs), (fits, measured)


def corrected_strategies(fits, measured, result_tooth: int, heights: tuple[float, float],
                         legs, params: WearParams) -> dict:
    """The tooth's three strategies with its worn sections' legs set to ``legs(section) -> (a, b)``."""
    sections = {s.z_mm: s for s in fits if s.teeth}
    faces = tooth_faces(t for s in sections.values() for t in s.teeth)
    again = []
    for t in measured.per_tooth[result_tooth]:
        if _worn(t, heights):
            tooth = next(x for x in sections[t.z_mm].teeth if x.index == result_tooth)
            a, b = legs(t)
            corner = dataclasses.replace(t.corner, a_mm=a, b_mm=b)
            t = _resolve(sections[t.z_mm], tooth, None, params, [], measured.blur_mm, faces.get(result_tooth), corner)
        again.append(t)
    return solve_tooth(again, params)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scan", required=True, type=Path, help="a rendered twin scan folder")
    ap.add_argument("--tool", required=True, help="the tool model it was rendered from")
    ap.add_argument("--tooth", type=int, required=True, help="the tool model's tooth index (a chamfer)")
    ap.add_argument("--z", default="40,50,54", help="analysed heights, mm")
    ap.add_argument("--rig", default="default")
    ap.add_argument("--step-deg", type=float, default=2.0, help="the scan's axis step (the renders use it too)")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=7, help="noise seed of the first render (then +1 per render)")
    ap.add_argument("--renders", type=int, default=1, help="renders (seeds) averaged per step")
    ap.add_argument("--work", type=Path, default=None, help="folder for the renders (default: a temporary one)")
    a = ap.parse_args()

    z_mm = [float(z) for z in a.z.split(",")]
    tool, rig, params = load_tool(a.tool), load_rig(a.rig), WearParams()
    chamfer = next((w for w in tool.wear if w.tooth == a.tooth and w.kind == "chamfer"), None)
    if chamfer is None:
        raise SystemExit(f"bench_synthesis: tooth {a.tooth} of {a.tool} has no chamfer")
    tooth = result_index(tool, z_mm[0])[a.tooth]
    work = a.work or Path(tempfile.mkdtemp(prefix="scanhead_synthesis_"))
    work.mkdir(parents=True, exist_ok=True)

    m_a, m_b, n, (fits, measured) = measured_legs_mm(a.scan, z_mm, tooth, chamfer.z_mm, params)
    print(f"== {a.tool} tooth {a.tooth} (result tooth {tooth}), chamfer truth {1e3 * chamfer.a_mm:.1f}/"
          f"{1e3 * chamfer.b_mm:.1f} um, {a.rig} at {a.step_deg:g} deg, legs the mean of {n} section(s) ==")
    print(f"step 0: the scan itself reads {1e3 * m_a:.1f}/{1e3 * m_b:.1f} um")
    h_a, h_b = m_a, m_b
    for k in range(1, a.steps + 1):
        wear = tuple(dataclasses.replace(w, a_mm=h_a, b_mm=h_b) if w is chamfer else w for w in tool.wear)
        render_s, reads = 0.0, []
        for j in range(a.renders):
            seed = a.seed + (k - 1) * a.renders + j
            out = work / f"step{k}_seed{seed}"
            t0 = time.perf_counter()
            if not (out / "scan.json").exists():
                render_scan(dataclasses.replace(tool, wear=wear), rig, out, a.step_deg, seed=seed)
            t1 = time.perf_counter()
            render_s += t1 - t0
            reads.append(measured_legs_mm(out, z_mm, tooth, chamfer.z_mm, params)[:2])
        f_a, f_b = np.mean(reads, axis=0)
        nxt = (h_a + m_a - f_a, h_b + m_b - f_b)
        print(f"step {k}: legs {1e3 * h_a:.1f}/{1e3 * h_b:.1f} um read {1e3 * f_a:.1f}/{1e3 * f_b:.1f}; "
              f"corrected {1e3 * nxt[0]:.1f}/{1e3 * nxt[1]:.1f} (error {1e3 * (nxt[0] - chamfer.a_mm):+.1f}/"
              f"{1e3 * (nxt[1] - chamfer.b_mm):+.1f}; {a.renders} render(s) {render_s:.0f} s)",
              flush=True)
        h_a, h_b = nxt
    # what the stock removal reads with the corrected legs, against the truth
    true = {name: next(t for t in entry["teeth"] if t["index"] == tooth)
            for name, entry in truth_stock_removal(tool, z_mm)["strategies"].items()}
    # the truth's legs put into the measured sections: what is left is not the legs' error
    for label, legs in (("as measured", None),
                        ("legs corrected", lambda t: (t.corner.a_mm + h_a - m_a, t.corner.b_mm + h_b - m_b)),
                        ("truth's legs", lambda t: (chamfer.a_mm, chamfer.b_mm))):
        got = (solve_tooth(measured.per_tooth[tooth], params) if legs is None else
               corrected_strategies(fits, measured, tooth, chamfer.z_mm, legs, params))
        cells = []
        for name, pair in got.items():
            tr = (true[name]["rake_depth_mm"], true[name]["clearance_depth_mm"])
            cells.append(f"{name} " + ("null" if pair is None else
                                       f"{1e3 * pair[0]:.1f}/{1e3 * pair[1]:.1f} ({1e3 * (pair[0] - tr[0]):+.1f}/"
                                       f"{1e3 * (pair[1] - tr[1]):+.1f})"))
        print(f"{label:15s} rake/clearance depth um (error): " + "  ".join(cells))


if __name__ == "__main__":
    main()
