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


def _match(a: LaserLine, b: LaserLine, tol_mm: float, cover_mm: float):
    """For each point of ``a``: covered by ``b``?, agreeing?, its foot on ``b`` and b's weight there.

    The other line near a point's height is every vertex of ``b`` within
    ``cover_mm`` in z and the segments at them (the nearest of those). ``b``
    is ordered along the sheet, so these vertices are one index range found by
    binary search on z: a few (point, vertex) pairs per point, all at once.
    """
    n, m = len(a), len(b)
    pa, pb, za, zb = a.xyz_mm, b.xyz_mm, a.xyz_mm[:, 2], b.xyz_mm[:, 2]
    if np.any(zb[1:] < zb[:-1]):
        raise ValueError(f"fusion: line {b.camera} of step {b.step} is not ordered along the sheet")
    # vertex range per point: the binary search's bounds a hair wide (za -/+ cover_mm rounds
    # differently from |dz| <= cover_mm, which decides below) and from one vertex lower, whose
    # segment ends at the first near vertex
    reach = cover_mm + 1e-9
    lo = np.maximum(np.searchsorted(zb, za - reach, "left") - 1, 0)
    hi = np.searchsorted(zb, za + reach, "right")
    count = np.maximum(hi - lo, 0)
    if not count.any():
        return np.zeros(n, bool), np.zeros(n, bool), np.zeros((n, 3)), np.zeros(n)
    gap = 2 * cover_mm
    # b's segments once, segment v from vertex v to v + 1 (the last one, zero, is never used):
    # usable when not a gap; a seen run's first segment extends backwards, its last forwards
    d_ab = np.diff(pb, axis=0, append=pb[-1:])
    ll = np.einsum("ij,ij->i", d_ab, d_ab)
    seg_ok = (ll > 0) & (ll <= gap ** 2)
    gap_after = np.r_[np.sqrt(ll[:-1]) > gap, True]     # vertex v ends a seen run (the last one always)
    with np.errstate(divide="ignore"):
        ext = np.where(seg_ok, 0.5 * gap / np.sqrt(ll), 0.0)
    t_lo = np.where(np.r_[True, gap_after[:-1]], -ext, 0.0)
    t_hi = 1.0 + np.where(np.r_[gap_after[1:], True], ext, 0.0)
    own = np.repeat(np.arange(n), count)                 # pair -> point of a
    start = np.cumsum(count) - count
    j = lo[own] + np.arange(len(own)) - start[own]        # pair -> vertex of b
    zp = za[own]
    near = np.abs(zb[j] - zp) <= cover_mm
    use_seg = seg_ok[j] & (near | (np.abs(zb[np.minimum(j + 1, m - 1)] - zp) <= cover_mm))
    # squared distances from |e - t d|^2 = e.e - t (2 e.d - t d.d): no (pairs, 3) foot per pair
    # row gathers by take(axis=0): several times faster than fancy indexing of (N, 3) arrays
    e, d_j, ll_j = pa.take(own, axis=0) - pb.take(j, axis=0), d_ab.take(j, axis=0), ll[j]
    ee, ed = np.einsum("ij,ij->i", e, e), np.einsum("ij,ij->i", e, d_j)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.minimum(np.maximum(np.where(use_seg, ed / ll_j, 0.0), t_lo[j]), t_hi[j])
    d_seg = np.where(use_seg, ee - t * (2 * ed - t * ll_j), np.inf)
    d_vtx = np.where(near, ee, np.inf)
    on_seg = d_seg < d_vtx                               # a tie is the vertex itself
    d = np.where(on_seg, d_seg, d_vtx)
    # the nearest pair of each point, the first of equals (pairs of a point are contiguous)
    has = count > 0
    dist2 = np.full(n, np.inf)
    dist2[has] = np.minimum.reduceat(d, start[has])
    best = np.flatnonzero(d == dist2[own])
    best = best[np.r_[True, own[best[1:]] != own[best[:-1]]]]
    k = j[best]                                          # one per point that has pairs, in order
    t_k = np.where(on_seg[best], t[best], 0.0)
    foot, wb = np.zeros((n, 3)), np.zeros(n)
    foot[has] = pb.take(k, axis=0) + t_k[:, None] * d_j.take(best, axis=0)
    tc = np.minimum(np.maximum(t_k, 0.0), 1.0)
    wb[has] = (1 - tc) * b.weight[k] + tc * b.weight[np.minimum(k + 1, m - 1)]
    covered = np.zeros(n, bool)
    covered[own[near]] = True
    dist = np.sqrt(np.maximum(dist2, 0.0))
    return covered, covered & (dist <= tol_mm), foot, wb


def fuse_lines(lines: list[LaserLine], tol_mm: float = 0.03, cover_mm: float = 0.05) -> tuple[LaserLine, FusionCounts]:
    """One fused line (camera ``"fused"``) from the per-camera lines of one step.

    With one camera the line passes through; with more, cameras are fused in
    pairs in the given order. Points come out ordered along the sheet
    (:func:`order_along_sheet`); averaged points carry NaN pixel coordinates.
    """
    if not lines:
        raise ValueError("fuse_lines needs at least one line")
    counts = FusionCounts(single=len(lines[0]) if len(lines) == 1 else 0)
    acc = lines[0]
    for other in lines[1:]:
        acc, c = _fuse_pair(acc, other, tol_mm, cover_mm)   # ordered along the sheet already
        counts.add(c)
    order = order_along_sheet(acc.xyz_mm) if len(lines) == 1 else slice(None)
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
    order = order_along_sheet(xyz)  # a third camera's pair needs this line ordered too
    return LaserLine(a.step, a.theta_deg, "fused", xyz[order], uv[order], w[order], reason), counts
