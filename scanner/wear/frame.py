"""One tooth in one section, in the frame of its unworn faces.

Every point near the edge is written ``p = E + x r_f + y c_f`` (oblique
coordinates along the rake face and the land). The new faces of a regrind,
parallel to the unworn ones and offset into the tooth by ``d_r`` (rake) and
``d_c`` (clearance), are then the lines ``y = d_r / sin(beta)`` and
``x = d_c / sin(beta)``, and the new edge ``E'`` is their crossing. The
tooth's *window* is the sharp wedge ``x, y >= 0`` up to the normal of the
rake face at ``L_r`` from E (the straight rake face, to where the flute curve
begins) and the normal of the land at ``L_c`` (land and secondary clearance).

A pair of offsets clears the wear in this section when, going from ``E'``
along each new face to the end of its window, the face runs inside the worn
body (within ``tol_mm``) and, once it leaves the body, does not enter it
again: a new face may run out into the secondary clearance or the flute,
but not across a worn or chipped zone. ``E'`` itself must be inside.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.geometry.edges import oblique_xy
from scanner.wear.polygon import area, clip_convex, last_interval, line_intervals

__all__ = ["ToothSection", "rake_deg", "clearance_deg", "rake_dir_from_deg", "clearance_dir_from_deg"]


def _radial(edge_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    er = edge_xy / np.linalg.norm(edge_xy)
    return er, np.array([-er[1], er[0]])


def rake_deg(edge_xy: np.ndarray, r_f: np.ndarray) -> float:
    """Radial rake (geometry.md): from ``-e_r`` to ``r_f``, positive towards ``-e_t``."""
    er, et = _radial(edge_xy)
    return float(np.degrees(np.arctan2(-r_f @ et, -r_f @ er)))


def clearance_deg(edge_xy: np.ndarray, c_f: np.ndarray) -> float:
    """Clearance (geometry.md): from ``-e_t`` to ``c_f``, positive inwards."""
    er, et = _radial(edge_xy)
    return float(np.degrees(np.arctan2(-c_f @ er, -c_f @ et)))


def rake_dir_from_deg(edge_xy: np.ndarray, rake: float) -> np.ndarray:
    er, et = _radial(edge_xy)
    g = np.radians(rake)
    return -np.cos(g) * er - np.sin(g) * et


def clearance_dir_from_deg(edge_xy: np.ndarray, clearance: float) -> np.ndarray:
    er, et = _radial(edge_xy)
    a = np.radians(clearance)
    return -np.cos(a) * et - np.sin(a) * er


_EXACT_TOL_MM = 1e-4  # a probe riding on a model face must still count as on it


@dataclass
class ToothSection:
    """A tooth's worn profile near its edge, ready for offset queries (all mm)."""

    z_mm: float
    index: int
    edge: np.ndarray
    r_f: np.ndarray
    c_f: np.ndarray
    rake_window_mm: float
    clearance_window_mm: float
    tol_mm: float            # the larger of the two faces' tolerances
    face_tol_mm: dict        # {"rake": mm, "clearance": mm}: a probe this close to the profile is on it
    min_gap_mm: float        # shorter excursions out of the body along a face are noise, not wear
    local: np.ndarray        # worn polygon cropped around the window, tool frame
    window_xy: np.ndarray    # worn polygon inside the window, oblique (x, y)
    sin_beta: float
    corner: object = None    # the fitted worn corner (scanner.wear.blur.CornerFit) when the blur was undone
    min_dip_mm: float = 0.0  # a face dipping less than this between sound stretches is form error, not wear
    exact_edges: np.ndarray | None = None  # edges of ``local`` on the restored corner (a model, no noise)

    @classmethod
    def build(cls, z_mm: float, index: int, profile_xy_mm: np.ndarray, edge: np.ndarray, r_f: np.ndarray,
              c_f: np.ndarray, rake_window_mm: float, clearance_window_mm: float, tol_mm: float,
              min_gap_mm: float = 0.0, sigma_mm: float = 0.0,
              counts: np.ndarray | None = None, min_dip_mm: float = 0.0,
              exact_within_mm: float = 0.0) -> "ToothSection":
        """``sigma_mm``: noise of one profile point; ``counts``: how many points each vertex
        averages (smoothing), so each face's tolerance is 3 sigma / sqrt(its points' count);
        ``min_dip_mm``: see :meth:`stretch`; ``exact_within_mm``: the profile within this
        distance of E is a model (the restored corner), which needs no noise tolerance."""
        edge, r_f, c_f = (np.asarray(v, float) for v in (edge, r_f, c_f))
        r_f, c_f = r_f / np.linalg.norm(r_f), c_f / np.linalg.norm(c_f)
        basis = np.stack([r_f, c_f], axis=1)          # p - E = basis @ (x, y)
        q = oblique_xy(profile_xy_mm, edge, r_f, c_f)
        lr, lc = float(rake_window_mm), float(clearance_window_mm)
        counts = np.ones(len(q)) if counts is None else np.asarray(counts, float)
        near = 0.02  # mm: profile points this close to a face line are that face's samples
        face_tol = {}
        for face, along, across, length in (("rake", q[:, 0], q[:, 1], lr), ("clearance", q[:, 1], q[:, 0], lc)):
            on = (np.abs(across) < near) & (along > 0) & (along < length)
            n = float(np.median(counts[on])) if on.any() else 1.0
            face_tol[face] = max(tol_mm, 3.0 * sigma_mm / np.sqrt(n))
        tol_mm = max(face_tol.values())
        m = cls.margin(tol_mm) * 2 + 0.02
        crop = clip_convex(q, _box(-m, lr + m, -m, lc + m))
        cos_b = float(r_f @ c_f)
        # inside the sharp wedge, up to the normals of the rake face and the land at the
        # window ends ((p - E).r_f <= L_r, (p - E).c_f <= L_c)
        window = clip_convex(crop, [(np.array([-1.0, 0.0]), 0.0), (np.array([0.0, -1.0]), 0.0),
                                    (np.array([1.0, cos_b]), lr), (np.array([cos_b, 1.0]), lc)])
        local = edge + crop @ basis.T
        exact = None
        if exact_within_mm > 0:
            near = np.linalg.norm(local - edge, axis=1) <= exact_within_mm
            exact = near & np.roll(near, -1)
        return cls(z_mm, index, edge, r_f, c_f, lr, lc, tol_mm, face_tol, min_gap_mm, local, window,
                   abs(float(r_f[0] * c_f[1] - r_f[1] * c_f[0])), min_dip_mm=min_dip_mm, exact_edges=exact)

    @staticmethod
    def margin(tol_mm: float) -> float:
        """How far outside the faces a probe line starts (in air on a sound tooth)."""
        return 4.0 * tol_mm + 0.01

    def stretch(self, line: str, depth_mm: float) -> tuple[float, float] | None:
        """The last inside stretch (distances along the face from its window start) of the
        new ``line`` face ("rake" or "clearance") at ``depth_mm``; None if there is none."""
        k = depth_mm / self.sin_beta
        if line == "rake":
            origin, direction, length = self.edge + k * self.c_f, self.r_f, self.rake_window_mm
        else:
            origin, direction, length = self.edge + k * self.r_f, self.c_f, self.clearance_window_mm
        # A probe riding on its measured face needs the noise tolerance; one well inside the
        # body does not, and there a tolerance would only bias where it enters (tol / sin).
        face = self.face_tol_mm[line]
        tol = face * float(np.clip(3.0 - depth_mm / face, 0.0, 1.0)) if face > 0 else 0.0
        # Nor does the restored corner, a model: there a tolerance would let a riding
        # probe enter a chamfer tol / tan(angle) early (keep_length 4-7 um short).
        iv = line_intervals(self.local, origin, direction, self._edge_tol(tol),
                            (-self.margin(self.tol_mm), length))
        if len(iv) > 1:  # bridge gaps between inside stretches that are no departure of the face
            keep = np.r_[True, [self._departs(line, k, g0, g1, tol) for g0, g1 in zip(iv[:-1, 1], iv[1:, 0])]]
            ends = np.r_[np.flatnonzero(keep)[1:] - 1, len(iv) - 1]
            iv = np.stack([iv[keep, 0], iv[ends, 1]], axis=1)
        last = last_interval(iv)
        return None if last is None or last[1] < 0 else (max(last[0], 0.0), last[1])

    def _edge_tol(self, tol: float):
        """``tol`` per edge of ``local``, numerical only on the restored corner's edges."""
        if self.exact_edges is None or tol <= _EXACT_TOL_MM:
            return tol
        return np.where(self.exact_edges, _EXACT_TOL_MM, tol)

    def _departs(self, line: str, k: float, g0: float, g1: float, tol: float) -> bool:
        """Does the gap ``(g0, g1)`` (along the new ``line`` face ``k`` in from the old one)
        between two inside stretches show wear? Not if it is shorter than ``min_gap_mm``, if
        fewer than two profile vertices ``min_gap_mm / 2`` apart along it lie inside the body
        beyond the tolerance (one stray point: the paper head's sharp tooth read 77 um), or
        if none lies deeper than ``min_dip_mm`` below the old face (a straight-fluted 4f20's
        rake face, lit by a few frames at grazing incidence, bows 7 um in over 0.3 mm, 1.7 mm
        from the edge: 2 mm of keep_length on a sharp tool)."""
        if g1 - g0 < self.min_gap_mm:
            return False
        q = self.to_oblique(self.local)
        along, depth = (q[:, 0], q[:, 1] - k) if line == "rake" else (q[:, 1], q[:, 0] - k)
        depth = depth * self.sin_beta
        # the dip: the profile between where the probe leaves it and where it enters again
        # (the vertices nearest those points; not the whole polygon, whose other faces also
        # lie inside the body beyond the gap)
        i0, i1 = sorted(int(np.argmin(np.hypot(along - g, depth))) for g in (g0, g1))
        idx = np.arange(i0, i1 + 1) if i1 - i0 <= len(q) // 2 else np.r_[i1:len(q), 0:i0 + 1]
        a, d = along[idx], depth[idx]
        seen = a[d > tol]
        # how deep the dip is below the old face (a probe further in sees less of a real
        # dip, and must clear it whole)
        return bool(len(seen) >= 2 and np.ptp(seen) >= 0.5 * self.min_gap_mm
                    and d.max() + k * self.sin_beta >= self.min_dip_mm)

    def allowed(self, line: str, depth_mm: float) -> tuple[float, float] | None:
        """On the new ``line`` face at ``depth_mm``: the range of the *other* face's depth
        that puts ``E'`` on this face's last inside stretch within the window."""
        st = self.stretch(line, depth_mm)
        return None if st is None else (st[0] * self.sin_beta, st[1] * self.sin_beta)

    def feasible(self, rake_depth_mm: float, clearance_depth_mm: float) -> bool:
        """Do these offsets leave a sharp new edge free of wear in this section?"""
        r = self.allowed("rake", rake_depth_mm)
        tol = self.tol_mm
        if r is None or not r[0] - tol <= clearance_depth_mm <= r[1] + tol:
            return False
        c = self.allowed("clearance", clearance_depth_mm)
        return c is not None and c[0] - tol <= rake_depth_mm <= c[1] + tol

    def removed_area(self, rake_depth_mm: float, clearance_depth_mm: float) -> float:
        """Cross-section (mm^2) the offsets take off the worn tooth inside the window."""
        x0, y0 = clearance_depth_mm / self.sin_beta, rake_depth_mm / self.sin_beta
        kept = clip_convex(self.window_xy, [(np.array([-1.0, 0.0]), -x0), (np.array([0.0, -1.0]), -y0)])
        return self.sin_beta * (area(self.window_xy) - area(kept))

    def new_edge(self, rake_depth_mm: float, clearance_depth_mm: float) -> np.ndarray:
        """``E'`` in the tool frame."""
        return self.edge + (clearance_depth_mm * self.r_f + rake_depth_mm * self.c_f) / self.sin_beta

    def intact_from_mm(self, face: str) -> float:
        """From E along the unworn ``face`` ("rake"/"clearance"), where it is intact again (the
        start of its last inside stretch in the window; the window's length if none)."""
        st = self.stretch(face, 0.0)
        return (self.rake_window_mm if face == "rake" else self.clearance_window_mm) if st is None else st[0]

    def edge_recession_mm(self) -> float:
        """From E along the wedge bisector to the worn surface (the window's reach if none)."""
        bis = self.r_f + self.c_f
        bis = bis / np.linalg.norm(bis)
        reach = min(self.rake_window_mm, self.clearance_window_mm)
        iv = line_intervals(self.local, self.edge, bis, self.tol_mm, (-self.margin(self.tol_mm), reach))
        return max(float(iv[0, 0]), 0.0) if len(iv) else reach

    def equivalent_radius_mm(self) -> float:
        """The radius of a round edge with this tooth's recession (``recession / (1/sin(beta/2) - 1)``)."""
        half = 0.5 * np.arccos(np.clip(self.r_f @ self.c_f, -1.0, 1.0))
        return self.edge_recession_mm() / (1.0 / np.sin(half) - 1.0)

    def to_oblique(self, p_xy_mm: np.ndarray) -> np.ndarray:
        """Tool-frame points (N, 2) to (x along r_f, y along c_f): :func:`oblique_xy`."""
        return oblique_xy(p_xy_mm, self.edge, self.r_f, self.c_f)


def _box(x0: float, x1: float, y0: float, y1: float) -> list[tuple[np.ndarray, float]]:
    return [(np.array([-1.0, 0.0]), -x0), (np.array([1.0, 0.0]), x1),
            (np.array([0.0, -1.0]), -y0), (np.array([0.0, 1.0]), y1)]

