"""A whole twin scan: every step's frames, laser-off backgrounds and the truth beside it."""
from __future__ import annotations

import concurrent.futures as cf
import json
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from scanner.scan_format import ScanWriter
from scanner.twin.render import render_frame
from scanner.twin.rig import Rig

__all__ = ["render_scan", "frame_seed", "covered_fluted_zone_mm", "truth_heights_mm"]

_scene: tuple = ()


def frame_seed(seed: int, step: int, camera_index: int, laser_on: bool = True) -> int:
    """The seed of one frame of a scan: independent streams per (scan seed, step, camera)."""
    return int(np.random.SeedSequence((seed, int(laser_on), step, camera_index)).generate_state(1)[0])


def _init(tool, rig) -> None:
    global _scene  # one scene per worker process, pickled once
    _scene = (tool, rig)


def _render_step(job: tuple[int, float, int]) -> dict[str, np.ndarray]:
    step, theta, seed = job
    tool, rig = _scene
    return {cam: render_frame(tool, rig, cam, theta, frame_seed(seed, step, k))
            for k, cam in enumerate(rig.calibration.cameras)}


def covered_fluted_zone_mm(tool, rig: Rig) -> tuple[float, float]:
    """The part of the tool's fluted zone that every camera of the rig has in view (z, mm).

    Where the sheet's line on the tool's envelope projects inside the image.
    """
    z0, z1 = tool.fluted_zone_mm
    z = np.linspace(z0, z1, 401)
    n, d = rig.calibration.laser.normal, rig.calibration.laser.d_mm
    y = d / n[1] if abs(n[1]) > 1e-9 else 0.0
    x = np.sqrt(max(tool.bounds_mm[0] ** 2 - y ** 2, 0.0))
    ok = np.ones(len(z), bool)
    for cam in rig.calibration.cameras.values():
        uv = cam.project(np.column_stack([np.full_like(z, x), np.full_like(z, y), z]))
        w, h = cam.size_px
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    if not ok.any():
        raise ValueError(f"rig {rig.name} does not see the fluted zone {z0:g}..{z1:g} mm of {tool.name}")
    return float(z[ok].min()), float(z[ok].max())


def truth_heights_mm(tool, rig: Rig, count: int = 5) -> list[float]:
    """Heights of ``truth.json``: ``count`` sections spread over the covered fluted zone.

    Kept 10 % of the zone (at least 1 mm) away from its ends, where the flutes
    run out and the tip's flat end begins.
    """
    z0, z1 = covered_fluted_zone_mm(tool, rig)
    m = max(0.1 * (z1 - z0), 1.0)
    return [round(float(z), 3) for z in np.linspace(z0 + m, z1 - m, count)]


def render_scan(tool, rig: Rig, out_dir: str | Path, step_deg: float = 1.0, seed: int = 0,
                turns: float = 1.0, workers: int = 2,
                progress: Callable[[int, int], None] | None = None) -> Path:
    """Render a ``regrind-scan/1`` folder of ``tool`` on ``rig`` and ``truth.json`` beside it.

    Steps ``theta = 0, step_deg, ...`` over ``turns`` turns, every camera per
    step, one laser-off background frame per camera, deterministic per
    ``seed`` (independent of ``workers``), rendered by a pool of ``workers``
    processes. ``truth.json``, beside ``scan.json``, is the ``regrind-result/1``
    document of the tool at :func:`truth_heights_mm`: what a perfect analysis
    reports (the analysis never reads it). Returns the folder.
    """
    from scanner.tool_model import truth

    if step_deg <= 0:
        raise ValueError(f"step_deg must be > 0, got {step_deg}")
    out = Path(out_dir)
    thetas = np.arange(0.0, 360.0 * turns - 1e-9, step_deg)
    z_list = truth_heights_mm(tool, rig)
    cams = list(rig.calibration.cameras)
    extra = {"twin": {"tool": tool.name, "rig": rig.name, "seed": seed, "step_deg": step_deg,
                      "note": "rendered by scanner.twin; truth.json holds what a perfect analysis reports"}}
    writer = ScanWriter(out, rig.calibration, tool_id=tool.name, extra=extra)
    jobs = [(i, float(th), seed) for i, th in enumerate(thetas)]
    with cf.ProcessPoolExecutor(max(1, workers), initializer=_init, initargs=(tool, rig)) as pool:
        backgrounds = {cam: pool.submit(render_frame, tool, rig, cam, 0.0, frame_seed(seed, 0, k, False), False)
                       for k, cam in enumerate(cams)}
        for i, frames in enumerate(pool.map(_render_step, jobs)):
            writer.add_step(jobs[i][1], frames)
            if progress:
                progress(i + 1, len(jobs))
        writer.set_background({cam: f.result() for cam, f in backgrounds.items()})
    writer.close()
    (out / "truth.json").write_text(json.dumps(truth(tool, z_list), indent=1), encoding="utf-8")
    return out


def with_missed_triggers(scan_dir: str | Path, out_dir: str | Path, every: Mapping[str, int],
                         phase: int = 3) -> Path:
    """The recording ``scan_dir`` with missed triggers: step ``i`` lacks camera ``c``'s frame where
    ``i % every[c] == phase``. Written to ``out_dir`` (its ``scan.json`` and ``truth.json``; the camera
    folders link to the original's frames, so the recording's frame paths stay valid). Returns it."""
    src, out = Path(scan_dir), Path(out_dir)
    doc = json.loads((src / "scan.json").read_text(encoding="utf-8"))
    for i, step in enumerate(doc["steps"]):
        for cam, n in every.items():
            if i % n == phase:
                step["frames"].pop(cam, None)
    out.mkdir(parents=True, exist_ok=True)
    for cam in doc["cameras"]:
        if not (out / cam).exists():
            (out / cam).symlink_to((src / cam).resolve())
    if (src / "truth.json").exists():
        (out / "truth.json").write_text((src / "truth.json").read_text(encoding="utf-8"), encoding="utf-8")
    (out / "scan.json").write_text(json.dumps(doc), encoding="utf-8")
    return out
