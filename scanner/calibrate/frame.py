"""The machine frame a calibration is written in (``../shared/spec/formats.md``, regrind-calib/1).

``z`` is the rotary axis and its origin is fixed by the capture; what is left
is the turn about ``z``: ``x`` perpendicular to ``z`` and parallel to the
laser plane (so the plane has ``n_x = 0`` exactly), its sign such that the
cameras' optical centres have ``x > 0``; then the plane's sign gives
``n_y > 0``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from scanner.calibration import HeadCalibration, LaserPlane

__all__ = ["FrameError", "rz_deg", "contract_frame"]


class FrameError(ValueError):
    """The calibration cannot be put in the contract's frame (one line saying why)."""


def rz_deg(angle_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def contract_frame(calib: HeadCalibration) -> tuple[HeadCalibration, float]:
    """``calib`` re-expressed in the contract's frame, and the turn ``beta_deg`` that took it there.

    Points map as ``X' = Rz(beta) X``; a tool frame turns with it, so polar
    angles measured in the new frame are ``beta`` larger.
    """
    n = calib.laser.normal
    if np.hypot(n[0], n[1]) < 0.5:
        raise FrameError(f"the laser plane's normal {np.round(n, 3).tolist()} is within 30 deg of the axis: "
                         "not a sheet along the axis")
    beta = float(np.degrees(np.arctan2(n[0], n[1])))
    Q = rz_deg(beta)
    xs = [float((Q @ c.centre_mm)[0]) for c in calib.cameras.values()]
    if max(xs) < 0:  # the cameras on the other side: x turned half a turn
        beta = beta + 180.0 if beta <= 0 else beta - 180.0
        Q = rz_deg(beta)
        xs = [-x for x in xs]
    if min(xs) <= 0:
        raise FrameError("the cameras lie on both sides of the axis across the laser plane: the sign of x "
                         "cannot be chosen so that every optical centre has x > 0")
    normal, d = Q @ n, calib.laser.d_mm
    normal[0] = 0.0
    scale = 1.0 / np.linalg.norm(normal)
    normal, d = normal * scale, d * scale
    if normal[1] < 0:
        normal, d = -normal, -d
    cams = {name: dataclasses.replace(c, R=c.R @ Q.T) for name, c in calib.cameras.items()}
    return HeadCalibration(cams, LaserPlane(normal, float(d))), beta
