"""``build_cloud``: a recorded scan to an organised cloud, frame by frame.

Frames are decoded, extracted and triangulated one step at a time (in a small
process pool when ``params.workers > 1``: PNG decoding and extraction are the
cost and parallelise per step); only the lines travel back, so memory stays
one step's frames per worker however long the scan. The calling process
collects the steps; once all are in, stray light is rejected (a point needs
the neighbouring steps' lines to confirm it, :mod:`scanner.vision.stray`) and
each step's cameras are fused.
"""
from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Mapping

import cv2
import numpy as np

from scanner.calibration import HeadCalibration
from scanner.cloud import LaserLine, OrganisedCloud
from scanner.scan_format import RecordedCrop, Scan, ScanWriter
from scanner.vision.extract import LINE_END_TRIM_PX, band_around, crop_of, extract_line
from scanner.vision.line import LineCentres
from scanner.vision.preprocess import FrameStats, frame_stats
from scanner.vision.fusion import FusionCounts, fuse_lines, order_along_sheet
from scanner.vision.params import VisionParams
from scanner.vision.stray import StrayParams, reject_stray
from scanner.vision.triangulation import triangulate_line

__all__ = ["CloudAccumulator", "build_cloud", "keep_frame_memory", "process_step", "process_steps", "record_cropped", "recorded_form",
           "step_lines"]

_log = logging.getLogger(__name__)

_TASK_STEPS = 4  # consecutive steps per pool task

# glibc mallopt parameters and the values frame-by-frame work wants (a 2560x1920 frame is 5 MB;
# one frame's temporaries peak at a few tens of MB)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_MALLOPT = ((_M_MMAP_THRESHOLD, 32 << 20),    # the most mallopt accepts on 64-bit glibc
            (_M_TRIM_THRESHOLD, 512 << 20), (_M_TOP_PAD, 64 << 20))


def keep_frame_memory() -> bool:
    """Make this process keep freed frame-sized buffers for the next frame (glibc only).

    By default glibc serves every multi-MB temporary with its own mmap and gives
    it back on free, so each frame pays page faults and kernel zeroing for each
    temporary again (the 720-frame benchmark scan: 1.0 M minor faults, 2.1 s of
    system time). Serving them from the heap and not trimming it keeps them
    mapped and reused. Process-wide and idempotent; call it in any process that
    extracts frames one after another (the pool workers, the in-process build,
    the live scan's extraction). Returns whether glibc took all settings;
    elsewhere (not glibc) it changes nothing and returns False.
    """
    if "CS_GNU_LIBC_VERSION" not in os.confstr_names:
        return False  # another C library: its allocator, its own policy
    mallopt = ctypes.CDLL(None).mallopt
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    refused = [param for param, value in _MALLOPT if mallopt(param, value) != 1]
    if refused:
        _log.warning("glibc mallopt refused parameters %s: frames keep paying page faults", refused)
    return not refused


def step_lines(step: int, theta_deg: float, frames: Mapping[str, np.ndarray | RecordedCrop | None],
               calibration: HeadCalibration, params: VisionParams,
               backgrounds: Mapping[str, np.ndarray | None] | None = None, timing: dict[str, float] | None = None,
               previous: Mapping[str, LaserLine] | None = None,
               searches: dict[str, LineCentres] | None = None) -> list[LaserLine]:
    """Per-camera lines (ordered along the sheet) of one axis position from frames in memory.

    ``frames`` maps camera name to the whole image, or a :class:`RecordedCrop`
    (absent or None: a missed trigger); every camera of ``calibration`` gets a
    line, empty ones with the reason. The live scan calls this as frames
    arrive; :func:`build_cloud` for recorded scans. ``timing`` (if given)
    accumulates extract/triangulate seconds. ``previous``: the step before's
    lines (camera -> line); a whole frame is searched first in the band of
    ``params.band_px`` around that camera's line (``extract_line``).
    ``searches`` (if given) gets camera -> the extracted centres (where they
    were searched, the band and its frame statistics: what recording a crop needs).
    """
    backgrounds = backgrounds or {}
    lines = []
    for cam_name, camera in calibration.cameras.items():
        img = frames.get(cam_name)
        if img is None:
            lines.append(LaserLine.empty(step, theta_deg, cam_name, "frame missing"))
            continue
        t0 = time.perf_counter()
        bg = backgrounds.get(cam_name)
        if isinstance(img, RecordedCrop):
            stats = None if img.stats is None else FrameStats(**img.stats)
            centres = extract_line(img.pixels, params=params, background=bg, size_px=camera.size_px,
                                   origin=img.origin, stats=stats)
        else:
            prev = (previous or {}).get(cam_name)
            band = band_around(prev.uv_px, camera.size_px, params.band_px) if prev is not None and params.band_px else None
            centres = extract_line(img, params=params, background=bg, size_px=camera.size_px, band=band)
        t1 = time.perf_counter()
        if searches is not None:
            searches[cam_name] = centres
        xyz = triangulate_line(centres.uv_px, camera, calibration.laser, theta_deg)
        good = np.isfinite(xyz).all(axis=1)
        xyz, uv, w = xyz[good], centres.uv_px[good], centres.weight[good]
        order = order_along_sheet(xyz)
        reason = centres.reason if len(centres) == 0 else ("" if len(xyz) else "no ray meets the laser plane")
        lines.append(LaserLine(step, theta_deg, cam_name, xyz[order], uv[order], w[order], reason))
        if timing is not None:
            timing["extract"] += t1 - t0
            timing["triangulate"] += time.perf_counter() - t1
            timing[f"searched_{centres.searched}"] = timing.get(f"searched_{centres.searched}", 0) + 1
    return lines


def recorded_form(image: np.ndarray, centres: LineCentres, params: VisionParams,
                  background: np.ndarray | None = None) -> np.ndarray | RecordedCrop:
    """What to record of a live frame whose line ``centres`` came from: a crop around the Gaussian
    method's line seeds within what was searched (the whole frame or a band), with the whole
    frame's statistics and the search's reduced level (read back, it gives the same line:
    :func:`~scanner.vision.extract.crop_of`); the whole frame where there were no seeds."""
    if centres.reach is None or centres.searched == "window":
        return image  # no Gaussian seeds (no line, thinning) or already a crop: as it came
    st = centres.stats or frame_stats(image, params, background)
    crop = crop_of(centres, image.shape[::-1])
    return RecordedCrop(crop.of(image), crop.origin, {"level_dn": st.level_dn, "noise_dn": st.noise_dn,
                                                      "saturated_share": st.saturated_share,
                                                      "reduced_level_dn": centres.reduced_level_dn})


def record_cropped(scan: Scan, folder: str | Path, params: VisionParams,
                   whole: Callable[[int], bool] = lambda step: False) -> OrganisedCloud:
    """Record ``scan`` again in ``folder`` as the station records a live scan, and return its live cloud.

    Steps in order, each frame searched in the band of the step before's line
    and written as :func:`recorded_form` of that search (whole where the whole
    frame was searched, and at the steps where ``whole(step)``), the
    backgrounds whole. Turns a recording of whole frames into a cropped one.
    """
    backgrounds = _backgrounds(scan)
    acc, previous = CloudAccumulator(params), None
    with ScanWriter(folder, scan.calibration, tool_id=scan.tool_id) as writer:
        writer.set_background({c: f for c, f in backgrounds.items() if f is not None})
        for st in scan.steps:
            frames = {c: scan.frame(st.index, c) for c in st.frames}
            searches: dict[str, LineCentres] = {}
            lines = step_lines(st.index, st.theta_deg, frames, scan.calibration, params, backgrounds, None, previous,
                               searches)
            writer.add_step(st.theta_deg, frames if whole(st.index) else
                            {c: recorded_form(f, searches[c], params, backgrounds.get(c)) for c, f in frames.items()})
            acc.add(lines, {})
            previous = {ln.camera: ln for ln in lines}
    return acc.cloud()


def process_step(scan: Scan, step_index: int, params: VisionParams, backgrounds: dict[str, np.ndarray | None],
                 previous: Mapping[str, LaserLine] | None = None) -> tuple[list[LaserLine], dict[str, float]]:
    """Per-camera lines of one recorded step and the seconds spent per stage (read, extract, triangulate).

    ``previous``: the lines of step ``step_index - 1`` (camera -> line), when known: its bands.
    """
    step = scan.steps[step_index]
    timing = {"read": 0.0, "extract": 0.0, "triangulate": 0.0}
    t0 = time.perf_counter()
    frames = {cam: scan.frame_window(step.index, cam) for cam in step.frames}
    timing["read"] = time.perf_counter() - t0
    lines = step_lines(step.index, step.theta_deg, frames, scan.calibration, params, backgrounds, timing, previous)
    return lines, timing


def process_steps(scan: Scan, first: int, stop: int, params: VisionParams, backgrounds: dict[str, np.ndarray | None],
                  previous: Mapping[str, LaserLine] | None = None) -> list[tuple[list[LaserLine], dict[str, float]]]:
    """:func:`process_step` over the consecutive steps ``first .. stop - 1``, each searched in the bands
    of the one before (``previous``: the lines of step ``first - 1``, if known)."""
    out = []
    for i in range(first, stop):
        lines, timing = process_step(scan, i, params, backgrounds, previous)
        previous = {ln.camera: ln for ln in lines}
        out.append((lines, timing))
    return out


# Per-worker state of the process pool (set once by the initializer, read by every task of that
# worker): the scan and its laser-off frames would otherwise be pickled with every step.
_WORKER: dict = {}


def _init_worker(scan: Scan, params: VisionParams) -> None:
    keep_frame_memory()
    cv2.setNumThreads(1)  # the pool is the parallelism; OpenCV's own threads would fight it for 2 cores
    _WORKER.update(scan=scan, params=params, backgrounds=_backgrounds(scan))


def _worker_steps(first_stop: tuple[int, int]):
    first, stop = first_stop
    last = _WORKER.get("last")  # this worker's previous task may have ended just before this one
    previous = last[1] if last is not None and last[0] == first - 1 else None
    out = process_steps(_WORKER["scan"], first, stop, _WORKER["params"], _WORKER["backgrounds"], previous)
    _WORKER["last"] = (stop - 1, {ln.camera: ln for ln in out[-1][0]})
    return out


def _backgrounds(scan: Scan) -> dict[str, np.ndarray | None]:
    return {cam: scan.background_frame(cam) for cam in scan.cameras}


class CloudAccumulator:
    """Collects per-step lines into an :class:`OrganisedCloud`.

    Used by :func:`build_cloud` on a recorded scan and by the controller on
    live frames (``add(step_lines(...), timing)`` while the axis moves on).
    :meth:`cloud` rejects stray light, which needs every step's neighbours,
    and fuses the cameras of each step.
    """

    def __init__(self, params: VisionParams, stray: StrayParams = StrayParams()):
        self.params = params
        self.stray = stray
        self.t_start = time.perf_counter()
        self.timing = {"read": 0.0, "extract": 0.0, "triangulate": 0.0, "stray": 0.0, "fuse": 0.0}
        self.per_camera: list[LaserLine] = []
        self.empty: Counter = Counter()
        self.points: Counter = Counter()
        self.frames = 0
        self.missing = 0
        self.searched: Counter = Counter()  # frames by where their line was searched (extract_line)

    def add(self, lines: list[LaserLine], timing: dict[str, float]) -> None:
        """One step's per-camera lines (``timing``: seconds per stage, and ``searched_*`` frame counts)."""
        for k, v in timing.items():
            if k.startswith("searched_"):
                self.searched[k[len("searched_"):]] += int(v)
            else:
                self.timing[k] = self.timing.get(k, 0.0) + v
        self.per_camera.extend(lines)
        for ln in lines:
            self.points[ln.camera] += len(ln)
            if ln.reason == "frame missing":
                self.missing += 1
            else:
                self.frames += 1
                if ln.reason:
                    self.empty[ln.reason] += 1

    def cloud(self) -> OrganisedCloud:
        t0 = time.perf_counter()
        per_camera, stray = reject_stray(self.per_camera, self.stray)
        t1 = time.perf_counter()
        counts = FusionCounts()
        fused: dict[int, LaserLine] = {}
        by_step: dict[int, list[LaserLine]] = {}
        for ln in per_camera:
            by_step.setdefault(ln.step, []).append(ln)
        for step, lines in by_step.items():  # steps in the order they came
            fused[step], c = fuse_lines(lines, self.params.fuse_tol_mm, self.params.fuse_cover_mm)
            counts.add(c)
        self.timing["stray"] += t1 - t0
        self.timing["fuse"] += time.perf_counter() - t1
        timing = dict(self.timing, wall=time.perf_counter() - self.t_start)
        stats = {"frames": self.frames, "missing_frames": self.missing,
                 "empty_lines": dict(self.empty), "points": dict(self.points), "stray": stray.as_dict(),
                 "fusion": {"averaged": counts.averaged, "single": counts.single, "disagreed": counts.disagreed},
                 "searched": dict(self.searched),
                 "method": self.params.method, "line_end_trim_px": LINE_END_TRIM_PX[self.params.method],
                 "timing_s": timing}
        return OrganisedCloud(list(fused.values()), per_camera, stats)


def build_cloud(scan: Scan, params: VisionParams | None = None, progress: Callable[[int, int], None] | None = None,
                stray: StrayParams = StrayParams()) -> OrganisedCloud:
    """The organised cloud of ``scan``: per-camera lines, one fused line per step, and ``stats``.

    ``stats`` holds ``frames``, ``missing_frames``, ``empty_lines`` (reason ->
    count), ``points`` per camera (as extracted), ``stray`` (points dropped as
    stray light: ``unconfirmed``, ``outside_envelope``, and the
    ``envelope_radius_mm``), ``fusion`` (averaged / single / disagreed point
    counts), ``line_end_trim_px`` (what the line method loses at a line's end) and ``timing_s``: seconds per stage summed over frames (``read`` =
    PNG decode, ``extract``, ``triangulate``; ``stray`` and ``fuse`` over the
    scan) and the ``wall`` time of the whole build. ``progress(done, total)`` is called per step.
    ``stray``: the stray-light rejection's parameters.
    """
    params = params or VisionParams()
    n = len(scan.steps)
    acc = CloudAccumulator(params, stray)

    def consume(results) -> None:
        done = 0
        for task in results:
            for lines, t in task:
                acc.add(lines, t)
                done += 1
                if progress:
                    progress(done, n)

    if params.workers > 1 and n > 1:
        ctx = multiprocessing.get_context("spawn")  # safe whatever threads the caller runs
        with ProcessPoolExecutor(params.workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(scan, params)) as pool:
            # tasks of consecutive steps: all but a task's first are searched in the band of the step
            # before; small (~60 ms), since the last one decides when the pool is done
            tasks = [(i, min(i + _TASK_STEPS, n)) for i in range(0, n, _TASK_STEPS)]
            consume(pool.map(_worker_steps, tasks))
    else:
        keep_frame_memory()
        consume([process_steps(scan, 0, n, params, _backgrounds(scan))])
    return acc.cloud()
