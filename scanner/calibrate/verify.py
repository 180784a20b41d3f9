"""``scanhead verify``: a scan of a calibrated cylinder (a gauge pin) checks the head's calibration.

The reference paper checks its head on a calibrated cylinder; so does this.
The scan's fused cloud (tool frame) is cut into slabs along ``z``; in each a
circle is fitted (geometric least squares, from the algebraic fit):

- ``diameter_error_um``: mean fitted diameter minus the pin's certified one;
- ``roundness_um``: the largest peak-to-valley radial deviation of a slab's
  points from its circle, of the median deviation per 10-degree sector
  (single points' noise is not form); the median over slabs beside it;
- ``taper_um``: the change of the fitted diameter along the measured length
  (slope times length): a tilt of the calibrated axis against the true one,
  or of the laser plane about ``x``, makes a cylinder look conical;
- ``straightness_um``: the largest distance of the slabs' centres from their
  best line.

Each is checked against its tolerance; the verdict passes when all do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tolerances", "VerifyError", "verify_cylinder"]


class VerifyError(ValueError):
    """The scan does not show a cylinder to verify on (one line)."""


@dataclass(frozen=True)
class Tolerances:
    diameter_um: float = 5.0
    roundness_um: float = 5.0
    taper_um: float = 5.0
    straightness_um: float = 5.0


def _circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares circle: Kasa's algebraic fit, then Gauss-Newton on the radial distances."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy ** 2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    centre = np.array([cx, cy])
    r = np.sqrt(c + cx * cx + cy * cy)
    for _ in range(10):
        d = xy - centre
        rho = np.linalg.norm(d, axis=1)
        J = np.column_stack([-d / rho[:, None], -np.ones(len(xy))])
        step = np.linalg.lstsq(J, -(rho - r), rcond=None)[0]
        centre, r = centre + step[:2], r + step[2]
        if np.abs(step).max() < 1e-9:
            break
    return centre, float(r)


def verify_cylinder(points_mm: np.ndarray, diameter_mm: float, tolerances: Tolerances = Tolerances(),
                    slabs: int = 10, min_points: int = 200) -> dict:
    """The check of a gauge pin's points (M, 3), tool frame, of certified ``diameter_mm``."""
    if len(points_mm) < slabs * min_points:
        raise VerifyError(f"{len(points_mm)} points: at least {slabs * min_points} needed for {slabs} slabs")
    z = points_mm[:, 2]
    z0, z1 = np.quantile(z, [0.05, 0.95])  # away from the pin's ends
    edges = np.linspace(z0, z1, slabs + 1)
    zc, centres, radii, pv = [], [], [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = points_mm[(z >= a) & (z < b)]
        if len(sel) < min_points:
            continue
        c, r = _circle(sel[:, :2])
        d = sel[:, :2] - c
        dev = np.linalg.norm(d, axis=1) - r
        zc.append(0.5 * (a + b))
        centres.append(c)
        radii.append(r)
        # the form, not a point's noise: the median deviation per 10-degree sector, peak to valley
        sector = (np.degrees(np.arctan2(d[:, 1], d[:, 0])) // 10).astype(int)
        medians = [np.median(dev[sector == k]) for k in np.unique(sector) if np.sum(sector == k) >= 5]
        pv.append(float(max(medians) - min(medians)))
    if len(zc) < 3:
        raise VerifyError(f"only {len(zc)} slabs with {min_points} points: not a cylinder scan")
    zc, centres, radii = np.array(zc), np.array(centres), np.array(radii)
    slope = float(np.polyfit(zc, 2 * radii, 1)[0])
    length = float(zc[-1] - zc[0])
    fit = np.column_stack([np.polyval(np.polyfit(zc, centres[:, k], 1), zc) for k in range(2)])
    straight = float(np.linalg.norm(centres - fit, axis=1).max())
    diameter = float(2 * radii.mean())
    values = {
        "diameter_mm": diameter,
        "diameter_error_um": 1000 * (diameter - diameter_mm),
        "roundness_um": 1000 * max(pv),
        "roundness_median_um": 1000 * float(np.median(pv)),
        "taper_um": 1000 * slope * length,
        "straightness_um": 1000 * straight,
        "length_mm": length,
        "slabs": int(len(zc)),
    }
    checks = {  # plain bools: the report is JSON
        "diameter": bool(abs(values["diameter_error_um"]) <= tolerances.diameter_um),
        "roundness": bool(values["roundness_um"] <= tolerances.roundness_um),
        "taper": bool(abs(values["taper_um"]) <= tolerances.taper_um),
        "straightness": bool(values["straightness_um"] <= tolerances.straightness_um),
    }
    return {**values, "tolerances_um": vars(tolerances), "pass": {**checks, "all": all(checks.values())}}
