"""Benchmark: issue 21's speed table, each row against its target.

Short by default (the machine is shared): a few-step twin scan of the
2560x1920 rig (``paper_2560``, ``endmill_4f_12``, 1 deg steps), recorded whole
and as the live station records it (the crop of the band each line was found
in), analysed both ways; per-step figures scaled to the issue's 360 steps x 2
cameras (pool start counted once). CPU seconds (``process_time``, and
user+sys of the pool's workers) are printed beside wall seconds: a loaded
machine inflates wall time.

1. extraction + triangulation per frame, one core: whole frame, band, crop.
2. ``build_cloud`` on the whole and the cropped recording, decoding alone, sizes, peak memory.
3. the live tail (``--tail-step-deg``, a ``head_1280`` scan): from the last step's lines to the
   result: the last extraction, stray rejection + fusion, geometry + trust gate + wear.
4. a step-and-shoot step's parts: the axis move through the real driver on the drive twin, settle,
   exposure, frame transfer (computed for the link), our overhead (extraction, overlapped).

    .venv/bin/python bench/bench_speed.py [--steps 6] [--repeat 9] [--tail-step-deg 4 [--tail-scan DIR]]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
import uuid
from pathlib import Path

import cv2
import numpy as np

from bench_vision import timed  # bench/ is the script's folder: on sys.path
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.scan import render_scan
from scanner.vision import (CloudAccumulator, VisionParams, band_around, build_cloud, extract_line, keep_frame_memory,
                            record_cropped, step_lines, triangulate_line)

FULL_STEPS, CAMERAS = 360, 2


def frame_costs(scan, repeat):
    """Section 1: one core, as a pool worker (cv2 single-threaded, heap kept)."""
    keep_frame_memory()
    cv2.setNumThreads(1)
    cam = "cam0"
    camera, laser = scan.cameras[cam], scan.laser
    bg = scan.background_frame(cam)
    rows = {"frame": [], "band": []}
    for i in range(1, len(scan.steps)):
        img = scan.frame(i, cam)
        prev = extract_line(scan.frame(i - 1, cam), background=bg, size_px=camera.size_px)
        band = band_around(prev.uv_px, camera.size_px, 96)   # the band's margin docs/vision.md measures
        for kind, b in (("frame", None), ("band", band)):
            def run():
                lc = extract_line(img, background=bg, size_px=camera.size_px, band=b)
                triangulate_line(lc.uv_px, camera, laser, 0.0)
            rows[kind].append(timed(run, repeat))
    out = {}
    for kind, vals in rows.items():
        out[kind] = statistics.median(v[0] for v in vals)
        print(f"  {kind:6s} search + triangulation: {out[kind]:5.2f} ms CPU, "
              f"{statistics.median(v[1] for v in vals):5.2f} ms wall (median over {len(vals)} frames)")
    return out


def decode_all(scan):
    """Wall and CPU of decoding every frame of the scan once, in this process (one core)."""
    c0, w0 = time.process_time(), time.perf_counter()
    for st in scan.steps:
        for cam in st.frames:
            scan.frame_window(st.index, cam)
    return time.perf_counter() - w0, time.process_time() - c0


def analysis(scan, label, pool_start_s):
    """build_cloud in this process (one core): per-step wall and CPU; scaled to 360 steps on 2 workers
    as pool start + 360 x per-step / 2 (the steps parallelise; stray and fusion are in the per-step cost)."""
    n = len(scan.steps)
    c0 = time.process_time()
    cloud = build_cloud(scan, VisionParams(workers=1))
    cpu = time.process_time() - c0
    wall = cloud.stats["timing_s"]["wall"]
    scaled = pool_start_s + wall / n * FULL_STEPS / 2
    print(f"  {label}: build_cloud, {n} steps in one process: {1e3 * wall / n:.0f} ms wall, {1e3 * cpu / n:.0f} ms CPU "
          f"per step; searched {cloud.stats['searched']}; {FULL_STEPS} steps on 2 workers ~ {scaled:.1f} s wall "
          f"({pool_start_s + cpu / n * FULL_STEPS / 2:.1f} s from CPU)")
    return cloud, pool_start_s + cpu / n * FULL_STEPS / 2, cpu / n, scaled


def folder_bytes(folder: Path, background: bool) -> int:
    return sum(p.stat().st_size for p in folder.glob("cam*/*.png") if (p.name == "background.png") == background)


def pool_start():
    """Seconds a 2-worker spawn pool needs before its first task (counted once per analysis)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from scanner.vision.cloud_builder import keep_frame_memory as kfm
    w0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        [f.result() for f in [pool.submit(kfm) for _ in range(2)]]
    return time.perf_counter() - w0


def live_tail(step_deg: float, tmp: Path, folder: Path | None = None):
    """Section 3: the live path's tail on a head_1280 scan (the lines are extracted as frames come)."""
    from scanner.analysis import analyse_scan
    from scanner.paths import profiles_dir
    from scanner.vision import process_steps
    tool, rig = load_tool("endmill_4f_12"), load_rig("head_1280")
    if folder is None or not (folder / "scan.json").exists():
        folder = render_scan(tool, rig, folder or tmp / "tail", step_deg=step_deg, seed=2, workers=2)
    scan = open_scan(folder)
    params = VisionParams(workers=1)
    bgs = {c: scan.background_frame(c) for c in scan.cameras}
    acc = CloudAccumulator(params)
    results = process_steps(scan, 0, len(scan.steps) - 1, params, bgs)
    for lines, t in results:
        acc.add(lines, t)
    previous = {ln.camera: ln for ln in results[-1][0]}
    frames = {c: scan.frame(len(scan.steps) - 1, c) for c in scan.cameras}
    c0, w0 = time.process_time(), time.perf_counter()
    acc.add(step_lines(len(scan.steps) - 1, scan.steps[-1].theta_deg, frames, scan.calibration, params, bgs,
                       None, previous), {})
    w1, c1 = time.perf_counter(), time.process_time()
    cloud = acc.cloud()
    w2, c2 = time.perf_counter(), time.process_time()
    import json
    truth_z = [sec["z_mm"] for sec in json.loads((folder / "truth.json").read_text())["sections"]]
    doc = analyse_scan(None, sections=truth_z, reference=profiles_dir() / "families" / "demo-4f-d12.toml",
                       vision_params=params, cloud=cloud)  # as the station does: with the family as the reference
    w3, c3 = time.perf_counter(), time.process_time()
    n = len(scan.steps)
    print(f"  head_1280, {n} steps of {step_deg:g} deg: last step's lines {1e3 * (w1 - w0):.0f} ms wall "
          f"({1e3 * (c1 - c0):.0f} CPU); stray + fusion {w2 - w1:.2f} s ({c2 - c1:.2f} CPU); geometry + gate + wear "
          f"{w3 - w2:.2f} s ({c3 - c2:.2f} CPU); flutes {doc['tool']['flutes']}")
    scaled = (w1 - w0) + (w2 - w1) * FULL_STEPS / n + (w3 - w2)
    print(f"  tail scaled to {FULL_STEPS} steps (stray + fusion linear in steps, geometry as measured): ~{scaled:.1f} s")
    return scaled


def step_parts(exposure_s: float, frame_bytes: int, extract_ms: float, steps: int = 20):
    """Section 4: a step-and-shoot step's parts (the move measured through the real driver on the twin)."""
    from machine_interface.axis import SimulatedDrive, default_profile_path, load_drive_profile, open_axis
    profile = load_drive_profile(default_profile_path())
    channel = f"bench-speed-{uuid.uuid4().hex[:8]}"
    plan, beyond = [], []
    with SimulatedDrive(channel, profile, seed=0) as sim, open_axis(profile, "virtual", channel) as axis:
        axis.home()
        for k in range(1, steps + 1):
            t0 = time.monotonic()
            axis.move_to(float(k))
            took = time.monotonic() - t0
            plan.append(sim.moves[-1].planned_s)
            beyond.append(took - sim.moves[-1].planned_s)
    link_bytes_s = 1e9 / 8 * 0.9   # GigE Vision at 90 % of the line rate (the twin cameras render instead)
    parts = {"move (planned trapezoid)": statistics.median(plan),
             "settle + bus (measured beyond the plan)": statistics.median(beyond),
             "exposure": exposure_s,
             f"transfer ({frame_bytes / 1e6:.1f} MB at GigE, both cameras in parallel)": frame_bytes / link_bytes_s,
             "our overhead (extraction, overlapped with the next move)": 0.0}
    total = sum(parts.values())
    for k, v in parts.items():
        print(f"  {k:62s} {1e3 * v:7.2f} ms  {100 * v / total:5.1f} %")
    print(f"  (extraction + triangulation of a step's {CAMERAS} frames: {CAMERAS * extract_ms:.1f} ms CPU, on the "
          f"extraction thread while the axis moves on)")
    print(f"  step {1e3 * total:.1f} ms -> {FULL_STEPS} steps ~ {FULL_STEPS * total:.1f} s step-and-shoot")
    return total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6, help="steps of the 2560x1920 scan (1 deg apart)")
    ap.add_argument("--repeat", type=int, default=9, help="repeats per frame in section 1")
    ap.add_argument("--tail-step-deg", type=float, default=0.0,
                    help="also time the live tail on a head_1280 scan of this step (e.g. 4, the e2e scan's; "
                         "~3 min to render)")
    ap.add_argument("--tail-scan", type=Path, help="the tail's scan folder: rendered there if missing, else reused")
    args = ap.parse_args(argv)
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        folder = render_scan(load_tool("endmill_4f_12"), load_rig("paper_2560"), tmp / "full", step_deg=1.0,
                             turns=args.steps / 360.0, seed=1, workers=2)
        print(f"rendered {args.steps} steps x {CAMERAS} cameras of paper_2560 in {time.perf_counter() - t0:.0f} s "
              f"(machine load {open('/proc/loadavg').read().split()[0]})")
        full = open_scan(folder)
        print("\n== 1. extraction + triangulation per 2560x1920 frame, one core ==")
        per = frame_costs(full, args.repeat)
        table.append(("extraction + triangulation per frame, CPU", f"{per['frame']:.1f} -> {per['band']:.1f} ms",
                      "<= 2 ms"))

        print("\n== 2. scanhead analyze's vision: whole and cropped recording ==")
        live = record_cropped(full, tmp / "crops", VisionParams(workers=1))
        crops = open_scan(tmp / "crops")
        start = pool_start()
        print(f"  2-worker pool start: {start:.2f} s (counted once in the scaled figures)")
        dec_full, dec_full_cpu = decode_all(full)
        dec_crop, dec_crop_cpu = decode_all(crops)
        n = len(full.steps)
        dec_scaled = (dec_full * FULL_STEPS / n) / 2      # two workers decode in parallel (pool start added below)
        print(f"  decoding alone, one core: whole {dec_full:.2f} s wall ({dec_full_cpu:.2f} CPU), crops {dec_crop:.3f} s "
              f"({dec_crop_cpu:.3f} CPU) for {n * CAMERAS} frames; whole scaled to {FULL_STEPS} steps on 2 cores "
              f"~ {dec_scaled:.1f} s")
        c_full, from_cpu_full, cpu_full, s_full = analysis(full, "whole frames", start)
        c_crop, from_cpu_crop, cpu_crop, s_crop = analysis(crops, "cropped     ", start)
        same = all(np.array_equal(a.uv_px, b.uv_px) for a, b in zip(c_crop.per_camera, live.per_camera))
        print(f"  cropped recording's lines == the live lines: {same}")
        table.append(("analyze vision, cropped recording, 360 steps: wall / from CPU", f"{s_crop:.1f} / {from_cpu_crop:.1f} s",
                      "<= 2 s"))
        dec_cpu_step = dec_full_cpu / n
        table.append(("analyze vision, whole PNGs / decoding alone, per step CPU",
                      f"{1e3 * cpu_full:.0f} / {1e3 * dec_cpu_step:.0f} ms = {cpu_full / dec_cpu_step:.2f}x", "<= 1.3x"))
        b_full, b_crop = folder_bytes(folder, False), folder_bytes(tmp / "crops", False)
        bg = folder_bytes(folder, True)
        # every step cropped (the first too: crops come from any Gaussian search); the backgrounds once
        per_full, per_crop = b_full / n, b_crop / n
        r_scaled = (per_crop * FULL_STEPS + bg) / (per_full * FULL_STEPS + bg)
        print(f"  frames on disk: whole {b_full / 1e6:.1f} MB, cropped {b_crop / 1e6:.2f} MB ({n} steps, backgrounds "
              f"{bg / 1e6:.1f} MB apart); per step whole {per_full / 1e6:.2f} MB, cropped {per_crop / 1e6:.3f} MB; "
              f"{FULL_STEPS} steps: {100 * r_scaled:.1f} %")
        table.append(("recording size, cropped vs whole (scaled)", f"{100 * r_scaled:.1f} %", "<= 5 %"))
        peak = max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
        print(f"  peak resident memory: this process or one worker {peak / 1024:.0f} MB (maxrss)")
        table.append(("peak memory of an analysis (largest process)", f"{peak / 1024:.0f} MB", "<= 1 GB"))

        if args.tail_step_deg > 0:
            print("\n== 3. the live tail: from the last frame to the result ==")
            tail = live_tail(args.tail_step_deg, tmp, args.tail_scan)
            table.append(("live tail after the last frame (scaled)", f"{tail:.1f} s", "<= 1 s"))

        print("\n== 4. a step-and-shoot step, 1 deg ==")
        from scanner.controller.station_config import load_station
        from scanner.paths import profiles_dir
        exposure_s = load_station(profiles_dir() / "stations" / "sim.toml").raw["scan"]["exposure_us"] * 1e-6
        step = step_parts(exposure_s, 2560 * 1920, per["band"])
        table.append((f"sim station step-and-shoot, {FULL_STEPS} steps (parts as printed)", f"~{FULL_STEPS * step:.0f} s",
                      "on the fly <= 10 s (not built)"))

    print("\n== issue 21: figures against targets (loaded, shared 2-core machine; see CPU columns above) ==")
    w = max(len(r[0]) for r in table)
    for what, now, target in table:
        print(f"  {what:{w}s}  {now:>28s}   target {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
