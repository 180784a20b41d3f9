"""The calibration capture ``regrind-calib/1`` (``../shared/spec/formats.md``): read and write.

A capture is a folder with ``capture.json`` and single-channel PNG frames;
reading validates the whole document before any frame is decoded, and a
capture that breaks the contract is refused with one line naming the file,
the key and the problem (:class:`CaptureFormatError`).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from scanner.calibrate.target import Target, target_from_doc
from scanner.result_format import read_folder_json
from scanner.toml_schema import one_line, short_repr

__all__ = ["FORMAT", "CaptureFormatError", "AxisStep", "Capture", "open_capture", "CaptureWriter"]

FORMAT = "regrind-calib/1"
#: A frame is decoded whole: beyond any machine-vision sensor, 134 Mpx (as a scan's).
_MAX_FRAME_PX = 2 ** 27


class CaptureFormatError(ValueError):
    """A capture breaks the contract: ``file: key: problem``."""

    def __init__(self, file: str | Path, key: str, problem: str):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{file}: {one_line(key)}: {one_line(problem)}")


@dataclass(frozen=True)
class AxisStep:
    theta_deg: float
    frames: dict[str, str]        # camera -> path (ambient light, laser off)
    laser_frames: dict[str, str]  # camera -> path (laser on, ambient off)


@dataclass
class Capture:
    """An opened, validated capture; frames are decoded on demand."""

    folder: Path
    target: Target
    sizes_px: dict[str, tuple[int, int]]   # camera -> (width, height)
    free: list[dict[str, str]]             # per free view: camera -> path
    target_origin_z_mm: float
    steps: list[AxisStep]
    raw: dict = field(default_factory=dict)
    #: camera -> (K, dist) known from an earlier calibration (the project's key ``intrinsics``,
    #: ``capture-calibration --intrinsics-from``): held fixed, no free views needed for that camera
    known_intrinsics: dict = field(default_factory=dict)

    def read(self, rel: str, camera: str, key: str) -> np.ndarray:
        """A frame as 8 bit (a 16-bit value ``v`` means ``v / 257``), checked against the camera's size."""
        path = self.folder / rel
        try:
            data = np.fromfile(path, np.uint8)
        except OSError as exc:
            raise CaptureFormatError(path, key, f"frame unreadable ({exc.strerror})") from None
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise CaptureFormatError(path, key, "frame cannot be decoded as PNG")
        if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
            raise CaptureFormatError(path, key, "frame must be single-channel 8 or 16 bit PNG")
        w, h = self.sizes_px[camera]
        if img.shape != (h, w):
            raise CaptureFormatError(path, key, f"frame is {img.shape[1]}x{img.shape[0]}, camera {camera} is {w}x{h}")
        if img.dtype == np.uint16:
            img = np.clip(img.astype(np.float32) / 257.0 + 0.5, 0, 255).astype(np.uint8)
        return img


def _fail(file: Path):
    def fail(key: str, problem: str):
        raise CaptureFormatError(file, key, problem)
    return fail


def _frames(doc: Any, key: str, cameras: Mapping, folder: Path, file: Path) -> dict[str, str]:
    if not isinstance(doc, dict):
        raise CaptureFormatError(file, key, "must be an object camera -> path")
    out = {}
    for cam, rel in doc.items():
        if cam not in cameras:
            raise CaptureFormatError(file, f"{key}.{cam}", "names a camera not in 'cameras'")
        if not isinstance(rel, str) or not rel or "\x00" in rel:
            raise CaptureFormatError(file, f"{key}.{cam}", f"must be a non-empty path, got {short_repr(rel)}")
        if os.path.isabs(rel) or ".." in Path(rel).parts:
            raise CaptureFormatError(file, f"{key}.{cam}", f"frame path must be relative to the capture folder, "
                                                           f"got {rel!r}")
        if not (folder / rel).is_file():
            raise CaptureFormatError(file, f"{key}.{cam}", f"frame {rel!r} not found")
        out[cam] = rel
    return out


def _number(v: Any, key: str, file: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CaptureFormatError(file, key, f"must be a finite number, got {short_repr(v)}")
    return float(v)


def open_capture(folder: str | Path) -> Capture:
    """Open and validate a ``regrind-calib/1`` folder (or its ``capture.json``)."""
    folder, file, doc = read_folder_json(folder, "capture.json", CaptureFormatError, "a calibration capture")
    for k in ("format", "target", "cameras", "free", "axis"):
        if k not in doc:
            raise CaptureFormatError(file, k, "missing")
    if doc["format"] != FORMAT:
        raise CaptureFormatError(file, "format", f"must be {FORMAT!r}, got {short_repr(doc['format'])}")
    target = target_from_doc(doc["target"], _fail(file))
    cams = doc["cameras"]
    if not isinstance(cams, dict) or not cams:
        raise CaptureFormatError(file, "cameras", "must be an object with at least one camera")
    sizes = {}
    for name, c in cams.items():
        size = c.get("size") if isinstance(c, dict) else None
        if (not isinstance(size, list) or len(size) != 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)):
            raise CaptureFormatError(file, f"cameras.{name}.size", "must be [width, height], positive integers")
        if size[0] * size[1] > _MAX_FRAME_PX:
            raise CaptureFormatError(file, f"cameras.{name}.size", f"more than {_MAX_FRAME_PX} pixels")
        sizes[name] = (size[0], size[1])
    if not isinstance(doc["free"], list):
        raise CaptureFormatError(file, "free", "must be a list of views")
    free = []
    for i, view in enumerate(doc["free"]):
        if not isinstance(view, dict) or "frames" not in view:
            raise CaptureFormatError(file, f"free[{i}].frames", "missing")
        free.append(_frames(view["frames"], f"free[{i}].frames", sizes, folder, file))
    axis = doc["axis"]
    if not isinstance(axis, dict):
        raise CaptureFormatError(file, "axis", "must be an object")
    if "target_origin_z_mm" not in axis:
        raise CaptureFormatError(file, "axis.target_origin_z_mm", "missing")
    z0 = _number(axis["target_origin_z_mm"], "axis.target_origin_z_mm", file)
    if not isinstance(axis.get("steps"), list) or not axis["steps"]:
        raise CaptureFormatError(file, "axis.steps", "must be a non-empty list")
    steps = []
    for i, st in enumerate(axis["steps"]):
        key = f"axis.steps[{i}]"
        if not isinstance(st, dict):
            raise CaptureFormatError(file, key, "must be an object")
        if "theta_deg" not in st:
            raise CaptureFormatError(file, f"{key}.theta_deg", "missing")
        theta = _number(st["theta_deg"], f"{key}.theta_deg", file)
        frames = _frames(st.get("frames", {}), f"{key}.frames", sizes, folder, file)
        laser = _frames(st.get("laser_frames", {}), f"{key}.laser_frames", sizes, folder, file)
        steps.append(AxisStep(theta, frames, laser))
    known = _known_intrinsics(doc.get("intrinsics"), sizes, file)
    return Capture(folder, target, sizes, free, z0, steps, doc, known)


def _known_intrinsics(doc: Any, sizes: Mapping[str, tuple[int, int]], file: Path) -> dict:
    """``intrinsics`` (the project's own key): ``{"from": str, "cameras": {name: {"K": .., "dist": ..}}}``."""
    from scanner.calibration import Camera, CalibrationError

    if doc is None:
        return {}
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict):
        raise CaptureFormatError(file, "intrinsics.cameras", "must be an object camera -> {K, dist}")
    out = {}
    for name, c in doc["cameras"].items():
        if name not in sizes:
            raise CaptureFormatError(file, f"intrinsics.cameras.{name}", "names a camera not in 'cameras'")
        if not isinstance(c, dict):
            raise CaptureFormatError(file, f"intrinsics.cameras.{name}", "must be an object {K, dist}")
        try:  # the scan's own checks of K and dist (the pose is not part of it)
            cam = Camera.from_dict(name, {"size": list(sizes[name]), "K": c.get("K"), "dist": c.get("dist"),
                                          "R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]},
                                   key=f"intrinsics.cameras.{name}")
        except CalibrationError as exc:
            raise CaptureFormatError(file, exc.key, exc.problem) from None
        out[name] = (cam.K, cam.dist)
    return out


class CaptureWriter:
    """Write a capture frame by frame; ``capture.json`` appears (atomically) on :meth:`close`."""

    def __init__(self, folder: str | Path, target_doc: dict, sizes_px: Mapping[str, tuple[int, int]],
                 target_origin_z_mm: float, intrinsics: dict | None = None):
        """``intrinsics``: the project's ``intrinsics`` key (known ``K``/``dist`` per camera and where from)."""
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise FileExistsError(f"{self.folder}: the capture folder must not exist or be empty")
        for cam in sizes_px:
            (self.folder / cam).mkdir(parents=True, exist_ok=True)
        self.doc = {"format": FORMAT, "target": dict(target_doc),
                    "cameras": {c: {"size": list(s)} for c, s in sizes_px.items()},
                    "free": [], "axis": {"target_origin_z_mm": float(target_origin_z_mm), "steps": []}}
        if intrinsics is not None:
            self.doc["intrinsics"] = intrinsics

    def _write(self, kind: str, index: int, frames: Mapping[str, np.ndarray | None]) -> dict[str, str]:
        out = {}
        for cam, img in frames.items():
            if img is None:  # a missed frame is simply not listed
                continue
            rel = f"{cam}/{kind}_{index:03d}.png"
            if not cv2.imwrite(str(self.folder / rel), img):
                raise OSError(f"{self.folder / rel}: could not write the frame")
            out[cam] = rel
        return out

    def add_free(self, frames: Mapping[str, np.ndarray | None]) -> None:
        i = len(self.doc["free"])
        self.doc["free"].append({"frames": self._write("free", i, frames)})

    def add_step(self, theta_deg: float, frames: Mapping[str, np.ndarray | None],
                 laser_frames: Mapping[str, np.ndarray | None]) -> None:
        i = len(self.doc["axis"]["steps"])
        self.doc["axis"]["steps"].append({"theta_deg": float(theta_deg), "frames": self._write("axis", i, frames),
                                          "laser_frames": self._write("laser", i, laser_frames)})

    def close(self) -> Path:
        tmp = self.folder / "capture.json.tmp"
        tmp.write_text(json.dumps(self.doc, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, self.folder / "capture.json")
        return self.folder
