"""Two cameras, one laser line: fuse their triangulated lines of the same step.

Both lines lie in the laser sheet and in the same tool frame, each ordered
along the sheet. A laser sheet lights one surface point per height (the first
surface the beam meets), so "the other camera sees this part of the sheet"
means it has points at nearly the same height ``z`` (within ``cover_mm``); if
it has, the two must agree:

- covered and within ``tol_mm`` of the other line: one point, the weighted
  mean of the point and its foot on the other line;
- covered but farther: the two cameras contradict each other (a reflection,
  a bad fit); neither is kept and the point is counted as a disagreement;
- not covered: the other camera is occluded there; the point is kept as is.

"The other line" is its polyline near that height; segments longer than
``2 * cover_mm`` are gaps (no line there), and the seen runs are extended by
``cover_mm / 2`` past their ends, so that just past an occlusion edge a point
is compared with where the other line is heading, not with its last point.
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


_CANDIDATES = 4  # nearest vertices of the other line whose segments are tried


def _foot_near(p: np.ndarray, line: np.ndarray, j: np.ndarray, gap_mm: float):
    """Nearest point (foot, distance, segment, t) of ``p`` on the two segments at vertex ``j``."""
    n = len(line)
    seg_len = np.linalg.norm(np.diff(line, axis=0), axis=1)
    gap_after = np.r_[seg_len > gap_mm, True]              # vertex v ends a seen run (the last one always)
    run_start = np.r_[True, gap_after[:-1]]
    best_d = np.linalg.norm(p - line[j], axis=1)           # a lone vertex: itself
    foot = line[j].copy()
    seg_a = np.minimum(j, max(n - 2, 0))
    seg_t = np.where(j > seg_a, 1.0, 0.0)
    for a in (j - 1, j):
        valid = (a >= 0) & (a < n - 1)
        a = np.clip(a, 0, max(n - 2, 0))
        b = np.minimum(a + 1, n - 1)
        d_ab = line[b] - line[a]
        ll = np.sum(d_ab * d_ab, axis=1)
        valid &= (ll > 0) & (ll <= gap_mm ** 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(valid, np.sum((p - line[a]) * d_ab, axis=1) / ll, 0.0)
            ext = np.where(valid, 0.5 * gap_mm / np.sqrt(ll), 0.0)
        t = np.clip(t, np.where(run_start[a], -ext, 0.0), 1.0 + np.where(gap_after[b], ext, 0.0))
        f = line[a] + t[:, None] * d_ab
        d = np.where(valid, np.linalg.norm(p - f, axis=1), np.inf)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        foot[better] = f[better]
        seg_a = np.where(better, a, seg_a)
        seg_t = np.where(better, np.clip(t, 0.0, 1.0), seg_t)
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
    # the other line near this height: segments at the nearest vertices that lie within cover_mm in z
    kk = min(_CANDIDATES, len(b))
    _, cand = cKDTree(b.xyz_mm).query(a.xyz_mm, k=kk)
    cand = cand.reshape(n, kk)
    # all candidates at once: (n * kk) point-candidate pairs, then the best per point
    c = cand.ravel()
    f, d, sg, tt = _foot_near(np.repeat(a.xyz_mm, kk, axis=0), b.xyz_mm, c, 2 * cover_mm)
    d = np.where(np.abs(b.xyz_mm[c, 2] - np.repeat(za, kk)) <= cover_mm, d, np.inf).reshape(n, kk)
    best = np.argmin(d, axis=1)
    pick = np.arange(n) * kk + best
    dist, foot, seg, t = d[np.arange(n), best], f[pick], sg[pick], tt[pick]
    nxt = np.minimum(seg + 1, len(b) - 1)
    wb = (1 - t) * b.weight[seg] + t * b.weight[nxt]
    return covered, covered & (dist <= tol_mm), foot, wb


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
