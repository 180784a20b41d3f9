"""Pixels on the laser line to 3-D points in the tool frame.

:func:`triangulate_line` is the full calibrated model: OpenCV undistortion
(``Camera.rays``), the camera ray meets the calibrated laser plane, and the
machine-frame point turns into the tool frame by the axis reading,
``p_tool = Rz(theta) . p_m`` (``docs/frames.md``).

:func:`triangulate_eq1` is the reference paper's eq. (1), kept for
comparison and as a check of the full model: it is exact for the geometry it
assumes (see its docstring), where both agree to rounding.
"""
from __future__ import annotations

import numpy as np

from scanner.calibration import Camera, LaserPlane
from scanner.vision.params import VisionError

__all__ = ["rz", "triangulate_line", "triangulate_eq1"]


def rz(theta_deg: float) -> np.ndarray:
    """Rotation about +z by ``theta_deg`` (right-handed)."""
    t = np.radians(theta_deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _check_calibration(camera: Camera, laser: LaserPlane) -> None:
    for name, arr in (("K", camera.K), ("dist", camera.dist), ("R", camera.R), ("t", camera.t)):
        if not np.all(np.isfinite(np.asarray(arr, float))):
            raise VisionError(f"camera {camera.name}: calibration {name} is not finite")
    n = np.asarray(laser.normal, float)
    if not (np.all(np.isfinite(n)) and np.isfinite(laser.d_mm)) or abs(np.linalg.norm(n) - 1) > 1e-6:
        raise VisionError("laser plane: normal and d must be finite with |normal| = 1")


def triangulate_line(uv_px: np.ndarray, camera: Camera, laser: LaserPlane, theta_deg: float) -> np.ndarray:
    """Tool-frame points (N, 3) in mm of line centres ``uv_px`` (N, 2) seen by ``camera``.

    A ray (nearly) parallel to the laser plane or meeting it behind the camera
    gives a NaN row: there is no point, and the caller drops it.
    """
    _check_calibration(camera, laser)
    if not np.isfinite(theta_deg):
        raise VisionError(f"axis angle must be finite, got {theta_deg}")
    uv = np.asarray(uv_px, np.float64).reshape(-1, 2)
    if len(uv) == 0:
        return np.zeros((0, 3))
    origin = camera.centre_mm
    dirs = camera.rays(uv)
    p_m = laser.intersect(origin, dirs)
    behind = np.einsum("ij,ij->i", p_m - origin, dirs) <= 0
    p_m[behind] = np.nan
    return p_m @ rz(theta_deg).T


def triangulate_eq1(uv_px: np.ndarray, theta_deg: float, f_px: float, u0_px: float, v0_px: float,
                    alpha_deg: float, d_mm: float, r_mm: float = 0.0, h_mm: float = 0.0) -> np.ndarray:
    """The reference paper's eq. (1): tool-frame points (N, 3) from pixels (N, 2).

    The geometry it assumes: a distortion-free pinhole with square pixels
    (focal length ``f_px``, principal point ``(u0, v0)``); the laser sheet is
    the plane y = 0 through the rotary axis; the optical axis is horizontal
    (z = ``h_mm``), makes the angle ``alpha`` with the laser beam and sees the
    point ``(r_mm, 0, h_mm)`` of the sheet at distance ``d_mm`` from the optical
    centre; image rows (``v``) run along +z. In the frame of geometry.md (x
    towards the projector) the camera sits at
    ``(r + d cos(alpha), d sin(alpha), h)`` and eq. (1) reads::

        beta = arctan((u - u0) / f)                  # ray angle from the optical axis
        rho  = r + d sin(beta) / sin(alpha + beta)    # sine rule in the sheet
        x, y = rho cos(theta), rho sin(theta)
        z    = (v - v0) / f * (d - (rho - r) cos(alpha)) + h   # depth along the axis

    The printed equation writes ``beta = arctg(f / (u - u0))``, ``sin(alpha -
    beta)`` and ``+ rho cos(alpha)``: the same relations with beta measured
    from the sensor plane and x along the beam; as printed with r != 0 it does
    not return r at the central pixel, which the text says it must.
    """
    uv = np.asarray(uv_px, np.float64).reshape(-1, 2)
    a = np.radians(alpha_deg)
    beta = np.arctan((uv[:, 0] - u0_px) / f_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = r_mm + d_mm * np.sin(beta) / np.sin(a + beta)
    z = (uv[:, 1] - v0_px) / f_px * (d_mm - (rho - r_mm) * np.cos(a)) + h_mm
    t = np.radians(theta_deg)
    return np.column_stack([rho * np.cos(t), rho * np.sin(t), z])
