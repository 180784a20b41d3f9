"""The unworn faces of each tooth: one direction per face along the flute, placed on each section.

A ground tooth keeps its rake and clearance angles along the whole flute, and
the spec's new faces are parallel to "the current, unworn part" of the faces.
Geometry measures the faces in every section, but where wear eats most of a
short land its fit can land on the worn zone's blurred tail (bench: the land
of a 4f12 chamfered by 0.2 mm of its 0.5 mm read 13.8 deg off, its edge 64 um
off). So per tooth the angles (and face windows) come from its sharpest sections (least wear
next to the edge), and in every section each face line is placed on the
tooth's own profile at that angle: a face is the outermost band of the
profile along it, since wear and the bends beyond a face (secondary
clearance, flute) all lie inside the body. The edge is where the two lines
meet. On twin scans of worn tools this put every edge within 3 um of truth
and every face within 0.5 deg (``bench/bench_wear.py --rendered``).

Pure functions; lengths mm, angles degrees.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from scanner.wear.frame import clearance_deg, clearance_dir_from_deg, rake_deg, rake_dir_from_deg

__all__ = ["tooth_faces", "place_faces"]

SHARP_SPREAD_MM = 0.03   # sections whose wear next to the edge is this close to the tooth's least are "sharpest"
BAND_MM = 0.003          # half width of the outermost band a face line is placed in (beyond the profile noise)
SKIP_MM = 0.02           # profile points this close to the edge (along the face) are the worn corner


def tooth_faces(teeth: Iterable) -> dict[int, tuple[float, float, float, float]]:
    """Per tooth index: (rake_deg, clearance_deg, rake_window_mm, clearance_window_mm),
    medians over its sharpest sections.

    ``teeth``: geometry's ToothFits (or WornTooth-like objects with
    ``edge_xy_mm``, ``rake_dir``, ``clearance_dir``, the windows and
    optionally ``worn_mm``) of all sections; teeth lacking a face are left
    out. The windows too: a land fitted on the worn zone's tail also found
    the secondary clearance along the wrong direction (a 0.5 mm window
    instead of 2.7 mm, the removed areas a third short).
    """
    by: dict[int, list] = {}
    for t in teeth:
        if t.edge_xy_mm is not None and t.rake_dir is not None and t.clearance_dir is not None:
            by.setdefault(t.index, []).append(t)
    out = {}
    for i, ts in by.items():
        worn = np.array([getattr(t, "worn_mm", 0.0) for t in ts])
        sharp = [t for t, w in zip(ts, worn) if w <= worn.min() + SHARP_SPREAD_MM]
        out[i] = (float(np.median([rake_deg(np.asarray(t.edge_xy_mm), np.asarray(t.rake_dir)) for t in sharp])),
                  float(np.median([clearance_deg(np.asarray(t.edge_xy_mm), np.asarray(t.clearance_dir))
                                   for t in sharp])),
                  float(np.median([t.rake_window_mm or 0.0 for t in sharp])),
                  float(np.median([t.clearance_window_mm or 0.0 for t in sharp])))
    return out


def _outer_offset(chain: np.ndarray, edge: np.ndarray, d: np.ndarray, n: np.ndarray, reach_mm: float,
                  band_mm: float) -> tuple[float, float] | None:
    """Offset along ``n`` (out of the body) of the outermost band of ``chain`` along ``d`` within
    reach, and the robust scatter of the band's points about it."""
    v = chain - edge
    t, b = v @ d, v @ n
    b = b[(t > SKIP_MM) & (t < reach_mm)]
    if len(b) < 5:
        return None
    top = np.percentile(b, 97)  # not the maximum: a stray point (a reflection) may stand out
    off = float(np.median(b[np.abs(b - top) <= band_mm]))
    on = b[np.abs(b - off) <= 2.0 * band_mm] - off
    return off, float(1.4826 * np.median(np.abs(on)))


def place_faces(chain_xy_mm: np.ndarray, edge_xy_mm: Sequence[float], rake: float, clearance: float,
                rake_window_mm: float, clearance_window_mm: float, noise_mm: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """(edge, r_f, c_f, scatter) of a tooth whose faces have the angles ``rake``/``clearance``
    (deg), placed on its dense profile ``chain_xy_mm`` (flute -> edge -> clearance) near the
    edge ``edge_xy_mm`` geometry recovered; ``scatter``: the larger robust deviation (mm) of
    the profile about the two face lines. None when a face has too few points."""
    edge = np.asarray(edge_xy_mm, float)
    band = max(BAND_MM, 3.0 * noise_mm)
    for _ in range(3):  # the angles are taken from the radial direction at the edge: placed, it moves
        r_f, c_f = rake_dir_from_deg(edge, rake), clearance_dir_from_deg(edge, clearance)
        # normals out of the body: away from the other face
        n_c = np.array([-c_f[1], c_f[0]])
        n_c = n_c if n_c @ r_f < 0 else -n_c
        n_r = np.array([-r_f[1], r_f[0]])
        n_r = n_r if n_r @ c_f < 0 else -n_r
        got_c = _outer_offset(chain_xy_mm, edge, c_f, n_c, clearance_window_mm, band)
        got_r = _outer_offset(chain_xy_mm, edge, r_f, n_r, rake_window_mm, band)
        if got_c is None or got_r is None:
            return None
        p_c, p_r = edge + got_c[0] * n_c, edge + got_r[0] * n_r
        s = np.linalg.solve(np.column_stack([c_f, -r_f]), p_r - p_c)
        edge = p_c + s[0] * c_f
    return edge, rake_dir_from_deg(edge, rake), clearance_dir_from_deg(edge, clearance), max(got_c[1], got_r[1])
