"""Head calibration: cameras and laser plane, in the terms of the file contract.

Conventions (``docs/frames.md``): machine frame ``z`` along the
rotary axis, laser projector at ``+x``; camera pose ``X_c = R @ X_m + t``
(OpenCV); intrinsics ``K`` and distortion ``[k1, k2, p1, p2, k3]`` exactly as
OpenCV's pinhole model; pixel ``(u, v)`` = (column, row), centre of the
top-left pixel at ``(0, 0)``. Lengths in millimetres.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import cv2
import numpy as np

__all__ = ["CalibrationError", "CalibrationFileError", "Camera", "LaserPlane", "HeadCalibration", "load_calibration",
           "CALIBRATION_FORMAT"]

_ORTHO_TOL = 1e-6
_UNIT_TOL = 1e-6
#: A frame is decoded (and a crop placed) whole: beyond any machine-vision sensor, 134 Mpx.
MAX_FRAME_PX = 2 ** 27


class CalibrationError(ValueError):
    """Calibration data is malformed; the message names the key and the problem."""

    def __init__(self, key: str, problem: str):
        self.key, self.problem = key, problem
        super().__init__(f"{key}: {problem}")


def _array(value: Any, shape: tuple[int, ...], key: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(key, f"must be numbers of shape {list(shape)}") from None
    if arr.shape != shape:
        raise CalibrationError(key, f"must have shape {list(shape)}, got {list(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(key, "must be finite numbers")
    return arr


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: OpenCV intrinsics, distortion and machine-to-camera pose."""

    name: str
    size_px: tuple[int, int]  # (width, height)
    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,) k1 k2 p1 p2 k3
    R: np.ndarray  # (3, 3) machine -> camera rotation
    t: np.ndarray  # (3,) mm, machine -> camera translation

    @classmethod
    def from_dict(cls, name: str, d: Mapping[str, Any], key: str | None = None) -> "Camera":
        """Build from a ``cameras.<name>`` object of ``scan.json``; validates everything."""
        key = key or f"cameras.{name}"
        if not isinstance(d, Mapping):
            raise CalibrationError(key, "must be an object")
        for k in ("size", "K", "dist", "R", "t"):
            if k not in d:
                raise CalibrationError(f"{key}.{k}", "missing")
        size = d["size"]
        if (not isinstance(size, (list, tuple)) or len(size) != 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)):
            raise CalibrationError(f"{key}.size", "must be [width, height], positive integers")
        if size[0] * size[1] > MAX_FRAME_PX:
            raise CalibrationError(f"{key}.size", f"{size[0]}x{size[1]} is more than {MAX_FRAME_PX} pixels")
        K = _array(d["K"], (3, 3), f"{key}.K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or np.any(K[2, :2] != 0) or K[1, 0] != 0:
            raise CalibrationError(f"{key}.K", "must be [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0")
        dist = _array(d["dist"], (5,), f"{key}.dist")
        R = _array(d["R"], (3, 3), f"{key}.R")
        if np.abs(R @ R.T - np.eye(3)).max() > _ORTHO_TOL:
            raise CalibrationError(f"{key}.R", "must be a rotation matrix (orthonormal, det +1)")
        if np.linalg.det(R) < 0:
            raise CalibrationError(f"{key}.R", "must be a rotation, not a reflection (det -1; a rotation has det +1)")
        t = _array(d["t"], (3,), f"{key}.t")
        return cls(name, (size[0], size[1]), K, dist, R, t)

    def to_dict(self) -> dict:
        return {"size": list(self.size_px), "K": self.K.tolist(), "dist": self.dist.tolist(),
                "R": self.R.tolist(), "t": self.t.tolist()}

    @property
    def centre_mm(self) -> np.ndarray:
        """Projection centre in the machine frame."""
        return -self.R.T @ self.t

    def project(self, points_mm: np.ndarray) -> np.ndarray:
        """Machine-frame points (N, 3) to distorted pixels (N, 2) with ``cv2.projectPoints``."""
        pts = np.ascontiguousarray(np.asarray(points_mm, dtype=np.float64).reshape(-1, 1, 3))
        if len(pts) == 0:
            return np.zeros((0, 2))
        rvec, _ = cv2.Rodrigues(self.R)
        uv, _ = cv2.projectPoints(pts, rvec, self.t.astype(np.float64), self.K, self.dist)
        return uv.reshape(-1, 2)

    def rays(self, uv_px: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) in the machine frame through distorted pixels (N, 2).

        Undistortion is OpenCV's (``cv2.undistortPoints``), so ``project`` and
        ``rays`` are inverse to each other to OpenCV's iteration accuracy.
        """
        uv = np.ascontiguousarray(np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2))
        if len(uv) == 0:
            return np.zeros((0, 3))
        xy = cv2.undistortPoints(uv, self.K, self.dist, None, None, None,
                                     (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
        xy = xy.reshape(-1, 2)
        d_cam = np.column_stack([xy, np.ones(len(xy))])
        d = d_cam @ self.R  # R.T @ d_cam for each row
        return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class LaserPlane:
    """The laser sheet's centre plane ``normal . X = d_mm`` in the machine frame."""

    normal: np.ndarray  # (3,) unit
    d_mm: float

    @classmethod
    def from_list(cls, plane: Any, key: str = "laser.plane") -> "LaserPlane":
        arr = _array(plane, (4,), key)
        n = arr[:3]
        if abs(np.linalg.norm(n) - 1.0) > _UNIT_TOL:
            raise CalibrationError(key, f"normal must be a unit vector, |n| = {np.linalg.norm(n):.9g}")
        return cls(n, float(arr[3]))

    def to_list(self) -> list[float]:
        return [*map(float, self.normal), float(self.d_mm)]

    def intersect(self, origin_mm: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Points (N, 3) where rays ``origin + s * direction`` meet the plane (NaN if parallel)."""
        denom = directions @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (self.d_mm - origin_mm @ self.normal) / denom
        s = np.where(np.abs(denom) > 1e-12, s, np.nan)
        return origin_mm + s[:, None] * directions


@dataclass(frozen=True)
class HeadCalibration:
    """Everything the analysis knows about the head: cameras and laser plane."""

    cameras: dict[str, Camera]
    laser: LaserPlane

    @classmethod
    def from_dict(cls, laser: Any, cameras: Any) -> "HeadCalibration":
        """From the ``laser`` and ``cameras`` objects of ``scan.json``."""
        if not isinstance(laser, Mapping) or "plane" not in laser:
            raise CalibrationError("laser.plane", "missing")
        if not isinstance(cameras, Mapping) or not cameras:
            raise CalibrationError("cameras", "must be an object with at least one camera")
        cams = {name: Camera.from_dict(name, c) for name, c in cameras.items()}
        return cls(cams, LaserPlane.from_list(laser["plane"]))

    def to_dict(self) -> dict:
        return {"laser": {"plane": self.laser.to_list()},
                "cameras": {n: c.to_dict() for n, c in self.cameras.items()}}


#: The head calibration file ``scanhead calibrate`` writes (``../shared/spec/formats.md``).
CALIBRATION_FORMAT = "regrind-calibration/1"


class CalibrationFileError(CalibrationError):
    """A ``regrind-calibration/1`` file breaks the contract: ``file: key: problem``."""

    def __init__(self, file, key: str, problem: str):
        from scanner.toml_schema import one_line

        self.file = str(file)
        ValueError.__init__(self, f"{file}: {one_line(key)}: {one_line(problem)}")
        self.key, self.problem = key, problem


def load_calibration(path) -> HeadCalibration:
    """The cameras and laser plane of a ``regrind-calibration/1`` file (its residuals are the fit's record)."""
    from pathlib import Path

    from scanner.result_format import read_json
    from scanner.toml_schema import short_repr

    path = Path(path)
    doc = read_json(path, CalibrationFileError)
    if not isinstance(doc, dict):
        raise CalibrationFileError(path, "<top>", "must be a JSON object")
    for k in ("format", "laser", "cameras"):
        if k not in doc:
            raise CalibrationFileError(path, k, "missing")
    if doc["format"] != CALIBRATION_FORMAT:
        raise CalibrationFileError(path, "format", f"must be {CALIBRATION_FORMAT!r}, got {short_repr(doc['format'])}")
    try:
        return HeadCalibration.from_dict(doc["laser"], doc["cameras"])
    except CalibrationError as exc:
        raise CalibrationFileError(path, exc.key, exc.problem) from None
