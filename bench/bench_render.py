"""Benchmark of the optical twin: its accuracy against ground truth, render time, and the sheet offset.

    .venv/bin/python bench/bench_render.py [--quick]

1. Proof figures (issue 2, item 5) on the product rig with the full sensor
   model, read by the proofs' own test-only extractor (``tests/twin/test_proofs.py``):
   cylinder radius error, stripe offset from ``cv2.projectPoints`` of the true
   lit curve, 4-flute points' distance to the exact sections.
2. The renderer's own bias: noise-free frames of the cylinder on every rig,
   the row centroid against the projected true curve (the extraction
   benchmark's 0.05 px target needs this far below it).
3. Render time per frame (one process; a scan renders with two), per rig and tool.
4. The sheet-offset study that chose the product rig's offset.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "twin"))
import test_proofs as proofs  # noqa: E402  (the independent extractor and truth of the proofs)

from scanner.tool_model import load_tool, section_mm  # noqa: E402
from scanner.twin import load_rig, render_frame  # noqa: E402
from scanner.twin.observe import format_study, sheet_offset_study  # noqa: E402


def proof_figures() -> None:
    print("== proofs on rig 'default' (2560x1920, full sensor model)")
    cyl = load_tool("cylinder_10")
    y = proofs.RIG.calibration.laser.d_mm
    z = np.linspace(0, 50, 50001)
    lit = np.column_stack([np.full_like(z, np.sqrt(cyl.radius_mm ** 2 - y ** 2)), np.full_like(z, y), z])
    for cam, theta, uv in proofs.lines_of(cyl, [("cam0", 0.0), ("cam1", 137.0), ("cam0", 250.0)], (700, 1500), 100):
        c = proofs.RIG.calibration.cameras[cam]
        p = proofs.reconstruct(uv, c, theta)
        err_um = 1000 * (np.median(np.hypot(p[:, 0], p[:, 1])) - cyl.radius_mm)
        t_uv = c.project(lit)
        o = np.argsort(t_uv[:, 1])
        off = uv[:, 0] - np.interp(uv[:, 1], t_uv[o, 1], t_uv[o, 0])
        print(f"(a,b) cylinder {cam} theta {theta:5.1f}: radius error {err_um:+.2f} um, stripe offset median "
              f"{np.median(off):+.4f} px, median |offset| {np.median(np.abs(off)):.4f} px, rows {len(uv)}")
    tool = load_tool("endmill_4f_12")
    z0, z1 = tool.fluted_zone_mm
    views = [("cam0", 10.0), ("cam1", 55.0), ("cam0", 100.0), ("cam1", 200.0)]
    for cam, theta, uv in proofs.lines_of(tool, views, (560, 1390), 200):
        c = proofs.RIG.calibration.cameras[cam]
        curve = proofs.true_lit_curve_tool_frame(tool, theta, np.linspace(z0 + 0.2, z1 - 0.2, 1500)) @ proofs.rz(theta)
        t_uv = c.project(curve)
        pieces = np.split(t_uv, np.flatnonzero(np.linalg.norm(np.diff(t_uv, axis=0), axis=1) > 2.0) + 1)
        sel = uv[(uv[:, 1] > t_uv[:, 1].min() + 3) & (uv[:, 1] < t_uv[:, 1].max() - 3)]
        dist = np.min([proofs.distance_to_polyline(sel, q) for q in pieces if len(q) > 1], axis=0)
        p = proofs.reconstruct(uv, c, theta)
        p = p[(p[:, 2] > z0 + 0.2) & (p[:, 2] < z1 - 0.2)]
        sample = p[np.linspace(0, len(p) - 1, min(len(p), 300)).astype(int)]
        d_um = [1000 * proofs.distance_to_polyline(q[None, :2], np.vstack([s, s[:1]]))[0]
                for q in sample for s in [section_mm(tool, q[2])]]
        print(f"(b,c) endmill_4f_12 {cam} theta {theta:5.1f}: stripe offset median {np.median(dist):.4f} px, "
              f"points off the true section median {np.median(d_um):.2f} um (p90 {np.percentile(d_um, 90):.2f}), "
              f"rows {len(uv)}")


def render_bias() -> None:
    print("== renderer's own bias (noise-free, 16 bit): cylinder r = 5 mm, row centroid - projected truth")
    cyl = load_tool("cylinder_10")
    for name in ("head_1280", "default", "paper_2560"):
        rig = load_rig(name).with_optics(speckle_contrast=0.0, read_noise_e=0.0, ambient_e=0.0, bit_depth=16,
                                         full_well_e=1e6, laser_e=1e6)
        y = rig.calibration.laser.d_mm
        z = np.linspace(0, 50, 50001)
        lit = np.column_stack([np.full_like(z, np.sqrt(cyl.radius_mm ** 2 - y ** 2)), np.full_like(z, y), z])
        offs = []
        for cam in ("cam0", "cam1"):
            c = rig.calibration.cameras[cam]
            h = c.size_px[1]
            img = render_frame(cyl, rig, cam, 0.0, seed=1, roi_px=(0, int(0.3 * h), c.size_px[0], int(0.7 * h)))
            uv = proofs.row_centroids(img, np.zeros_like(img), half_px=6, rel=0.2)
            t_uv = c.project(lit)
            o = np.argsort(t_uv[:, 1])
            offs.append(uv[:, 0] - np.interp(uv[:, 1], t_uv[o, 1], t_uv[o, 0]))
        off = np.concatenate(offs)
        print(f"{name:10s}: mean {off.mean():+.4f} px, rms {np.sqrt(np.mean(off ** 2)):.4f} px, "
              f"max |.| {np.abs(off).max():.4f} px over {len(off)} rows (shot noise only)")


def render_times(frames: int) -> None:
    print(f"== render time per frame (one process, median of {frames}; aim <= 0.5 s at 1280x960, "
          f"<= 1.5 s at 2560x1920); load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name in ("head_1280", "default", "paper_2560"):
        rig = load_rig(name)
        for tool_name in ("endmill_4f_12", "paper_table1", "endmill_6f_25"):
            tool = load_tool(tool_name)
            render_frame(tool, rig, "cam0", 0.0, seed=0)  # warm-up: the tool's lazy fields
            ts, cpu = [], []
            for k, theta in enumerate(np.linspace(0.0, 360.0, frames, endpoint=False) + 7.0):
                t, c = time.perf_counter(), time.process_time()
                render_frame(tool, rig, ("cam0", "cam1")[k % 2], float(theta), seed=k)
                ts.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
            w, h = rig.calibration.cameras["cam0"].size_px
            t_off = time.perf_counter()
            render_frame(tool, rig, "cam0", 0.0, seed=0, laser_on=False)
            t_off = time.perf_counter() - t_off
            print(f"{name:10s} {w}x{h} {tool_name:14s}: median {np.median(ts):.3f} s, max {np.max(ts):.3f} s, "
                  f"CPU median {np.median(cpu):.3f} s (laser-off frame {t_off:.3f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames, no offset study")
    args = ap.parse_args()
    t0 = time.perf_counter()
    proof_figures()
    render_bias()
    render_times(4 if args.quick else 8)
    if not args.quick:
        print("== sheet offset study (default rig moved along y; tools endmill_4f_12 scaled; % measured)")
        study = sheet_offset_study(load_tool("endmill_4f_12"), load_rig(), [0.5, 0.0, -1.0, -1.5, -2.0, -2.5, -2.75],
                                   diameters_mm=(6.0, 10.0, 16.0, 20.0, 25.0))
        print("\n".join(format_study(study)))
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
