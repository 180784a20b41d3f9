"""A recovered calibration against the true one, judged through the pixels.

At a narrow field ``K``, ``R`` and ``t`` are not unique to about 0.5 px and
10 um: a principal-point error trades against the pose while every ray through
the working volume stays put. So true points are imaged with the *true*
cameras and measured with the *recovered* calibration:

- ``sheet_um``: points of the true laser sheet over the field every camera
  sees, each camera's pixel triangulated as the product does (its ray met
  with the recovered plane): the error a measurement inherits;
- ``axis_um`` / ``axis_deg``: points of the true axis, triangulated from two
  cameras' pixels with the recovered cameras, against the recovered axis;
- ``plane_um`` / ``plane_deg``: points of the true sheet triangulated the
  same way, against the recovered plane.

Both calibrations must be in the contract's frame (``truth.json`` of a twin
capture holds the true one there).
"""
from __future__ import annotations

import numpy as np

from scanner.calibration import HeadCalibration

__all__ = ["compare_calibrations"]


def _sheet_grid(calib: HeadCalibration, z_mm: tuple[float, float], across_mm: tuple[float, float], n: int = 25):
    """Points of ``calib``'s laser plane: ``z`` over ``z_mm``, the in-plane direction across ``z`` over ``across_mm``."""
    nrm, d = calib.laser.normal, calib.laser.d_mm
    ez = np.array([0.0, 0.0, 1.0])
    along = ez - nrm * (nrm @ ez)
    along /= np.linalg.norm(along)
    across = np.cross(nrm, along)
    a, b = np.meshgrid(np.linspace(*across_mm, n), np.linspace(*z_mm, n))
    return d * nrm + a.reshape(-1, 1) * across + b.reshape(-1, 1) * along


def _seen(calib: HeadCalibration, X: np.ndarray) -> np.ndarray:
    ok = np.ones(len(X), bool)
    for cam in calib.cameras.values():
        uv = cam.project(X)
        w, h = cam.size_px
        ok &= (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    return ok


def _triangulate(rec: HeadCalibration, pixels: dict[str, np.ndarray]) -> np.ndarray:
    """Least-squares meeting point of every camera's recovered ray through its pixel (N, 3)."""
    A = np.zeros((len(next(iter(pixels.values()))), 3, 3))
    b = np.zeros((A.shape[0], 3))
    for name, uv in pixels.items():
        cam = rec.cameras[name]
        d = cam.rays(uv)
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A += P
        b += np.einsum("nij,j->ni", P, cam.centre_mm)
    return np.linalg.solve(A, b[:, :, None])[:, :, 0]


def compare_calibrations(rec: HeadCalibration, true: HeadCalibration, z_mm: tuple[float, float],
                         across_mm: tuple[float, float] = (-2.0, 12.0)) -> dict:
    """The recovered calibration's errors through the pixels (um, deg), over ``z_mm`` and ``across_mm``."""
    X = _sheet_grid(true, z_mm, across_mm)
    X = X[_seen(true, X)]
    out: dict = {"points": int(len(X))}
    pix = {name: cam.project(X) for name, cam in true.cameras.items()}
    per_cam = []
    for name, uv in pix.items():
        cam = rec.cameras[name]
        got = rec.laser.intersect(cam.centre_mm, cam.rays(uv))
        per_cam.append(np.linalg.norm(got - X, axis=1).max())
    out["sheet_um"] = 1000 * float(max(per_cam))
    if len(pix) >= 2:
        tri = _triangulate(rec, pix)
        dist = tri @ rec.laser.normal - rec.laser.d_mm
        out["plane_um"] = 1000 * float(np.abs(dist).max())
        c = tri.mean(axis=0)
        n = np.linalg.svd(tri - c)[2][-1]
        out["plane_deg"] = float(np.degrees(np.arccos(min(1.0, abs(n @ rec.laser.normal)))))
        z = np.linspace(*z_mm, 25)
        A = np.column_stack([np.zeros((25, 2)), z])
        A = A[_seen(true, A)]
        tri = _triangulate(rec, {name: cam.project(A) for name, cam in true.cameras.items()})
        out["axis_um"] = 1000 * float(np.hypot(tri[:, 0], tri[:, 1]).max())
        c = tri.mean(axis=0)
        u = np.linalg.svd(tri - c)[2][0]
        out["axis_deg"] = float(np.degrees(np.arccos(min(1.0, abs(u[2])))))
    return out
