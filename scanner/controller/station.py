"""The station: the machine's devices behind their interfaces, and the scan work on them.

:class:`Station` implements the controller's :class:`~scanner.controller.Work`
with an :class:`~machine_interface.axis.Axis`, a head link and camera
backends. It does not know whether they are real or twins; only
:func:`open_station` (which opens them from the station configuration) does.

Per step: move the axis, arm the cameras, expose (the head lights the laser
only for the exposure), collect the frames. Each step's laser lines are
extracted in a worker thread while the axis moves on, so when the last frame
arrives only geometry and wear are left. Frames also go to disk as a
``regrind-scan/1`` folder as they are extracted (``record_frames``), so a scan
is never lost and ``scanhead analyze`` can redo its analysis with the same
code: by default each frame as the crop of the band its line was found in
(with the whole frame's statistics, so it gives the same line again), the
whole frame where the whole frame was searched, and every frame whole with
``record_full_frames``; the laser-off background always whole.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Awaitable, Callable

import numpy as np

from firmware_host.cameras import CameraLost
from firmware_host.head import InterlockOpen
from scanner.calibration import HeadCalibration
from scanner.controller.machine import ScanFailure, ScanRequest
from scanner.controller.station_config import StationConfig
from scanner.history.retention import DiskTooFull, RetentionPolicy, check_free_space, folder_bytes
from scanner.cloud import OrganisedCloud
from scanner.result_format import json_safe
from scanner.scan_format import ScanWriter
from scanner.trust import ScanNotTrusted
from scanner.vision import (CloudAccumulator, VisionParams, keep_frame_memory, recorded_form, step_lines,
                            vision_params)

log = logging.getLogger(__name__)

__all__ = ["Station", "ScanRecord", "FamilyProfile", "load_family_profile", "LiveStep"]

AXIS_WATCH_S = 0.02  # how often the station looks at the axis' latched fault between axis calls


@dataclass(frozen=True)
class FamilyProfile:
    """The parts of a tool-family profile the scan needs (validated by its schema)."""

    source: Path
    data: dict

    @property
    def thetas_deg(self) -> np.ndarray:
        s = self.data["scan"]
        n = int(round(s.get("sweep_deg", 360.0) / s["step_deg"]))
        return s.get("start_deg", 0.0) + s["step_deg"] * np.arange(n)


def load_family_profile(path: Path) -> FamilyProfile:
    from firmware_host.profiles.schemas import load_family

    return FamilyProfile(path, load_family(path))


@dataclass(frozen=True)
class LiveStep:
    """The newest step whose lines are extracted: what the machine page shows while a scan runs."""

    index: int
    steps: int
    theta_deg: float
    frames: dict[str, np.ndarray]
    lines: list  # LaserLine per camera (uv_px: where the line was found in that camera's frame)


@dataclass
class ScanRecord:
    """What a finished acquisition leaves: the recorded scan and its counts."""

    folder: Path
    family: FamilyProfile
    vision: VisionParams
    cloud: OrganisedCloud
    steps: int
    missed_frames: int
    seconds: float
    warnings: list[str] = field(default_factory=list)


class Station:
    """The scan work on one set of devices; see the module docstring."""

    def __init__(self, config: StationConfig, axis, head, cameras: dict[str, Any],
                 trigger_bits: dict[str, int], calibration: HeadCalibration,
                 analyse_folder: Callable[..., dict], tool_id: str | None = None):
        self.config = config
        self.axis, self.head, self.cameras = axis, head, cameras
        self.mask = sum(1 << b for b in trigger_bits.values())
        self.calibration = calibration
        self._analyse_folder = analyse_folder
        self.tool_id = tool_id
        keep_frame_memory()  # live extraction of frame after frame: no page faults per frame
        s = config.raw["scan"]
        self.frame_timeout_s = s["frame_timeout_s"]
        self.data_dir = Path(s["data_dir"])
        self.write_plots = s["plots"]
        self.retention = RetentionPolicy.from_station(config.raw["retention"])
        self.last_record: ScanRecord | None = None
        # the scan under way (or the last one): its name (recording folder and result stem), result file and
        # newest extracted step, for the history and the web pages
        self.scan_name: str | None = None
        self.result_path: Path | None = None
        self.live: LiveStep | None = None
        self._recorded_bytes_per_step: float | None = None  # of the last recording: the disk guard's estimate

    # -- Work --------------------------------------------------------------
    async def home(self, request: ScanRequest) -> None:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        self.scan_name, self.result_path, self.live = f"{stamp}-{request.profile_number}", None, None
        self._check_disk(request)  # before anything moves
        await self.home_axis()

    async def home_axis(self) -> None:
        """Home the rotary axis (a scan's first state; a calibration capture's first step too)."""
        await self._device("axis", self.axis.home)

    def recording_bytes(self, steps: int) -> int:
        """What one recording of ``steps`` steps (and the background) will take: 1.25 times the bytes per step
        of the last recording, or before the first, every camera's frame raw at 2 bytes a pixel (Y16; the
        PNGs are written with light compression, never much larger than raw)."""
        if not self.config.raw["scan"]["record_frames"]:
            return 0
        per_step = self._recorded_bytes_per_step * 1.25 if self._recorded_bytes_per_step else \
            sum(2 * c.size_px[0] * c.size_px[1] for c in self.calibration.cameras.values())
        return int((steps + 1) * per_step)

    def _check_disk(self, request: ScanRequest) -> None:
        path = self.config.family_for(request.profile_number)
        try:
            steps = len(load_family_profile(path).thetas_deg) if path is not None else 0
        except (ValueError, OSError):
            return  # the scan itself reports the bad profile
        try:
            check_free_space(self.data_dir, self.recording_bytes(steps), self.retention)
        except DiskTooFull as exc:
            raise ScanFailure("disk", str(exc)) from None

    async def scan(self, request: ScanRequest, progress: Callable[[float], Awaitable[None]]) -> ScanRecord:
        path = self.config.family_for(request.profile_number)
        if path is None:
            raise ScanFailure("profile", f"no tool family for profile number {request.profile_number}")
        try:
            family = load_family_profile(path)
        except (ValueError, OSError) as exc:
            raise ScanFailure("profile", str(exc)) from None
        sc = family.data["scan"]
        exposure_us = sc.get("exposure_us", self.config.raw["scan"]["exposure_us"])
        power = sc.get("laser_power_pct", self.config.raw["scan"]["laser_power_pct"])
        try:
            vision = vision_params(family.data.get("vision"), str(family.source))
        except ValueError as exc:
            raise ScanFailure("profile", str(exc)) from None
        folder = self.data_dir / "scans" / self.scan_name
        stamp = self.scan_name.split("-")[0]
        record = self.config.raw["scan"]["record_frames"]
        writer = ScanWriter(folder, self.calibration, tool_id=self.tool_id,
                            extra={"scanhead": {"family": str(family.source), "profile_number": request.profile_number,
                                                "started_utc": stamp}}) if record else None
        t0 = time.monotonic()
        missed = 0
        warnings: list[str] = []

        thetas = family.thetas_deg
        # A laser-off exposure first: the background the extraction subtracts.
        background = {c: f for c, f in (await self._watching_axis(
            self._exposure(exposure_us, power, laser=False))).items() if f is not None}
        if record:
            self._recording(writer.set_background, background)

        full_frames = self.config.raw["scan"]["record_full_frames"]
        previous: dict = {}  # camera -> the step before's line: the band its next frame is searched in first

        def extract(i: int, theta: float, frames: dict) -> tuple[list, dict]:
            # one thread, steps in order: the step before's lines are in when this one starts
            timing = {"extract": 0.0, "triangulate": 0.0}
            searches: dict = {}
            lines = step_lines(i, theta, frames, self.calibration, vision, background, timing, previous, searches)
            self.live = LiveStep(i, len(thetas), theta, frames, lines)
            previous.clear()
            previous.update({ln.camera: ln for ln in lines})
            if record:  # by default the band each line was found in (it gives the same line again); a full
                # disk here is the NC's disk fault when this step's result is taken
                self._recording(writer.add_step, theta, frames if full_frames else
                                {c: recorded_form(f, searches[c], vision, background.get(c)) for c, f in frames.items()})
            return lines, timing

        acc = CloudAccumulator(vision)
        pending = []
        with ThreadPoolExecutor(1, thread_name_prefix="extract") as pool:
            for i, theta in enumerate(thetas):
                measured = await self._device("axis", self.axis.move_to, float(theta))
                frames = await self._watching_axis(self._exposure(exposure_us, power, laser=True))
                got = {c: f for c, f in frames.items() if f is not None}
                if len(got) < len(frames):
                    missed += len(frames) - len(got)
                    warnings.append(f"step {i} (theta {measured:.3f} deg): no frame from "
                                    f"{', '.join(sorted(set(frames) - set(got)))}")
                pending.append(pool.submit(extract, i, measured, got))
                while pending and pending[0].done():  # keep memory to the frames still being extracted
                    acc.add(*pending.pop(0).result())
                await progress(100.0 * (i + 1) / len(thetas))
            for fut in pending:
                acc.add(*await asyncio.wrap_future(fut))
            # the last steps' lines came in after their progress was reported: the live view shows them now
            await progress(100.0)
        if record:
            self._recording(writer.close)
            self._recorded_bytes_per_step = folder_bytes(folder) / (len(thetas) + 1)
        for name, cam in self.cameras.items():  # GenICam: resends, incomplete, late and extra frames
            if hasattr(cam, "stats"):
                counts = cam.stats()
                log.info("camera %s: %s", name, ", ".join(f"{k} {v}" for k, v in counts.items()))
                if any(counts.get(k) for k in ("extra_frames", "late_frames", "incomplete", "lost_frame_ids")):
                    warnings.append(f"camera {name}: {counts}")
        if missed > len(thetas):  # more than half the frames of a two-camera head
            raise ScanFailure("camera", f"{missed} of {len(thetas) * len(self.cameras)} frames missing")
        cloud = await asyncio.to_thread(acc.cloud)  # stray rejection and fusion: ~1 s the NC link must not wait for
        rec = ScanRecord(folder, family, vision, cloud, len(thetas), missed, time.monotonic() - t0, warnings)
        self.last_record = rec
        log.info("scan done: %d steps, %d frames missed, %.1f s%s", rec.steps, missed, rec.seconds,
                 f", recorded in {folder}" if record else "")
        return rec

    async def analyse(self, request: ScanRequest, record: ScanRecord) -> dict:
        fam = record.family
        stem = self.data_dir / "results" / record.folder.name
        # plots and cloud beside the result, for the web pages (scanhead analyze --plots/--ply's code)
        outputs = {"plots_dir": stem.with_suffix(".plots"), "ply_path": stem.with_suffix(".ply")} \
            if self.write_plots else {}
        stem.parent.mkdir(parents=True, exist_ok=True)
        try:
            result = await asyncio.to_thread(self._analyse_folder, None, sections=fam.data["sections"]["z_mm"],
                                             **outputs,
                                             reference=fam.source, vision_params=record.vision, cloud=record.cloud,
                                             corner_response=self.config.corner_response_for(
                                                 fam.data["scan"]["step_deg"]))
        except ScanNotTrusted as exc:
            # Nothing reaches the NC; the service engineer finds the reasons beside the kept recording.
            self._write_result(record, {"format": "scanhead-refusal/1", "scan": str(record.folder),
                                        "reasons": exc.reasons, "cloud": record.cloud.stats,
                                        "warnings": record.warnings}, suffix=".refused")
            raise ScanFailure("untrusted", str(exc)) from exc
        except Exception as exc:
            raise ScanFailure("analysis", f"{type(exc).__name__}: {exc}") from exc
        result.setdefault("warnings", []).extend(record.warnings)
        if request.strategy:
            result["selected_strategy"] = request.strategy
        self._write_result(record, result)
        return result

    def _write_result(self, record: ScanRecord, doc: dict, suffix: str = "") -> None:
        out = self.data_dir / "results" / f"{record.folder.name}{suffix}.json"  # named after the scan, recorded or not
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(json_safe(doc), indent=1))
        os.replace(tmp, out)  # a full disk leaves a stray .tmp, never half a result
        self.result_path = out
        log.info("%s written: %s", "refusal" if suffix else "result", out)

    def _recording(self, write, *args):
        """A write of the recording; one that fails on a full disk is the NC's ``disk`` fault (frames written
        so far stay, the folder gets no scan.json), any other failure stays ``internal``."""
        try:
            return write(*args)
        except OSError as exc:
            free = shutil.disk_usage(self.data_dir).free
            if free < self.recording_bytes(1):  # not even one more step fits
                raise ScanFailure("disk", f"the data disk is full ({free / 1e6:.1f} MB free): {exc}") from exc
            raise

    async def make_safe(self) -> None:
        """Laser off, then the axis stopped; never raises (it runs on every failure)."""
        for what, fn in (("laser off", lambda: self.head.laser(False)), ("axis stop", self.axis.stop)):
            try:
                await asyncio.to_thread(fn)
            except Exception as exc:  # the next one must run anyway
                log.error("make safe: %s failed: %s", what, exc)

    # -- helpers ----------------------------------------------------------
    async def _watching_axis(self, work: Awaitable[Any]) -> Any:
        """``work``, ended by ScanFailure("axis") as soon as the axis latches a fault.

        The axis latches a drive fault on its CAN thread whenever it comes; between
        axis calls (exposing, waiting for frames, recording) nothing else would ask
        it before the next move, while the NC reads "scanning". Its ``fault`` is read
        every AXIS_WATCH_S."""
        task = asyncio.ensure_future(work)
        try:
            while not task.done():
                fault = self.axis.fault
                if fault is not None:
                    raise ScanFailure("axis", f"{type(fault).__name__}: {fault}")
                await asyncio.wait({task}, timeout=AXIS_WATCH_S)
            return task.result()
        finally:
            task.cancel()  # a no-op once done; else the exposure or grab is abandoned (make_safe follows)

    async def _device(self, code: str, fn, *args):
        try:
            return await asyncio.to_thread(fn, *args)
        except ScanFailure:
            raise
        except Exception as exc:
            if isinstance(exc, InterlockOpen):
                code = "interlock"
            raise ScanFailure(code, f"{type(exc).__name__}: {exc}") from exc

    async def _exposure(self, exposure_us: int, power_pct: float, laser: bool,
                        illuminate: bool = False) -> dict[str, np.ndarray | None]:
        """One exposure of every camera; ``illuminate``: the head's illumination lit (calibration frames)."""
        try:
            for cam in self.cameras.values():
                cam.arm()
        except CameraLost as exc:  # no frame will come: fault (laser off, axis stopped)
            raise ScanFailure("camera", str(exc)) from exc
        if laser:
            await self._device("head", self.head.expose, self.mask, exposure_us, power_pct)
        else:
            await self._device("head", self.head.fire, self.mask, exposure_us, False, 100.0, illuminate)
        frames: dict[str, np.ndarray | None] = {}
        for name, cam in self.cameras.items():
            try:
                frames[name] = await asyncio.to_thread(cam.grab, self.frame_timeout_s)
            except CameraLost as exc:  # no frame will come: fault (laser off, axis stopped)
                raise ScanFailure("camera", str(exc)) from exc
            except Exception as exc:  # a missed trigger costs one frame, not the scan
                log.warning("camera %s: %s", name, exc)
                frames[name] = None
        return frames
