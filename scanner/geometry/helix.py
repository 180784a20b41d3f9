"""Helix of one tooth from its recovered edge angles along z (least squares)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["helix_deg", "unwrap_to"]


def unwrap_to(phi_rad: np.ndarray, reference_rad: np.ndarray) -> np.ndarray:
    """Each angle moved by whole turns to lie within half a turn of its reference."""
    return reference_rad + (np.asarray(phi_rad) - reference_rad + np.pi) % (2 * np.pi) - np.pi


def helix_deg(z_mm: np.ndarray, phi_rad: np.ndarray, edge_distance_mm: np.ndarray) -> tuple[float | None, float | None]:
    """``tan(lambda) = R dphi/dz``: slope of the edge angle over z by least squares.

    ``phi_rad`` must already be unwrapped (continuous in z). ``R`` is the
    mean edge distance; heights whose edge lies off the line by more than
    four robust deviations are left out. Returns (helix_deg, standard error deg), None when
    fewer than two distinct heights are given.
    """
    z, phi, r = (np.asarray(a, float) for a in (z_mm, phi_rad, edge_distance_mm))
    ok = np.isfinite(z) & np.isfinite(phi) & np.isfinite(r)
    z, phi, r = z[ok], phi[ok], r[ok]
    if len(z) < 2 or np.ptp(z) <= 0:
        return None, None
    A = np.column_stack([np.ones(len(z)), z - z.mean()])
    keep = np.ones(len(z), bool)
    for _ in range(3):  # one bad edge (a chip, a shadow) must not tilt the helix: refit without it
        coef, *_ = np.linalg.lstsq(A[keep], phi[keep], rcond=None)
        res = phi - A @ coef
        mad = 1.4826 * np.median(np.abs(res[keep]))
        new = np.abs(res) <= max(4.0 * mad, 1e-5)
        if new.sum() < max(2, len(z) // 2) or np.ptp(z[new]) <= 0 or (new == keep).all():
            break
        keep = new
    coef, *_ = np.linalg.lstsq(A[keep], phi[keep], rcond=None)
    z, phi, A = z[keep], phi[keep], A[keep]
    rate = coef[1]
    R = float(r.mean())
    lam = math.degrees(math.atan(R * rate))
    if len(z) > 2:
        res = phi - A @ coef
        se_rate = math.sqrt(res @ res / (len(z) - 2) / np.sum((z - z.mean()) ** 2))
        se = math.degrees(R * se_rate / (1 + (R * rate) ** 2))
    else:
        se = None
    return lam, se
