"""Standard uncertainties of the measured values (``formats.md``: ``NAME_u`` beside ``NAME``).

Each value's uncertainty is the fit's own (Type A: the scatter of the points
it rests on, how many there are and how far they spread, how far a face is
extended to the edge) combined in quadrature with the method's (Type B: what
the fit cannot see in its residuals -- the stripe's bias next to an edge, the
carry along the helix, the calibration), a floor per kind of value in
:class:`UncertaintyParams`, set from the twin suite's coverage
(``bench/bench_classes.py``) and the calibration's residuals when the scan was
analysed with one. One standard deviation, in the value's unit.

Aggregates (a tooth's median over the sections, the tool's mean over the
teeth) keep the median of their parts' uncertainties
(``scanner.result_format.build_result``) instead of dividing it by the square
root of their number: a tooth's sections share most of their error
(the same face, the same calibration, the same stripe bias), as the bench's
per-class errors show.

Pure functions over the fits; lengths in mm, angles in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from scanner.geometry.edges import FaceFit, ToothFit

__all__ = ["UncertaintyParams", "calibration_floor_mm", "edge_u_mm", "helix_u_deg", "tooth_u", "withhold_beyond_floor"]


@dataclass(frozen=True)
class UncertaintyParams:
    """Type B floors (1 sigma) of each kind of value (see the module's docstring)."""

    angle_floor_deg: float = 0.10      # rake, clearance (a face's direction); wedge gets both faces'
    length_floor_mm: float = 0.002     # edge distance (an edge's radial position)
    helix_floor_deg: float = 0.02
    one_face_along_mm: float = 0.10    # how far beyond its last point, along its one seen face, an edge may
                                       # lie: the line's ends are trimmed in the image (docs/geometry.md,
                                       # "One-face edges"), 0.08-0.09 mm along the land on the bench's classes
    envelope_points_mm: float = 0.012  # an envelope from the outermost points, not an edge (pulled in by
                                       # up to envelope_blur_mm = 0.02: a uniform spread's 1 sigma)
    calibration_mm: float = 0.0        # a point's position from the calibration's residuals (0: the
                                       # scan's own calibration, whose residuals it does not carry)
    # The accuracy every reported value must have (the source papers' floor): a value whose expanded
    # uncertainty (2 u) exceeds it is not reported, with the reason (never a value that may be that wrong).
    withhold_length_mm: float = 0.050
    withhold_angle_deg: float = 1.0


def calibration_floor_mm(residuals: Mapping | None, pixel_mm: float) -> float:
    """A point's 1-sigma position error from a ``regrind-calibration/1`` file's ``residuals``.

    The laser plane's and the axis' rms distances are lengths already; a
    camera's reprojection rms (px) becomes one through the pixel's footprint
    ``pixel_mm``; the worst camera counts (a fused point may rest on it alone).
    """
    if not residuals:
        return 0.0
    reproj = [float(v.get("reprojection_px", 0.0)) for v in residuals.values() if isinstance(v, Mapping)]
    parts = [float(residuals.get("laser_plane_mm", 0.0) or 0.0), float(residuals.get("axis_mm", 0.0) or 0.0),
             (max(reproj) if reproj else 0.0) * pixel_mm]
    return float(math.sqrt(sum(p * p for p in parts)))


def _offset_u_mm(face: FaceFit, bin_mm: float) -> float:
    """1-sigma offset of a face's fitted line at the edge, along its normal.

    The line is pinned at its points' middle, ``t_mid`` from the edge, to the
    scatter of its bin medians (independent, unlike the points of one laser
    line); its direction's uncertainty swings it about there by
    ``t_mid * tan(se)`` at the edge.
    """
    t0, t1 = face.window_mm
    n_bins = max((t1 - t0) / bin_mm, 1.0)
    t_mid = 0.5 * (t0 + t1)
    se = math.radians(min(face.angle_se_deg if math.isfinite(face.angle_se_deg) else 89.0, 89.0))
    return math.hypot(face.sigma_mm / math.sqrt(n_bins), t_mid * math.tan(se))


def edge_u_mm(tf: ToothFit, bin_mm: float, params: UncertaintyParams) -> tuple[float, float] | None:
    """(radial, tangential) 1-sigma of a tooth's recovered edge; None when it has none.

    Two faces: the edge is their lines' intersection, so a shift ``delta`` of
    one line along its normal ``n`` moves the edge along the other face's
    direction ``d`` by ``delta / (n . d)``. One face: along that face by
    :attr:`UncertaintyParams.one_face_along_mm` (or the measured cut-off's spread
    when the edge was extended by it, ``tf.edge_spread_mm``), mostly tangential.
    """
    if tf.edge_xy_mm is None:
        return None
    er = tf.edge_xy_mm / np.linalg.norm(tf.edge_xy_mm)
    et = np.array([-er[1], er[0]])
    if tf.rake is not None and tf.clearance is not None and tf.edge_spread_mm is None:  # the faces' intersection
        shifts = []
        for face, other in ((tf.clearance, tf.rake), (tf.rake, tf.clearance)):
            n = np.array([-face.direction[1], face.direction[0]])
            cos = abs(float(n @ other.direction))
            shifts.append(_offset_u_mm(face, bin_mm) / max(cos, 0.05) * other.direction)
    else:
        # one face: the edge lies on it, beyond its last point by up to the stripe's cut-off
        face = tf.rake if tf.rake is not None else tf.clearance
        along = tf.edge_spread_mm if tf.edge_spread_mm is not None else params.one_face_along_mm
        shifts = [along * face.direction]
    floor2 = params.length_floor_mm ** 2 + params.calibration_mm ** 2
    return tuple(math.sqrt(sum(float(s @ axis) ** 2 for s in shifts) + floor2) for axis in (er, et))


def tooth_u(tf: ToothFit, values: Mapping, bin_mm: float, params: UncertaintyParams) -> dict:
    """``NAME_u`` for a section tooth's values (``values``: the entry's reported ones; null stays null)."""
    e = edge_u_mm(tf, bin_mm, params)
    # rake and clearance are measured from the radial direction at the edge: an edge placed off by an
    # angle turns both by it (their difference, the wedge, not)
    phi_u = math.degrees(e[1] / max(float(np.linalg.norm(tf.edge_xy_mm)), 1e-6)) if e is not None else 0.0
    face_se = {"rake_deg": tf.rake, "clearance_deg": tf.clearance}
    ang = {}
    for k, face in face_se.items():
        se = face.angle_se_deg if face is not None and math.isfinite(face.angle_se_deg) else 0.0
        # the calibration's error tilts a face by about its size over the face's length
        cal = math.degrees(math.atan(params.calibration_mm / max(face.window_mm[1], 1e-3))) if face else 0.0
        ang[k] = math.sqrt(se ** 2 + params.angle_floor_deg ** 2 + cal ** 2)
    out = {"rake_deg_u": math.hypot(ang["rake_deg"], phi_u), "clearance_deg_u": math.hypot(ang["clearance_deg"], phi_u),
           "wedge_deg_u": math.hypot(ang["rake_deg"], ang["clearance_deg"])}
    if e is not None:
        out["edge_distance_mm_u"] = e[0]
        out["edge_angle_deg_u"] = phi_u
    return {k: (out.get(k) if values.get(k[:-2]) is not None else None)
            for k in ("edge_angle_deg_u", "edge_distance_mm_u", "rake_deg_u", "clearance_deg_u", "wedge_deg_u")}


def withhold_beyond_floor(entry: dict, params: UncertaintyParams) -> list[str]:
    """Null (in place) a tooth entry's values whose 2 u exceeds the accuracy floor; why, per value."""
    out = []
    for k in ("edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg"):
        u = entry.get(f"{k}_u")
        floor, unit, scale = ((params.withhold_length_mm, "um", 1000.0) if k.endswith("_mm")
                              else (params.withhold_angle_deg, "deg", 1.0))
        if entry.get(k) is not None and u is not None and 2.0 * u > floor:
            out.append(f"{k.rsplit('_', 1)[0].replace('_', ' ')} not reported: the scan backs it only to "
                       f"+-{2 * u * scale:.{0 if scale > 1 else 2}f} {unit}, the floor is {floor * scale:g} {unit}")
            entry[k] = entry[f"{k}_u"] = None
    return out


def helix_u_deg(rate_rad_per_mm: float, rate_se: float, radius_mm: float, params: UncertaintyParams) -> float:
    """1-sigma of ``atan(R rate)`` from the rate's standard error (NaN: two heights only -> the floor x 5)."""
    if not math.isfinite(rate_se):
        return 5.0 * params.helix_floor_deg
    x = radius_mm * rate_rad_per_mm
    return math.hypot(math.degrees(radius_mm * rate_se / (1.0 + x * x)), params.helix_floor_deg)

