"""Helix of one tooth from its recovered edge angles along z (least squares)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ["edge_rate", "helix_deg", "helix_fit", "unwrap_to"]


def unwrap_to(phi_rad: np.ndarray, reference_rad: np.ndarray) -> np.ndarray:
    """Each angle moved by whole turns to lie within half a turn of its reference."""
    return reference_rad + (np.asarray(phi_rad) - reference_rad + np.pi) % (2 * np.pi) - np.pi


def edge_rate(z_mm: np.ndarray, phi_rad: np.ndarray) -> tuple[float, float, np.ndarray] | None:
    """Least-squares line ``phi = phi_mean + rate (z - z_mean)`` of an unwrapped edge angle.

    Heights whose edge lies off the line by more than four robust deviations
    (a chip, a shadow) are left out so one bad edge does not tilt the helix.
    Returns (rate rad/mm, standard error of the rate, mask of the heights
    used), None for fewer than two distinct heights.
    """
    z, phi = np.asarray(z_mm, float), np.asarray(phi_rad, float)
    ok = np.isfinite(z) & np.isfinite(phi)
    if ok.sum() < 2 or np.ptp(z[ok]) <= 0:
        return None
    keep = ok.copy()
    for _ in range(3):
        A = np.column_stack([np.ones(keep.sum()), z[keep] - z[keep].mean()])
        coef, *_ = np.linalg.lstsq(A, phi[keep], rcond=None)
        res = np.where(ok, phi - coef[0] - coef[1] * (z - z[keep].mean()), np.inf)
        mad = 1.4826 * np.median(np.abs(res[keep]))
        new = ok & (np.abs(res) <= max(4.0 * mad, 1e-5))
        if new.sum() < max(2, ok.sum() // 2) or np.ptp(z[new]) <= 0 or (new == keep).all():
            break
        keep = new
    zk, pk = z[keep], phi[keep]
    A = np.column_stack([np.ones(len(zk)), zk - zk.mean()])
    coef, *_ = np.linalg.lstsq(A, pk, rcond=None)
    if len(zk) > 2:
        r = pk - A @ coef
        se = math.sqrt(r @ r / (len(zk) - 2) / np.sum((zk - zk.mean()) ** 2))
    else:
        se = float("nan")
    return float(coef[1]), se, keep


def helix_fit(z_mm: np.ndarray, phi_rad: np.ndarray, edge_distance_mm: np.ndarray
              ) -> tuple[float, float, float, float] | None:
    """``tan(lambda) = R dphi/dz`` (``geometry.md``), ``R`` the mean edge distance of the heights used:
    (helix deg, rate rad/mm, the rate's standard error, R mm).

    ``phi_rad`` must already be unwrapped (continuous in z). None when fewer
    than two distinct heights are given.
    """
    line = edge_rate(z_mm, phi_rad)
    if line is None:
        return None
    rate, se, keep = line
    R = float(np.mean(np.asarray(edge_distance_mm, float)[keep]))
    return math.degrees(math.atan(R * rate)), rate, se, R


def helix_deg(z_mm: np.ndarray, phi_rad: np.ndarray, edge_distance_mm: np.ndarray) -> float | None:
    """The helix of :func:`helix_fit` alone."""
    fit = helix_fit(z_mm, phi_rad, edge_distance_mm)
    return None if fit is None else fit[0]
