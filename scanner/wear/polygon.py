"""Polygon primitives the wear analysis needs, written by hand on purpose.

Why not shapely or OpenCV: we need *tolerant* line/polygon intervals (a
new face that runs exactly along a measured face must count as inside, within
the measurement's noise), which neither offers; and convex clipping of a
non-convex section plus the shoelace area are a dozen vectorised lines. All
functions are pure, lengths in the polygon's unit (mm in this package).

A polygon is an (N, 2) array of vertices, closed implicitly (the last vertex
joins the first; a repeated first vertex is harmless), any orientation,
interpreted with the even-odd rule.
"""
from __future__ import annotations

import numpy as np

__all__ = ["area", "clip_halfplane", "clip_convex", "line_intervals", "last_interval", "smooth"]


def area(poly: np.ndarray) -> float:
    """Unsigned area (shoelace); correct for the degenerate output of :func:`clip_halfplane`."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def clip_halfplane(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Keep the part of ``poly`` where ``normal . p <= offset`` (one Sutherland-Hodgman pass).

    A non-convex polygon may come out with zero-width bridges along the
    clipping line; areas and further convex clips stay exact.
    """
    if len(poly) == 0:
        return poly
    s = poly @ normal - offset
    s_next = np.roll(s, -1)
    nxt = np.roll(poly, -1, axis=0)
    inside = s <= 0
    cross = inside != (s_next <= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, s / (s - s_next), 0.0)
    hit = poly + t[:, None] * (nxt - poly)
    # Per edge i: vertex i if inside, then the crossing of edge i if any.
    pts = np.stack([poly, hit], axis=1).reshape(-1, 2)
    keep = np.stack([inside, cross], axis=1).reshape(-1)
    return pts[keep]


def clip_convex(poly: np.ndarray, halfplanes: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """Clip ``poly`` by the intersection of half-planes ``normal . p <= offset``."""
    for normal, offset in halfplanes:
        poly = clip_halfplane(poly, np.asarray(normal, float), float(offset))
    return poly


def _merge(iv: np.ndarray) -> np.ndarray:
    """Union of intervals (K, 2) as sorted disjoint intervals."""
    if len(iv) == 0:
        return iv.reshape(0, 2)
    iv = iv[np.argsort(iv[:, 0])]
    run_end = np.maximum.accumulate(iv[:, 1])
    new = np.r_[True, iv[1:, 0] > run_end[:-1]]
    starts = iv[new, 0]
    ends = run_end[np.r_[np.flatnonzero(new)[1:] - 1, len(iv) - 1]]
    return np.stack([starts, ends], axis=1)


def line_intervals(poly: np.ndarray, origin: np.ndarray, direction: np.ndarray,
                   tol, s_range: tuple[float, float]) -> np.ndarray:
    """Where the line ``origin + s * direction`` (unit direction) is inside ``poly`` or
    within ``tol`` of its boundary, as sorted disjoint ``[s0, s1]`` intervals (K, 2)
    clipped to ``s_range``. ``tol``: one value, or one per edge (edge k runs from
    vertex k to vertex k + 1).
    """
    tol_e = np.broadcast_to(np.asarray(tol, float), (len(poly),))
    d = np.asarray(direction, float)
    n = np.array([-d[1], d[0]])
    rel = np.asarray(poly, float) - origin
    s = rel @ d
    h = rel @ n
    s2, h2 = np.roll(s, -1), np.roll(h, -1)
    parts = []

    # Even-odd interior: crossings of the line (half-open rule, so an edge lying
    # on the line counts zero times and a vertex on it once).
    cross = (h > 0) != (h2 > 0)
    if cross.any():
        sc = np.sort(s[cross] + (s2[cross] - s[cross]) * h[cross] / (h[cross] - h2[cross]))
        parts.append(sc.reshape(-1, 2))

    # Tolerance band: the line meets each edge's capsule (radius tol) in one
    # interval, the hull of its meetings with the two end discs and the band.
    near = (np.minimum(np.abs(h), np.abs(h2)) <= tol_e) | cross
    if near.any():
        tol = tol_e[near]
        a = np.stack([s[near], h[near]], axis=1)
        b = np.stack([s2[near], h2[near]], axis=1)
        lo = np.full(len(a), np.inf)
        hi = np.full(len(a), -np.inf)
        for p in (a, b):  # end discs
            ok = np.abs(p[:, 1]) <= tol
            w = np.sqrt(np.maximum(tol * tol - p[:, 1] ** 2, 0.0))
            lo = np.where(ok, np.minimum(lo, p[:, 0] - w), lo)
            hi = np.where(ok, np.maximum(hi, p[:, 0] + w), hi)
        # band: |(q - a) . m| <= tol and 0 <= (q - a) . e <= L for q = (s, 0)
        ab = b - a
        length = np.hypot(ab[:, 0], ab[:, 1])
        good = length > 0
        e = np.where(good[:, None], ab / np.where(good, length, 1.0)[:, None], 0.0)
        m = np.stack([-e[:, 1], e[:, 0]], axis=1)
        # (q - a).m = (s - a_s) m_s - a_h m_h ; (q - a).e = (s - a_s) e_s - a_h e_h
        c_m, k_m = -a[:, 0] * m[:, 0] - a[:, 1] * m[:, 1], m[:, 0]
        c_e, k_e = -a[:, 0] * e[:, 0] - a[:, 1] * e[:, 1], e[:, 0]
        blo, bhi = _linear_range(c_m, k_m, -tol, tol)
        elo, ehi = _linear_range(c_e, k_e, 0.0, length)
        blo, bhi = np.maximum(blo, elo), np.minimum(bhi, ehi)
        okb = good & (blo <= bhi)
        lo = np.where(okb, np.minimum(lo, blo), lo)
        hi = np.where(okb, np.maximum(hi, bhi), hi)
        got = lo <= hi
        parts.append(np.stack([lo[got], hi[got]], axis=1))

    iv = _merge(np.concatenate(parts) if parts else np.zeros((0, 2)))
    lo_s, hi_s = s_range
    iv = iv[(iv[:, 1] >= lo_s) & (iv[:, 0] <= hi_s)]
    return np.clip(iv, lo_s, hi_s)


def _linear_range(c: np.ndarray, k: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the s-interval where ``lo <= c + k s <= hi`` (k may be 0)."""
    lo = np.broadcast_to(lo, c.shape)
    hi = np.broadcast_to(hi, c.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = (lo - c) / k, (hi - c) / k
    s_lo = np.where(k > 0, r1, r2)
    s_hi = np.where(k > 0, r2, r1)
    flat = k == 0
    inside = (c >= lo) & (c <= hi)
    s_lo = np.where(flat, np.where(inside, -np.inf, np.inf), s_lo)
    s_hi = np.where(flat, np.where(inside, np.inf, -np.inf), s_hi)
    return s_lo, s_hi


def last_interval(iv: np.ndarray) -> tuple[float, float] | None:
    """The interval farthest along the line, or None if there is none."""
    return (float(iv[-1, 0]), float(iv[-1, 1])) if len(iv) else None


def smooth(poly: np.ndarray, half_window_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Moving average of each vertex with its neighbours within ``half_window_mm`` along the
    boundary (a closed polygon). Returns the smoothed vertices and how many points each
    average used; vertices farther apart than the window (exact polygons, sparse profiles)
    are left as they are."""
    n = len(poly)
    if n < 3 or half_window_mm <= 0:
        return poly, np.ones(n)
    seg = np.linalg.norm(np.diff(poly, axis=0, append=poly[:1]), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])          # arc length, vertex 0 .. n (= vertex 0 again)
    total = s[-1]
    ext_s = np.concatenate([s[:-1] - total, s[:-1], s[:-1] + total])
    ext_p = np.concatenate([poly, poly, poly])
    csum = np.concatenate([np.zeros((1, 2)), np.cumsum(ext_p, axis=0)])
    lo = np.searchsorted(ext_s, s[:-1] - half_window_mm, side="left")
    hi = np.searchsorted(ext_s, s[:-1] + half_window_mm, side="right")
    count = (hi - lo).astype(float)
    return (csum[hi] - csum[lo]) / count[:, None], count
