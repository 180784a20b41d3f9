"""Transverse sections of an organised cloud, and helix-carried point gathering.

A section at height ``z`` is built the reference paper's way: on every laser
line take the two consecutive points that straddle ``z`` and interpolate
between them; the section keeps the order of the lines (theta order), so it is
a closed, polar-ordered profile when the scan covers a full turn.

Pure functions over numpy arrays; lengths in mm, angles in degrees unless a
name says ``_rad``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.cloud import OrganisedCloud

__all__ = ["Section", "CloudIndex", "section_cloud", "rotate_xy"]


@dataclass(frozen=True)
class Section:
    """One transverse section: points in line (theta) order.

    ``xy_mm`` (N, 2) tool frame, ``weight`` (N,), ``theta_deg`` (N,) the axis
    reading of the line each point comes from. ``closed`` is True when the
    lines cover a full turn, so the last point is followed by the first.
    """

    z_mm: float
    xy_mm: np.ndarray
    weight: np.ndarray
    theta_deg: np.ndarray
    closed: bool

    def __len__(self) -> int:
        return len(self.xy_mm)

    @property
    def rho_mm(self) -> np.ndarray:
        return np.hypot(self.xy_mm[:, 0], self.xy_mm[:, 1])


def rotate_xy(xy_mm: np.ndarray, angle_rad: np.ndarray | float) -> np.ndarray:
    """Rotate points (N, 2) about the axis by ``angle_rad`` (scalar or (N,)), counter-clockwise."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.column_stack([c * xy_mm[:, 0] - s * xy_mm[:, 1], s * xy_mm[:, 0] + c * xy_mm[:, 1]])


class CloudIndex:
    """The fused lines of a cloud flattened once, for fast sections and z-windows.

    Only the lines of one turn are used (the first 360 degrees of the scan):
    a second turn would put two points of one polar direction into a section.
    ``turn_deg`` is the angle the kept lines cover.
    """

    def __init__(self, cloud: OrganisedCloud, max_gap_factor: float = 4.0):
        lines = [ln for ln in cloud.fused if len(ln)]
        lines.sort(key=lambda ln: ln.step)
        kept, theta0 = [], None
        for ln in lines:
            if theta0 is None:
                theta0 = ln.theta_deg
            if abs(ln.theta_deg - theta0) < 360.0 - 1e-9:
                kept.append(ln)
        self.n_lines = len(kept)
        thetas = np.array([ln.theta_deg for ln in kept])
        self.theta_deg = thetas
        self.turn_deg = float(np.ptp(thetas)) if len(thetas) else 0.0
        steps = np.diff(np.sort(thetas)) if len(thetas) > 1 else np.zeros(0)
        self.step_deg = float(np.median(np.abs(steps))) if len(steps) else 0.0
        self.closed = len(thetas) > 2 and self.turn_deg + 1.5 * self.step_deg >= 360.0
        if kept:
            self.xyz = np.concatenate([ln.xyz_mm for ln in kept])
            self.w = np.concatenate([ln.weight for ln in kept])
            self.line = np.concatenate([np.full(len(ln), i) for i, ln in enumerate(kept)])
        else:
            self.xyz, self.w, self.line = np.zeros((0, 3)), np.zeros(0), np.zeros(0, int)
        # Consecutive pairs on one line that may be interpolated: same line and
        # not across a gap (a shadow, or a jump where a face is seen edge-on) --
        # a gap is "much longer than this line's usual point spacing".
        same = self.line[1:] == self.line[:-1]
        seg = np.linalg.norm(np.diff(self.xyz, axis=0), axis=1)
        spacing = np.zeros(len(seg))
        ends = np.cumsum([len(ln) for ln in kept])
        for a, b in zip(ends - [len(ln) for ln in kept], ends):
            if b - a >= 2:
                spacing[a:b - 1] = np.median(seg[a:b - 1])
        ok = same & (seg <= max_gap_factor * np.maximum(spacing, 1e-6))
        self._pair_ok = ok
        self.spacing_mm = float(np.median(seg[ok])) if ok.any() else float("nan")  # ~ one pixel's footprint
        order = np.argsort(self.xyz[:, 2], kind="stable")
        self._z_sorted = self.xyz[order, 2]
        self._z_order = order

    @property
    def z_range_mm(self) -> tuple[float, float]:
        if not len(self.xyz):
            return (float("nan"), float("nan"))
        return float(self._z_sorted[0]), float(self._z_sorted[-1])

    def section(self, z_mm: float) -> Section:
        """The transverse section at ``z_mm`` (see the module docstring)."""
        z = self.xyz[:, 2]
        s = z - z_mm
        cross = self._pair_ok & (s[:-1] * s[1:] <= 0) & (s[:-1] != s[1:])
        i = np.flatnonzero(cross)
        if not len(i):
            return Section(float(z_mm), np.zeros((0, 2)), np.zeros(0), np.zeros(0), False)
        f = (s[i] / (s[i] - s[i + 1]))[:, None]
        xy = self.xyz[i, :2] * (1 - f) + self.xyz[i + 1, :2] * f
        w = np.minimum(self.w[i], self.w[i + 1])
        line = self.line[i]
        # A line crosses z once where the surface is single-valued in z; where it
        # crosses more often (a face seen edge-on) keep the outermost crossing:
        # the point the laser lights first.
        rho = np.hypot(xy[:, 0], xy[:, 1])
        order = np.lexsort((-rho, line))
        first = np.ones(len(order), bool)
        first[1:] = line[order][1:] != line[order][:-1]
        keep = order[first]
        return Section(float(z_mm), xy[keep], w[keep], self.theta_deg[line[keep]], self.closed)

    def window(self, z0_mm: float, z1_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All points with ``z0 <= z' <= z1``: xyz (M, 3), weight (M,), line theta (M,) rad."""
        lo, hi = np.searchsorted(self._z_sorted, [z0_mm, z1_mm], side="left")
        idx = self._z_order[lo:hi]
        return self.xyz[idx], self.w[idx], np.radians(self.theta_deg[self.line[idx]])

    def gather(self, z_mm: float, z0_mm: float, z1_mm: float, helix_rate_rad_per_mm: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points of the heights ``z0..z1`` around ``z_mm`` carried along the helix onto the section ``z_mm``.

        A point at ``z'`` is turned back by ``rate * (z' - z)``: on a helical
        flute the surface at ``z'`` is the surface at ``z`` turned by that angle,
        so the carried points fall onto the section's own faces. The sheet
        direction that lit it turns alike, which orders the carried points along
        the profile. Returns (xy (M, 2), key (M,) rad: that carried sheet angle,
        dz (M,) mm: each point's height above ``z_mm``).
        """
        xyz, _, theta = self.window(z0_mm, z1_mm)
        dz = xyz[:, 2] - z_mm
        turn = -helix_rate_rad_per_mm * dz
        return rotate_xy(xyz[:, :2], turn), theta + turn, dz

    def noise_mm(self) -> float:
        """Point noise estimated along the lines (robust, from second differences of the radius).

        On a smooth face the radius changes almost linearly from one point of
        a line to the next, so second differences are noise: for i.i.d. noise
        of deviation sigma they have deviation sqrt(6) sigma.
        """
        if len(self.xyz) < 5:
            return float("nan")
        rho = np.hypot(self.xyz[:, 0], self.xyz[:, 1])
        ok = self._pair_ok[:-1] & self._pair_ok[1:]
        d2 = (rho[2:] - 2 * rho[1:-1] + rho[:-2])[ok]
        if len(d2) < 10:
            return float("nan")
        return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def section_cloud(cloud: OrganisedCloud, z_mm: float) -> Section:
    """The transverse section of ``cloud`` at height ``z_mm`` (tool frame)."""
    return CloudIndex(cloud).section(z_mm)
