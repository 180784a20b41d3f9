"""Stray light out of the cloud: points no neighbouring laser line confirms, and points beyond the envelope.

Shiny carbide throws the laser back onto flutes and holder: dim streaks and
glints at random places in a frame, which the line extractor cannot tell from
the line by their profile. Their geometry tells them apart:

- **Continuity across steps.** A surface point P lit at step k lies, in the
  tool frame, within about ``rho * dtheta`` of the lines the same camera sees
  at the neighbouring axis positions (the sheet sweeps the surface by that
  much per step; the factor ``tol_steps`` leaves room for faces the sheet
  meets at a slant; ``rho`` is capped at twice the scan's median radius, since
  no tool surface lies far beyond that). Stray light is somewhere else in
  every frame. A point is
  kept when the same camera's lines at both neighbouring steps confirm it, or
  one of them does and the other camera's line at the same step does too
  (a face that comes into view, a missed frame). A neighbour whose frame is
  missing does not count against a point.
- **The envelope.** What survives must lie inside the tool's rotating
  envelope, measured on the confirmed points themselves: the radius below
  which nearly all of them lie (a high percentile; the lands and edges are a
  large share of any tool's points, stray light that slipped through a small
  one). Points beyond it by more than the margin are stray light that happened
  to line up (two streaks crossing in consecutive frames).

Pure function over the lines; units in the names (mm, deg).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scanner.cloud import LaserLine

__all__ = ["StrayCounts", "StrayParams", "reject_stray"]


@dataclass(frozen=True)
class StrayParams:
    enabled: bool = True            # False: every point is kept (benchmarks compare with and without)
    tol_steps: float = 2.5          # confirming distance, in units of rho x (the neighbour's angular distance)
    min_tol_mm: float = 0.1         # ... but never below this (line noise, near the axis)
    cap_of_median: float = 2.0      # ... and rho taken at most this times the median radius of all points
    max_neighbour_steps: float = 3.0  # a neighbour farther than this many median steps is no neighbour (a gap)
    envelope_percentile: float = 99.0  # of the confirmed points' radii: the envelope
    envelope_margin_mm: float = 0.1   # points beyond the envelope by more than this ...
    envelope_margin_rel: float = 0.02  # ... plus this fraction of it (runout) are stray light


@dataclass
class StrayCounts:
    points: int = 0                 # per-camera points in
    unconfirmed: int = 0            # dropped: no neighbouring line confirms them
    outside_envelope: int = 0       # dropped: beyond the envelope
    envelope_radius_mm: float | None = None

    def as_dict(self) -> dict:
        return {"points": self.points, "unconfirmed": self.unconfirmed, "outside_envelope": self.outside_envelope,
                "envelope_radius_mm": self.envelope_radius_mm}


def _neighbours(theta_deg: np.ndarray, max_steps: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Per step the index of the nearest step below and above in axis angle (mod 360), or -1; the median step.

    By angle, not acquisition order: a full turn's first and last steps are
    neighbours, and a scan of more than a turn finds the nearest pass. A
    neighbour farther than ``max_steps`` median steps is none (a gap in the scan).
    """
    n = len(theta_deg)
    if n < 2:
        return np.full(n, -1), np.full(n, -1), 0.0
    order = np.argsort(theta_deg % 360.0, kind="stable")
    t = (theta_deg % 360.0)[order]
    gap_up = (np.roll(t, -1) - t) % 360.0            # sorted position -> the next one up (the last wraps)
    step = float(np.median(np.sort(gap_up)[:-1]))     # without the largest gap: a partial turn's wrap
    reach = max_steps * step
    below, above = np.full(n, -1), np.full(n, -1)
    up_ok = gap_up <= reach
    above[order[up_ok]] = np.roll(order, -1)[up_ok]
    down_ok = np.roll(up_ok, 1)
    below[order[down_ok]] = np.roll(order, 1)[down_ok]
    return below, above, step


def reject_stray(lines: list[LaserLine], params: StrayParams = StrayParams()) -> tuple[list[LaserLine], StrayCounts]:
    """The per-camera lines of a scan with stray-light points removed, and what was removed.

    ``lines``: every per-camera line of the scan (tool frame, any order; an
    empty line with reason "frame missing" marks a missed trigger). Returns
    the lines in the same order, each keeping its order along the sheet.
    """
    counts = StrayCounts(points=sum(len(ln) for ln in lines))
    steps = sorted({ln.step for ln in lines})
    if not params.enabled or len(steps) < 2 or counts.points == 0:
        return lines, counts
    slot = {s: i for i, s in enumerate(steps)}
    theta = np.zeros(len(steps))
    for ln in lines:
        theta[slot[ln.step]] = ln.theta_deg
    below, above, step_deg = _neighbours(theta, params.max_neighbour_steps)
    by = {(ln.step, ln.camera): ln for ln in lines}
    trees = {key: cKDTree(ln.xyz_mm) for key, ln in by.items() if len(ln)}

    # The sweep per step grows with the radius, but not beyond the tool's: far out there is only stray light,
    # and a tolerance growing with it would let two strays of neighbouring frames confirm each other.
    rho_cap = params.cap_of_median * float(np.median(np.concatenate(
        [np.hypot(ln.xyz_mm[:, 0], ln.xyz_mm[:, 1]) for ln in lines if len(ln)])))
    keep: dict[tuple[int, str], np.ndarray] = {}
    cameras = sorted({ln.camera for ln in lines})
    for ln in lines:
        if not len(ln):
            continue
        i = slot[ln.step]
        p = ln.xyz_mm
        rho = np.minimum(np.hypot(p[:, 0], p[:, 1]), rho_cap)
        votes, counted = [], 0
        for j in (below[i], above[i]):
            ok, counts_here = _confirmed(p, rho, theta[i], j, steps, theta, by, trees, ln.camera, params)
            votes.append(ok)
            counted += counts_here
        same_both = votes[0] & votes[1] if counted == 2 else (votes[0] | votes[1]) if counted == 1 else None
        others = [c for c in cameras if c != ln.camera]
        other_now = np.zeros(len(p), bool)
        for c in others:  # the other camera at this step: the same sheet, so the same distance scale
            other_now |= _near(p, rho, trees.get((ln.step, c)), math.radians(step_deg), params)
        if same_both is None:       # no neighbouring frame of this camera at all: the other camera decides,
            ok = other_now if others and any((ln.step, c) in trees for c in others) else np.ones(len(p), bool)
        else:
            ok = same_both | ((votes[0] | votes[1]) & other_now)
        keep[(ln.step, ln.camera)] = ok
    counts.unconfirmed = int(sum((~k).sum() for k in keep.values()))
    # the envelope from the confirmed points: the radius below which nearly all of them lie (stray light
    # that slipped through is a small share; the tool's outer zone, lands and edges, a large one)
    rho_all = [np.hypot(*ln.xyz_mm[keep[(ln.step, ln.camera)], :2].T) for ln in lines if (ln.step, ln.camera) in keep]
    rho_all = np.concatenate(rho_all) if rho_all else np.zeros(0)
    if len(rho_all):
        r_env = float(np.percentile(rho_all, params.envelope_percentile))
        counts.envelope_radius_mm = r_env
        limit = r_env * (1 + params.envelope_margin_rel) + params.envelope_margin_mm
        for ln in lines:
            k = keep.get((ln.step, ln.camera))
            if k is None:
                continue
            beyond = k & (np.hypot(ln.xyz_mm[:, 0], ln.xyz_mm[:, 1]) > limit)
            counts.outside_envelope += int(beyond.sum())
            k &= ~beyond
    out = []
    for ln in lines:
        k = keep.get((ln.step, ln.camera))
        if k is None or k.all():
            out.append(ln)
        else:
            reason = ln.reason if k.any() else "only stray light (no neighbouring line confirms its points)"
            out.append(LaserLine(ln.step, ln.theta_deg, ln.camera, ln.xyz_mm[k], ln.uv_px[k], ln.weight[k], reason))
    return out, counts


def _near(p: np.ndarray, rho: np.ndarray, tree: cKDTree | None, dtheta_rad: float, params: StrayParams) -> np.ndarray:
    """Points of p within the confirming distance of the line in ``tree`` (none if no tree)."""
    if tree is None:
        return np.zeros(len(p), bool)
    tol = np.maximum(params.tol_steps * rho * dtheta_rad, params.min_tol_mm)
    d, _ = tree.query(p, distance_upper_bound=float(tol.max()) + 1e-9)
    return d <= tol


def _confirmed(p, rho, theta_i, j, steps, theta, by, trees, camera, params) -> tuple[np.ndarray, int]:
    """(points confirmed by the same camera's line at neighbour slot j, 1 if that line counts else 0)."""
    if j < 0:
        return np.zeros(len(p), bool), 0
    ln = by.get((steps[j], camera))
    if ln is None or ln.reason == "frame missing":
        return np.zeros(len(p), bool), 0
    dtheta = math.radians(abs((theta[j] - theta_i + 180.0) % 360.0 - 180.0))
    return _near(p, rho, trees.get((steps[j], camera)), dtheta, params), 1
