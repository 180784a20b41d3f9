"""Two cameras, one laser line: fuse their triangulated lines of the same step.

Both lines lie in the laser sheet and in the same tool frame. A laser sheet
lights one surface point per height (the first surface the beam meets), so
"the other camera sees this part of the sheet" means it has points at nearly
the same height ``z`` (within ``cover_mm``); if it has, the two must agree:

- covered and within ``tol_mm`` of the other line (distance to its polyline):
  one point, the weighted mean of the point and its foot on the other line;
- covered but farther: the two cameras contradict each other (a reflection,
  a bad fit); neither is kept and the point is counted as a disagreement;
- not covered: the other camera is occluded there; the point is kept as is.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scanner.cloud import LaserLine

__all__ = ["FusionCounts", "fuse_lines", "order_along_sheet"]


@dataclass
class FusionCounts:
    averaged: int = 0       # points made from both cameras
    single: int = 0         # points only one camera saw
    disagreed: int = 0      # points dropped because the cameras contradicted each other

    def add(self, other: "FusionCounts") -> None:
        self.averaged += other.averaged
        self.single += other.single
        self.disagreed += other.disagreed


def order_along_sheet(xyz_mm: np.ndarray) -> np.ndarray:
    """Indices ordering points along the laser line: by height, then by distance from the axis."""
    return np.lexsort((np.hypot(xyz_mm[:, 0], xyz_mm[:, 1]), xyz_mm[:, 2]))


def _foot_on_line(p: np.ndarray, line: np.ndarray):
    """Nearest point on the polyline ``line`` (ordered) for each of ``p``: foot, distance, segment, t."""
    _, j = cKDTree(line).query(p)
    best_d = np.full(len(p), np.inf)
    foot = np.zeros_like(p)
    seg_a = np.zeros(len(p), np.int64)
    seg_t = np.zeros(len(p))
    n = len(line)
    for a, b in ((j - 1, j), (j, j + 1)):
        a, b = np.clip(a, 0, n - 1), np.clip(b, 0, n - 1)
        d_ab = line[b] - line[a]
        ll = np.sum(d_ab * d_ab, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(ll > 0, np.sum((p - line[a]) * d_ab, axis=1) / ll, 0.0)
        # a gap in the other line is no segment to project on: only its vertices count there
        t = np.clip(t, 0.0, 1.0)
        f = line[a] + t[:, None] * d_ab
        d = np.linalg.norm(p - f, axis=1)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        foot[better] = f[better]
        seg_a = np.where(better, a, seg_a)
        seg_t = np.where(better, t, seg_t)
    return foot, best_d, seg_a, seg_t


def _match(a: LaserLine, b: LaserLine, tol_mm: float, cover_mm: float):
    """For each point of ``a``: covered by ``b``?, agreeing?, its foot on ``b`` and b's weight there."""
    n = len(a)
    if len(b) == 0:
        return np.zeros(n, bool), np.zeros(n, bool), np.zeros((n, 3)), np.zeros(n)
    zb = np.sort(b.xyz_mm[:, 2])
    za = a.xyz_mm[:, 2]
    k = np.searchsorted(zb, za)
    near = np.minimum(np.abs(za - zb[np.clip(k - 1, 0, len(zb) - 1)]), np.abs(zb[np.clip(k, 0, len(zb) - 1)] - za))
    covered = near <= cover_mm
    if len(b) == 1:
        foot = np.repeat(b.xyz_mm, n, axis=0)
        dist = np.linalg.norm(a.xyz_mm - foot, axis=1)
        wb = np.repeat(b.weight, n)
    else:
        foot, dist, seg, t = _foot_on_line(a.xyz_mm, b.xyz_mm)
        # a segment longer than the cover distance bridges a gap of b: measure to its vertices only
        seg_len = np.linalg.norm(b.xyz_mm[np.minimum(seg + 1, len(b) - 1)] - b.xyz_mm[seg], axis=1)
        gap = seg_len > 2 * cover_mm
        if gap.any():
            v_idx = np.where(t < 0.5, seg, np.minimum(seg + 1, len(b) - 1))
            foot[gap] = b.xyz_mm[v_idx[gap]]
            dist[gap] = np.linalg.norm(a.xyz_mm[gap] - foot[gap], axis=1)
        wb = (1 - t) * b.weight[seg] + t * b.weight[np.minimum(seg + 1, len(b) - 1)]
    agree = covered & (dist <= tol_mm)
    return covered, agree, foot, wb


def fuse_lines(lines: list[LaserLine], tol_mm: float = 0.03, cover_mm: float = 0.05) -> tuple[LaserLine, FusionCounts]:
    """One fused line (camera ``"fused"``) from the per-camera lines of one step.

    With one camera the line passes through; with more, cameras are fused in
    pairs in the given order. Points come out ordered along the sheet
    (:func:`order_along_sheet`); averaged points carry NaN pixel coordinates.
    """
    if not lines:
        raise ValueError("fuse_lines needs at least one line")
    counts = FusionCounts()
    acc = lines[0]
    for other in lines[1:]:
        acc, c = _fuse_pair(acc, other, tol_mm, cover_mm)
        counts.add(c)
    if len(lines) == 1:
        counts.single = len(acc)
    order = order_along_sheet(acc.xyz_mm)
    reason = acc.reason if len(acc) == 0 else ""
    if len(acc) == 0 and not reason:
        reason = "; ".join(f"{ln.camera}: {ln.reason}" for ln in lines if ln.reason) or "no points"
    fused = LaserLine(lines[0].step, lines[0].theta_deg, "fused", acc.xyz_mm[order], acc.uv_px[order],
                      acc.weight[order], reason)
    return fused, counts


def _fuse_pair(a: LaserLine, b: LaserLine, tol_mm: float, cover_mm: float) -> tuple[LaserLine, FusionCounts]:
    cov_a, agree_a, foot_a, wb = _match(a, b, tol_mm, cover_mm)
    cov_b, agree_b, _, _ = _match(b, a, tol_mm, cover_mm)
    wa = a.weight[agree_a]
    w_sum = np.maximum(wa + wb[agree_a], 1e-12)
    mean = (a.xyz_mm[agree_a] * wa[:, None] + foot_a[agree_a] * wb[agree_a, None]) / w_sum[:, None]
    only_a, only_b = ~cov_a, ~cov_b
    xyz = np.concatenate([mean, a.xyz_mm[only_a], b.xyz_mm[only_b]])
    uv = np.concatenate([np.full((len(mean), 2), np.nan), a.uv_px[only_a], b.uv_px[only_b]])
    w = np.concatenate([np.minimum(wa + wb[agree_a], 1.0), a.weight[only_a], b.weight[only_b]])
    counts = FusionCounts(averaged=int(agree_a.sum()), single=int(only_a.sum() + only_b.sum()),
                          disagreed=int((cov_a & ~agree_a).sum() + (cov_b & ~agree_b).sum()))
    reason = "" if len(xyz) else "; ".join(r for r in (a.reason, b.reason) if r) or "cameras disagree everywhere"
    return LaserLine(a.step, a.theta_deg, "fused", xyz, uv, w, reason), counts
