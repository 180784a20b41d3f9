"""Benchmark: laser-line extraction, triangulation and fusion against ground truth.

Sections (issue 3):

1. **Centre line, px** -- RMS and 99th percentile of the distance of the
   extracted centres to the true centre line, per method and condition:
   on analytic stripes (exact sub-pixel curves in five directions) and on twin
   frames (``true_stripe_px``) of the 1280x960 rig with its optics changed for
   the condition (unsaturated, saturated x5, low SNR, false reflection).
   Coverage: share of the true line with a centre within 1.5 px.
2. **3-D error, um** -- a twin scan of ``endmill_4f_12`` on the 1280x960 rig
   (``render_scan``, every ``--step-deg``), ``build_cloud``, then the tool
   model's signed distance of every fused point: median and p99 of |d|.
3. **Speed** -- one core (``cv2.setNumThreads(1)``, frame memory kept as in
   a pool worker), 2560x1920 frames: extraction + triangulation per frame
   (median CPU and wall ms), Gaussian versus full-frame Otsu + Zhang-Suen
   thinning on the same frames, their ratio; PNG decoding of the frames as
   ScanWriter stores them (against libpng); two-camera fusion per step; the
   360-step budget on 2 workers. ``--scan FOLDER`` adds **3b**: build_cloud on
   a recorded scan (issue 4's 360-step 2-camera scan), seconds per stage,
   wall, process user/sys time and page faults.
4. **Thinning implementations** -- OpenCV ximgproc.thinning vs scikit-image
   skeletonize on the same full-frame masks: time and centre error.

Targets: Gaussian <= 0.05 px RMS unsaturated, <= 0.1 px saturated; 3-D median
<= 3 um on the 1280x960 rig; <= 10 ms per 2560x1920 frame.

    .venv/bin/python bench/bench_vision.py [--quick] [--no-twin] [--step-deg 30] [--scan FOLDER]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import cKDTree

from scanner.calibration import HeadCalibration, LaserPlane
from scanner.scan_format import ScanWriter, open_scan
from scanner.vision import (VisionParams, build_cloud, extract_line, fuse_lines, keep_frame_memory, process_step,
                            step_lines, triangulate_line)
from scanner.vision.line_thinning import threshold_mask
from scanner.vision.preprocess import line_threshold, otsu_threshold, prepare_frame
from scanner.vision.synthetic import curve_px, distance_to_polyline_px, look_at_camera, stripe_image

SYNTH_SIZE = (1280, 960)
SYNTH_CONDITIONS = {
    "unsaturated": {},
    "saturated": {"amplitude_dn": 1000.0},
    "low SNR": {"amplitude_dn": 30.0, "noise_dn": 5.0},
    "reflection": {"ghosts": ((14.0, 0.5, 0.2, 0.6),)},
    "double peak": {"ghosts": ((5.0, 0.45, 0.3, 0.7),)},
    "speckle 30%": {"speckle": 0.3},
}
KINDS = ("steep", "slant30", "slant45", "flat", "corner")
METHODS = ("gaussian", "thinning")


def line_errors(uv, truth, max_segment_px=3.0):
    d = distance_to_polyline_px(uv, truth, max_segment_px=max_segment_px)
    cov = (cKDTree(uv).query(truth)[0] <= 1.5).mean() if len(uv) else 0.0
    return d, cov


def row(cells, widths):
    return "  ".join(str(c).ljust(w) if i < 3 else str(c).rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))


WIDTHS = (9, 12, 16, 8, 8, 9, 9)
HEADER = ("method", "condition", "source", "points", "cover", "RMS px", "p99 px")


def print_row(method, cond, source, d, cov, widths=WIDTHS):
    rms = np.sqrt(np.mean(d ** 2)) if len(d) else float("nan")
    p99 = np.percentile(d, 99) if len(d) else float("nan")
    print(row((method, cond, source, len(d), f"{cov:.2f}", f"{rms:.4f}", f"{p99:.3f}"), widths), flush=True)


def centre_line_synthetic(quick):
    kinds = KINDS[:2] + KINDS[3:4] if quick else KINDS
    for cond, kw in SYNTH_CONDITIONS.items():
        for method in METHODS:
            ds, covs = [], []
            for i, kind in enumerate(kinds):
                curve = curve_px(kind, SYNTH_SIZE)
                img = stripe_image(curve, SYNTH_SIZE, seed=i, **kw)
                lc = extract_line(img, method)
                d, cov = line_errors(lc.uv_px, curve, np.inf)
                ds.append(d)
                covs.append(cov)
            print_row(method, cond, f"analytic x{len(kinds)}", np.concatenate(ds), float(np.mean(covs)))


def variants(tool, rig):
    """The measured reasons of three choices (docs/vision.md)."""
    frames = []
    for k, kind in enumerate(("slant30", "slant45", "corner")):
        curve = curve_px(kind, SYNTH_SIZE)
        frames.append(("analytic", stripe_image(curve, SYNTH_SIZE, seed=20 + k), curve, None))
    if tool is not None:
        from scanner.twin import render_frame, true_stripe_px
        for cam in rig.calibration.cameras:
            frames.append(("twin", render_frame(tool, rig, cam, 10.0, seed=21), true_stripe_px(tool, rig, cam, 10.0), 3.0))
    widths = (32, 0) + WIDTHS[2:]
    print(row(("Gaussian profile direction", "", "source", "points", "cover", "RMS px", "p99 px"), widths))
    for label, params in (("profile along the normal always", VisionParams(resample_above_deg=0.0)),
                          ("normal beyond 10 deg (default)", VisionParams()),
                          ("pixel row/column only", VisionParams(resample_above_deg=90.0))):
        for source in ("analytic", "twin"):
            sel = [f for f in frames if f[0] == source]
            if not sel:
                continue
            ds, covs = [], []
            for _, img, truth, seg in sel:
                lc = extract_line(img, "gaussian", params)
                d, cov = line_errors(lc.uv_px, truth, seg or np.inf)
                ds.append(d)
                covs.append(cov)
            print_row(label, "", f"{source} x{len(sel)}", np.concatenate(ds), float(np.mean(covs)), widths)
    # thresholds: Otsu against the noise threshold on frames where the line is < 1% of the pixels
    params = VisionParams()
    rng = np.random.default_rng(0)
    noise_only = np.clip(10 + 2 * rng.standard_normal(SYNTH_SIZE[::-1]), 0, 255).astype(np.uint8)
    for source, img, _, _ in frames[:1] + frames[3:4] + [("noise only", noise_only, None, None)]:
        fr = prepare_frame(img, params)
        t_otsu = otsu_threshold(fr.image)
        t_noise = line_threshold(fr, params)
        print(f"  threshold on {source}: Otsu {t_otsu:.0f} DN -> {np.mean(fr.image > t_otsu) * 100:.2f}% of pixels; "
              f"noise threshold {t_noise:.1f} DN -> {np.mean(fr.image > t_noise) * 100:.2f}%")
    # denoising before thresholding in the thinning route: none, median 3x3, seed 003's weighted median
    curve = curve_px("steep", SYNTH_SIZE)
    for name, denoise in (("none", None), ("median 3x3", lambda im: cv2.medianBlur(im, 3)),
                          ("weighted median (seed 003)", weighted_median_3x3)):
        cells = []
        for cond in ("low SNR", "speckle 30%"):
            img = stripe_image(curve, SYNTH_SIZE, seed=30, **SYNTH_CONDITIONS[cond])
            c0 = time.process_time()
            img = denoise(img) if denoise else img
            dt = time.process_time() - c0
            lc = extract_line(img, "thinning", VisionParams(median_px=0))
            d, cov = line_errors(lc.uv_px, curve, np.inf)
            cells.append(f"{cond} cover {cov:.2f} RMS {np.sqrt(np.mean(d ** 2)) if len(d) else np.nan:.3f} px")
        print(f"  thinning after {name:27s}: {'; '.join(cells)}; {dt * 1e3:.0f} ms/frame")


def weighted_median_3x3(img: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Seed 003's improved median: drop the window's min and max, weight the rest by
    1 / (1 + max(|p - median|, T)^2) with T the mean deviation, output the weighted mean.
    Written here only as the candidate the benchmark compares (row chunks bound the memory)."""
    h, w = img.shape
    pad = np.pad(img.astype(np.float32), 1, mode="edge")
    out = np.empty((h, w), np.float32)
    for r0 in range(0, h, chunk):
        r1 = min(h, r0 + chunk)
        stack = np.sort(np.stack([pad[r0 + dy:r1 + dy, dx:dx + w] for dy in range(3) for dx in range(3)], -1), -1)
        p = stack[..., 1:-1]
        dev = np.abs(p - p[..., 3:4])
        wk = 1.0 / (1.0 + np.maximum(dev, dev.mean(axis=-1, keepdims=True)) ** 2)
        out[r0:r1] = (wk * p).sum(-1) / wk.sum(-1)
    return np.clip(np.round(out), 0, np.iinfo(img.dtype).max).astype(img.dtype)


def twin_conditions(rig):
    o = rig.optics
    return {
        "unsaturated": rig,
        "saturated": rig.with_optics(laser_e=5 * o.laser_e),
        "low SNR": rig.with_optics(laser_e=o.laser_e / 6, read_noise_e=200.0),
        "reflection": rig.with_optics(false_reflection_gain=0.5, false_reflection_offset_px=(14.0, 0.0)),
    }


def centre_line_twin(tool, rig, thetas):
    from scanner.twin import render_frame, true_stripe_px
    for cond, r in twin_conditions(rig).items():
        frames = []
        for th in thetas:
            for k, cam in enumerate(r.calibration.cameras):
                frames.append((render_frame(tool, r, cam, th, seed=11 + k), true_stripe_px(tool, r, cam, th)))
        for method in METHODS:
            ds, covs = [], []
            for img, truth in frames:
                lc = extract_line(img, method)
                d, cov = line_errors(lc.uv_px, truth)
                ds.append(d)
                covs.append(cov)
            print_row(method, cond, f"twin {rig.name} x{len(frames)}", np.concatenate(ds), float(np.mean(covs)))


def cloud_3d(tool, rig, step_deg, folder):
    from scanner.tool_model import signed_distance_mm
    from scanner.twin.scan import render_scan
    t0 = time.perf_counter()
    render_scan(tool, rig, folder, step_deg=step_deg, seed=5, workers=2)
    print(f"  rendered {int(round(360 / step_deg))} steps x {len(rig.calibration.cameras)} cameras "
          f"in {time.perf_counter() - t0:.0f} s", flush=True)
    scan = open_scan(folder)
    widths = (16, 8, 10, 8, 8, 10)
    print(row(("cloud", "points", "median um", "p99 um", "max um", "disagreed"), widths))
    for method in METHODS:
        cloud = build_cloud(scan, VisionParams(method=method, workers=2))
        for label, pts in (("fused", cloud.points_mm()),
                           *[(c, np.concatenate([ln.xyz_mm for ln in cloud.per_camera if ln.camera == c]))
                             for c in scan.cameras]):
            d = np.abs(signed_distance_mm(tool, pts)) * 1e3
            print(row((f"{method} {label}", len(pts), f"{np.median(d):.2f}", f"{np.percentile(d, 99):.1f}",
                       f"{d.max():.0f}", cloud.stats["fusion"]["disagreed"] if label == "fused" else ""),
                      widths), flush=True)
        print(f"  {method}: fusion {cloud.stats['fusion']}, empty lines {cloud.stats['empty_lines']}, "
              f"build_cloud wall {cloud.stats['timing_s']['wall']:.1f} s for {cloud.stats['frames']} frames "
              f"(2 workers, pool start included)")
    # steady-state cost per frame, one process, CPU time: what 720 frames on 2 cores would take
    params, bgs = VisionParams(workers=1), {c: scan.background_frame(c) for c in scan.cameras}
    cpu = []
    for i in range(len(scan.steps)):
        c0 = time.process_time()
        process_step(scan, i, params, bgs)
        cpu.append((time.process_time() - c0) / len(scan.steps[i].frames))
    per = statistics.median(cpu)
    print(f"  gaussian, {rig.name}: decode + extract + triangulate {per * 1e3:.1f} ms CPU/frame -> "
          f"720 frames on 2 cores ~ {720 * per / 2:.1f} s")


def timed(fn, repeat):
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu) * 1e3, statistics.median(wall) * 1e3


def speed(steps, calib, repeat):
    """Per-frame and per-step costs on one core, as a pool worker pays them.

    ``steps``: [(theta_deg, {camera: frame})]. Decoding is timed on the frames
    as :class:`ScanWriter` stores them (unfiltered rows) read back through
    :meth:`Scan.frame`, against libpng (cv2.imread) on the same file.
    """
    kept = keep_frame_memory()  # what _init_worker does
    cv2.setNumThreads(1)
    name0, cam = next(iter(calib.cameras.items()))
    frames = [f[name0] for _, f in steps]

    def gaussian(img):
        lc = extract_line(img, "gaussian", size_px=cam.size_px)
        triangulate_line(lc.uv_px, cam, calib.laser, 0.0)

    def thinning(img):
        lc = extract_line(img, "thinning", size_px=cam.size_px)
        triangulate_line(lc.uv_px, cam, calib.laser, 0.0)

    print(f"  frame memory kept in the heap (glibc mallopt): {kept}")
    res = {}
    for name, fn in (("gaussian", gaussian), ("thinning", thinning)):
        cpu, wall = zip(*(timed(lambda: fn(img), repeat if name == "gaussian" else max(2, repeat // 5))
                          for img in frames))
        res[name] = (statistics.median(cpu), statistics.median(wall))
        print(f"  {name:9s} extraction + triangulation: {res[name][0]:7.1f} ms CPU, {res[name][1]:7.1f} ms wall "
              f"(median over {len(frames)} frames)", flush=True)
    print(f"  ratio thinning / gaussian: {res['thinning'][0] / res['gaussian'][0]:.1f}x (CPU)")
    with tempfile.TemporaryDirectory() as tmp:
        with ScanWriter(tmp, calib) as w:
            for theta, f in steps:
                w.add_step(theta, f)
        scan = open_scan(tmp)
        dec = statistics.median(timed(lambda: scan.frame(i, name0), repeat)[0] for i in range(len(steps)))
        png = str(Path(tmp) / scan.steps[0].frames[name0])
        libpng = timed(lambda: cv2.imread(png, cv2.IMREAD_UNCHANGED), max(2, repeat // 3))[0]
        print(f"  PNG decode (Scan.frame, unfiltered rows, libdeflate): {dec:.1f} ms CPU; libpng on the same file "
              f"{libpng:.1f} ms")
    fuse = float("nan")
    if len(calib.cameras) > 1:
        params = VisionParams()
        lines = [step_lines(i, th, f, calib, params) for i, (th, f) in enumerate(steps)]
        fuse = statistics.median(timed(lambda: fuse_lines(ln), repeat)[0] for ln in lines)
        print(f"  fusion of {len(calib.cameras)} cameras' lines ({np.mean([len(x) for ln in lines for x in ln]):.0f} "
              f"points each): {fuse:.2f} ms CPU per step")
    per_step = len(calib.cameras) * (dec + res["gaussian"][0]) + (fuse if fuse == fuse else 0.0)
    print(f"  decode + gaussian {dec + res['gaussian'][0]:.1f} ms/frame, {per_step:.1f} ms/step -> 360 steps on "
          f"2 workers ~ {360 * per_step / 2 / 1e3:.1f} s (issue 4: whole analysis <= 10 s)")


def recorded_scan(folder):
    """build_cloud on a recorded scan as ``scanhead analyze`` runs it: stages summed over workers, wall, CPU."""
    import resource
    scan = open_scan(folder)
    ru0 = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    cloud = build_cloud(scan, VisionParams(workers=2))
    ru1 = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    user = sum(b.ru_utime - a.ru_utime for a, b in zip(ru0, ru1))
    sys_ = sum(b.ru_stime - a.ru_stime for a, b in zip(ru0, ru1))
    faults = sum(b.ru_minflt - a.ru_minflt for a, b in zip(ru0, ru1))
    t = cloud.stats["timing_s"]
    stages = ", ".join(f"{k} {t[k]:.2f}" for k in ("read", "extract", "triangulate", "fuse"))
    print(f"  {len(scan.steps)} steps, {cloud.stats['frames']} frames: stage seconds summed over workers: {stages}; "
          f"wall {t['wall']:.2f} s")
    print(f"  processes: user {user:.2f} s, sys {sys_:.2f} s, {faults / 1e3:.0f} k minor page faults; "
          f"fusion {cloud.stats['fusion']}")


def thinning_implementations(frames_and_truth):
    from skimage.morphology import skeletonize
    params = VisionParams()
    t_cv, t_sk, e_cv, e_sk = [], [], [], []
    for img, truth in frames_and_truth:
        mask = threshold_mask(prepare_frame(img, params), params)
        t_cv.append(timed(lambda: cv2.ximgproc.thinning(mask, thinningType=cv2.ximgproc.THINNING_ZHANGSUEN), 3)[0])
        t_sk.append(timed(lambda: skeletonize(mask > 0), 3)[0])
        for skel, errs in ((cv2.ximgproc.thinning(mask, thinningType=cv2.ximgproc.THINNING_ZHANGSUEN) > 0, e_cv),
                           (skeletonize(mask > 0), e_sk)):
            vv, uu = np.nonzero(skel)
            errs.append(distance_to_polyline_px(np.column_stack([uu, vv]).astype(float), truth))
    for name, t, e in (("cv2.ximgproc.thinning", t_cv, e_cv), ("skimage skeletonize", t_sk, e_sk)):
        e = np.concatenate(e)
        print(f"  {name:22s} {statistics.median(t):7.1f} ms CPU/frame   RMS {np.sqrt(np.mean(e ** 2)):.3f} px  "
              f"points {len(e)}")


def synthetic_big_frames(n):
    size = (2560, 1920)
    return [(stripe_image(curve_px(k, size), size, seed=i), curve_px(k, size)) for i, k in enumerate(KINDS[:n])]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    ap.add_argument("--no-twin", action="store_true", help="analytic stripes only")
    ap.add_argument("--step-deg", type=float, default=30.0, help="axis step of the 3-D twin scan")
    ap.add_argument("--scan", help="also time build_cloud on this recorded scan folder (issue 4: a 360-step, "
                                   "2-camera 2560x1920 scan), stage by stage")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    twin = not args.no_twin
    if twin:
        try:
            from scanner.tool_model import load_tool
            from scanner.twin import load_rig, render_frame
        except ImportError as exc:
            print(f"twin not available ({exc}); analytic stripes only")
            twin = False

    tool = rig = None
    print("== 1. centre line (px): distance of the centres to the true line ==")
    print(row(HEADER, WIDTHS))
    centre_line_synthetic(args.quick)
    if twin:
        tool, rig = load_tool("endmill_4f_12"), load_rig("head_1280")
        centre_line_twin(tool, rig, [10.0] if args.quick else [10.0, 55.0])

    print("\n== 1b. method choices (Gaussian profile direction, threshold, median before thinning) ==")
    variants(tool, rig)

    if twin:
        print(f"\n== 2. 3-D error (um): |signed distance| of the cloud to the tool, {rig.name}, "
              f"step {args.step_deg} deg ==")
        with tempfile.TemporaryDirectory() as tmp:
            cloud_3d(tool, rig, args.step_deg, Path(tmp) / "scan")

    print("\n== 3. speed, one core, 2560x1920 ==")
    if twin:
        big_rig = load_rig("paper_2560")
        calib = big_rig.calibration
        steps = [(th, {c: render_frame(tool, big_rig, c, th, seed=3) for c in calib.cameras})
                 for th in ([10.0] if args.quick else [10.0, 100.0])]
    else:
        s2 = np.sqrt(0.5)
        cam = look_at_camera("cam0", [5 + 100 * s2, 100 * s2, 47.5], [5, 0, 47.5], [0, 0, 1], 3370.0, (2560, 1920))
        calib = HeadCalibration({"cam0": cam}, LaserPlane(np.array([0.0, 1.0, 0.0]), 0.0))
        steps = [(0.0, {"cam0": f}) for f, _ in synthetic_big_frames(2 if args.quick else 3)]
    speed(steps, calib, 5 if args.quick else 15)
    if args.scan:
        print(f"\n== 3b. build_cloud on the recorded scan {args.scan}, 2 workers ==")
        recorded_scan(args.scan)

    print("\n== 4. Zhang-Suen thinning: OpenCV contrib vs scikit-image, 2560x1920 analytic frames ==")
    thinning_implementations(synthetic_big_frames(1 if args.quick else 2))
    print(f"\nbench_vision: {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
