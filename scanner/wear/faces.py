"""The unworn faces of each tooth: one direction per face along the flute, placed on each section.

A ground tooth keeps its rake and clearance angles along the whole flute, and
the spec's new faces are parallel to "the current, unworn part" of the faces.
Geometry measures the faces in every section, but where wear eats most of a
short land its fit can land on the worn zone's blurred tail (bench: the land
of a 4f12 chamfered by 0.2 mm of its 0.5 mm read 13.8 deg off, its edge 64 um
off). So per tooth the angles (and face windows) come from the section whose
fit the tooth's profiles support best along the flute, and in every section
each face line is placed on the tooth's own profile at that angle: a face is
the outermost band of the profile along it, since wear and the bends beyond a
face (secondary clearance, flute) all lie inside the body. The edge is where
the two lines meet. On twin scans of worn tools this put every edge within
3 um of truth and every face within 0.31 deg (``bench/bench_wear.py
--rendered``, both heads).

Pure functions; lengths mm, angles degrees.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from scanner.wear.frame import clearance_deg, clearance_dir_from_deg, rake_deg, rake_dir_from_deg

__all__ = ["tooth_faces", "place_faces"]

BAND_MM = 0.003          # half width of the outermost band a face line is placed in (beyond the profile noise)
SKIP_MM = 0.02           # profile points this close to the edge (along the face) are the worn corner


def tooth_faces(teeth: Iterable) -> dict[int, tuple[float, float, float, float]]:
    """Per tooth index: (rake_deg, clearance_deg, rake_window_mm, clearance_window_mm).

    ``teeth``: geometry's ToothFits (or WornTooth-like objects with
    ``edge_xy_mm``, ``rake_dir``, ``clearance_dir``, the windows and a dense
    ``profile_xy_mm``) of all sections; teeth lacking a face or a profile are
    left out. Each face's angle and window are those of the section whose
    fit the tooth's profiles support best: summed over all sections, the most
    profile points in the face's outermost band along it. A true face runs
    along every section, unworn or not; a fit on a chamfer's tail (geometry
    sees no wear where its land fit lands on the chamfer, so its own wear
    measure cannot tell) runs along a short piece of the worn sections only.
    The windows too: that wrong fit also found the secondary clearance along
    the wrong direction (a 0.5 mm window instead of 2.7 mm).
    """
    by: dict[int, list] = {}
    for t in teeth:
        chain = getattr(t, "profile_xy_mm", None)
        if t.edge_xy_mm is not None and t.rake_dir is not None and t.clearance_dir is not None \
                and chain is not None and len(chain) >= 3:
            by.setdefault(t.index, []).append(t)
    out = {}
    for i, ts in by.items():
        best = {}
        for face, angle_of, dir_of, window in (("rake", rake_deg, rake_dir_from_deg, "rake_window_mm"),
                                               ("clearance", clearance_deg, clearance_dir_from_deg,
                                                "clearance_window_mm")):
            other = "clearance_dir" if face == "rake" else "rake_dir"
            cands = [(angle_of(np.asarray(t.edge_xy_mm), np.asarray(getattr(t, f"{face}_dir"))),
                      getattr(t, window) or 0.0) for t in ts]

            def support(angle, reach):
                total = 0
                for t in ts:
                    e = np.asarray(t.edge_xy_mm, float)
                    d = dir_of(e, angle)
                    got = _outer_offset(t.profile_xy_mm, e, d, _out_normal(d, np.asarray(getattr(t, other))),
                                        reach, BAND_MM)
                    total += got[2] if got is not None else 0
                return total

            best[face] = max(cands, key=lambda c: support(*c))
        out[i] = (best["rake"][0], best["clearance"][0], best["rake"][1], best["clearance"][1])
    return out


def _out_normal(d: np.ndarray, other: np.ndarray) -> np.ndarray:
    """The unit normal of a face direction ``d`` pointing out of the body (away from the other face)."""
    n = np.array([-d[1], d[0]])
    return n if n @ other < 0 else -n


def _outer_offset(chain: np.ndarray, edge: np.ndarray, d: np.ndarray, n: np.ndarray, reach_mm: float,
                  band_mm: float) -> tuple[float, float, int] | None:
    """Offset along ``n`` (out of the body) of the outermost band of ``chain`` along ``d`` within
    reach, the robust scatter of the points about it and how many lie within the band."""
    v = chain - edge
    t, b = v @ d, v @ n
    b = b[(t > SKIP_MM) & (t < reach_mm)]
    if len(b) < 5:
        return None
    top = np.percentile(b, 97)  # not the maximum: a stray point (a reflection) may stand out
    band = b[np.abs(b - top) <= band_mm]
    off = float(np.median(band if len(band) else b[[np.argmin(np.abs(b - top))]]))
    on = b[np.abs(b - off) <= 2.0 * band_mm] - off  # never empty: the point nearest the offset is in
    return off, float(1.4826 * np.median(np.abs(on))), int(np.sum(np.abs(on) <= band_mm))


def place_faces(chain_xy_mm: np.ndarray, edge_xy_mm: Sequence[float], rake: float, clearance: float,
                rake_window_mm: float, clearance_window_mm: float, noise_mm: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """(edge, r_f, c_f, scatter) of a tooth whose faces have the angles ``rake``/``clearance``
    (deg), placed on its dense profile ``chain_xy_mm`` (an open chain along the boundary
    through the edge) near the edge ``edge_xy_mm`` geometry recovered; ``scatter``: the larger robust deviation (mm) of
    the profile about the two face lines. None when a face has too few points."""
    edge = np.asarray(edge_xy_mm, float)
    band = max(BAND_MM, 3.0 * noise_mm)
    for _ in range(3):  # the angles are taken from the radial direction at the edge: placed, it moves
        r_f, c_f = rake_dir_from_deg(edge, rake), clearance_dir_from_deg(edge, clearance)
        n_c, n_r = _out_normal(c_f, r_f), _out_normal(r_f, c_f)
        got_c = _outer_offset(chain_xy_mm, edge, c_f, n_c, clearance_window_mm, band)
        got_r = _outer_offset(chain_xy_mm, edge, r_f, n_r, rake_window_mm, band)
        if got_c is None or got_r is None:
            return None
        p_c, p_r = edge + got_c[0] * n_c, edge + got_r[0] * n_r
        s = np.linalg.solve(np.column_stack([c_f, -r_f]), p_r - p_c)
        edge = p_c + s[0] * c_f
    return edge, rake_dir_from_deg(edge, rake), clearance_dir_from_deg(edge, clearance), max(got_c[1], got_r[1])
