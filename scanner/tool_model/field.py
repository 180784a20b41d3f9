"""Fast 2-D signed distance to a closed polygon (the inner loop of the twin's ray caster).

Written by hand because no library gives a vectorised *signed* polygon distance
with an error guarantee: a uniform grid of cells (size ``cell_mm``) over the
polygon. Cells near the boundary carry the list of every segment that can be
nearest to some point of the cell, so there the distance is exact (segment
distances, sign from the segment normal or the vertex pseudo-normal). Cells
farther away carry their inside/outside label and a lower bound of the distance
(exact minus at most ~2 cells), which is all a sphere tracer needs there. With
the defaults (0.05 mm cells, 3 exact cells) the distance is exact within
``(3 - 1/sqrt 2) 0.05 >= 0.1`` mm of the boundary.
"""
from __future__ import annotations

import math

import numpy as np
from matplotlib.path import Path as MplPath
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = ["PolygonField", "CircleField"]


class CircleField:
    """Exact signed distance to a circle about the origin (plain cylinders, shanks)."""

    def __init__(self, radius_mm: float):
        self.radius_mm = float(radius_mm)

    def signed(self, q: np.ndarray) -> np.ndarray:
        return np.hypot(q[:, 0], q[:, 1]) - self.radius_mm


class PolygonField:
    """Signed distance (< 0 inside) to a closed CCW polygon ``(M,2)``, first vertex not repeated."""

    def __init__(self, vertices_mm: np.ndarray, cell_mm: float = 0.05, exact_cells: float = 3.0):
        v = np.asarray(vertices_mm, dtype=float)
        self.a = v
        self.d = np.roll(v, -1, axis=0) - v
        self.len2 = np.einsum("ij,ij->i", self.d, self.d)
        seg_len = np.sqrt(self.len2)
        self.seg_normal = np.stack([self.d[:, 1], -self.d[:, 0]], axis=1) / seg_len[:, None]
        vn = self.seg_normal + np.roll(self.seg_normal, 1, axis=0)   # segments i-1 and i meet at vertex i
        self.vertex_normal = vn / np.linalg.norm(vn, axis=1)[:, None]
        self._pack = np.column_stack([v, self.d, 1.0 / self.len2])
        self.cell = float(cell_mm)
        self.lo = v.min(axis=0)
        self.hi = v.max(axis=0)
        pad = 3 * self.cell
        self.origin = self.lo - pad
        self.shape = tuple(int(math.ceil(x)) for x in (self.hi - self.lo + 2 * pad) / self.cell)
        self._build(exact_cells)

    def _build(self, exact_cells: float) -> None:
        c = self.cell
        h = c / 2.0  # boundary sample spacing for the build only
        n_per = np.maximum(1, np.ceil(np.sqrt(self.len2) / h).astype(int))
        seg_id = np.repeat(np.arange(len(self.a)), n_per + 1)
        frac = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in n_per])
        samples = self.a[seg_id] + frac[:, None] * self.d[seg_id]
        tree = cKDTree(samples)
        nx, ny = self.shape
        half_diag = c * math.sqrt(0.5)
        # lower bound of every centre's distance: every boundary point is within h/2 of a sample,
        # and the sample within half a diagonal of its cell's centre (an exact EDT over cells)
        mark = np.zeros(self.shape, dtype=bool)
        cell_of = np.floor((samples - self.origin) / c).astype(int)
        mark[cell_of[:, 0], cell_of[:, 1]] = True
        d_lo = (ndimage.distance_transform_edt(~mark) * c - half_diag - h / 2.0).ravel()
        near = d_lo <= exact_cells * c
        # pure cells: a lower bound valid for every point of the cell
        self.cell_bound = np.maximum(d_lo - half_diag, 0.0).reshape(self.shape)
        near_idx = np.flatnonzero(near)
        centres = self.origin + (np.column_stack(np.unravel_index(near_idx, self.shape)) + 0.5) * c
        d_up, _ = tree.query(centres)            # >= exact distance of the centre
        # candidate segments of near cells: any segment that can be nearest to a point of the cell
        radius = d_up + 2.0 * half_diag
        # a segment within `radius` has a sample within radius + h/2: a superset, which is all we need
        hits = tree.query_ball_point(centres, radius + h / 2.0, return_sorted=False)
        rows = [np.unique(seg_id[np.asarray(hit, dtype=np.int64)]) for hit in hits]
        m = max(len(r) for r in rows)
        table = np.empty((len(rows), m), dtype=np.int32)
        for k, r in enumerate(rows):
            table[k, :len(r)] = r
            table[k, len(r):] = r[0]
        self.candidates = table
        self.cell_row = np.full(nx * ny, -1, dtype=np.int32)
        self.cell_row[near_idx] = np.arange(len(near_idx), dtype=np.int32)
        self.cell_row = self.cell_row.reshape(self.shape)
        # inside/outside of far cells: one point-in-polygon test per connected region
        far = ~near.reshape(self.shape)
        labels, n_lab = ndimage.label(far)
        sign = np.ones(n_lab + 1)
        if n_lab:
            first = ndimage.minimum_position(np.arange(labels.size).reshape(labels.shape), labels,
                                             index=np.arange(1, n_lab + 1))
            reps = self.origin + (np.array(first, dtype=float).reshape(-1, 2) + 0.5) * c
            inside = MplPath(np.vstack([self.a, self.a[:1]]), closed=True).contains_points(reps)
            sign[1:] = np.where(inside, -1.0, 1.0)
        self.cell_sign = sign[labels]

    def signed(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        out = np.empty(len(q))
        cell = np.floor((q - self.origin) / self.cell).astype(np.int64)
        in_grid = (cell[:, 0] >= 0) & (cell[:, 1] >= 0) & (cell[:, 0] < self.shape[0]) & (cell[:, 1] < self.shape[1])
        # outside the grid: distance to the polygon's bounding box is a lower bound
        off = ~in_grid
        if off.any():
            gap = np.maximum(np.maximum(self.lo - q[off], q[off] - self.hi), 0.0)
            out[off] = np.hypot(gap[:, 0], gap[:, 1])
        gi = np.flatnonzero(in_grid)
        cx, cy = cell[gi, 0], cell[gi, 1]
        row = self.cell_row[cx, cy]
        far = row < 0
        out[gi[far]] = self.cell_sign[cx[far], cy[far]] * self.cell_bound[cx[far], cy[far]]
        near = gi[~far]
        if len(near):
            cand = self.candidates[row[~far]]                     # (n, m) segment ids
            pack = self._pack[cand]                              # (n, m, 5): ax, ay, dx, dy, 1/|d|^2
            rx = q[near, 0, None] - pack[..., 0]
            ry = q[near, 1, None] - pack[..., 1]
            t = np.clip((rx * pack[..., 2] + ry * pack[..., 3]) * pack[..., 4], 0.0, 1.0)
            ex = rx - t * pack[..., 2]
            ey = ry - t * pack[..., 3]
            j = np.argmin(ex * ex + ey * ey, axis=1)[:, None]
            ex, ey, tj = (np.take_along_axis(v, j, axis=1)[:, 0] for v in (ex, ey, t))
            seg = np.take_along_axis(cand, j, axis=1)[:, 0]
            # sign from the outward normal of the segment, or of the vertex if the nearest point is one
            normal = self.seg_normal[seg]
            at_start, at_end = tj <= 0.0, tj >= 1.0
            normal[at_start] = self.vertex_normal[seg[at_start]]
            normal[at_end] = self.vertex_normal[(seg[at_end] + 1) % len(self.a)]
            dist = np.hypot(ex, ey)
            out[near] = np.where(ex * normal[:, 0] + ey * normal[:, 1] < 0.0, -dist, dist)
        return out
