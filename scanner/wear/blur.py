"""The optics' blur at an edge, and the worn corner it hides.

The laser stripe is a few pixels wide; where the lit curve turns at a cutting
edge, the extracted centre line is pulled inside the corner. Measured on the
twin's rendered scans (``docs/wear.md``), a tooth's profile near its edge is the
true boundary with each point replaced by the Gaussian-weighted mean (``sigma_mm``,
by distance in the plane: about the stripe's footprint on the tool, 44-48 um on
``head_1280``) of the boundary around it: it fits a sharp tooth's points to their
noise (rms 1.5-2 um) and a chamfered one's with the same sigma. Left
as it is, the rounding reads as 66-93 um of wear on a sharp tool.

So the corner is not taken as measured: its shape is fitted as a chamfer
``(a, b)`` -- from ``E + a r_f`` to ``E + b c_f``, the unworn faces beyond --
blurred by ``sigma_mm``, and the fitted (unblurred) corner replaces the measured
points next to the edge. A chamfer with a leg below what the noise resolves, or that
explains the points not much better than a sharp corner, is a sharp edge; a worn
corner that a notch (an arc bowed away from E: a chip) explains much better is a notch. Pure
functions; lengths mm, points (N, 2) in the tool frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize_scalar
from scipy.spatial.distance import cdist

__all__ = ["CornerFit", "blur_chain", "fit_sigma", "fit_corner", "restore_corner", "smallest_chamfer_mm"]

_STEP_MM = 0.006   # sampling of model curves for the blur (smooth after it; distances to them are to its segments)


def _resample(chain: np.ndarray, step_mm: float = _STEP_MM) -> np.ndarray:
    seg = np.linalg.norm(np.diff(chain, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, s[-1], max(int(s[-1] / step_mm) + 1, 2))
    return np.stack([np.interp(u, s, chain[:, 0]), np.interp(u, s, chain[:, 1])], axis=1)


def blur_chain(chain_xy_mm: np.ndarray, sigma_mm: float) -> np.ndarray:
    """An open polyline as the optics see it: every point replaced by the Gaussian-weighted
    mean (``sigma_mm``, by distance in the plane) of the curve around it -- an acute corner,
    whose faces are near each other, is pulled in more than an obtuse one. Sampled every
    few um; the ends, within 4 sigma, are left out."""
    dense = _resample(np.asarray(chain_xy_mm, float))
    if sigma_mm <= 0:
        return dense
    w = np.exp(-cdist(dense, dense, "sqeuclidean") / (2.0 * sigma_mm ** 2))
    cut = int(4.0 * sigma_mm / _STEP_MM) + 1
    return ((w @ dense) / w.sum(axis=1)[:, None])[cut:-cut]


def _arc(p0: np.ndarray, p1: np.ndarray, sag_mm: float, towards: np.ndarray, step_mm: float = _STEP_MM) -> np.ndarray:
    """The circular arc from ``p0`` to ``p1`` whose middle stands ``sag_mm`` off the chord,
    towards the point ``towards`` when positive (away from it when negative); the chord when 0."""
    chord = p1 - p0
    length = float(np.linalg.norm(chord))
    if abs(sag_mm) < 1e-7 or length < 1e-9:
        return np.array([p0, p1])
    n = np.array([-chord[1], chord[0]]) / length
    mid = 0.5 * (p0 + p1)
    n = n if (towards - mid) @ n >= 0 else -n
    radius = (0.25 * length ** 2 + sag_mm ** 2) / (2.0 * abs(sag_mm))
    centre = mid + n * (sag_mm - np.sign(sag_mm) * radius)
    u0, u1 = p0 - centre, p1 - centre
    t0, t1 = math.atan2(u0[1], u0[0]), math.atan2(u1[1], u1[0])
    apex = mid + n * sag_mm - centre
    ta = math.atan2(apex[1], apex[0])
    sweep = (t1 - t0) % (2 * math.pi)
    if (ta - t0) % (2 * math.pi) > sweep:   # the apex lies on the other way round
        sweep -= 2 * math.pi
    k = max(int(abs(sweep) * radius / step_mm) + 1, 2)
    t = t0 + np.linspace(0.0, sweep, k + 1)
    return centre + radius * np.stack([np.cos(t), np.sin(t)], axis=1)


def _corner(edge, r_f, c_f, a_mm: float, b_mm: float, reach_mm: float, sag_mm: float = 0.0) -> np.ndarray:
    """Clearance face -> worn corner -> rake face, out to ``reach_mm`` from E. The worn corner
    runs from ``E + b c_f`` to ``E + a r_f``: straight (a chamfer, ``sag_mm = 0``), or a circular
    arc standing ``sag_mm`` off that chord, towards E (a round) or away from it (a chip)."""
    arc = _arc(edge + b_mm * c_f, edge + a_mm * r_f, sag_mm, edge)
    return np.vstack([edge + reach_mm * c_f, arc, edge + reach_mm * r_f])


@dataclass(frozen=True)
class CornerFit:
    """The fitted worn corner: chamfer legs along r_f (``a_mm``) and c_f (``b_mm``), 0 when sharp."""

    a_mm: float
    b_mm: float
    rms_mm: float
    n_points: int
    min_leg_mm: float            # shorter legs than this are not told from a sharp edge
    a_se_mm: float | None = None  # the legs' 1-sigma uncertainty from the fit (None when sharp)
    b_se_mm: float | None = None
    n_departing: int = 0         # points farther than 3 noise from the blurred sharp corner: the wear's evidence
    sag_mm: float = 0.0          # a notch's bow off its chord, away from E (< 0: a chip); 0: a chamfer
    a_read_mm: float | None = None  # the legs as fitted, where a corner response corrected them
    b_read_mm: float | None = None


def _near(points, edge, radius_mm):
    return points[np.linalg.norm(points - edge, axis=1) < radius_mm]


def _distances(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Each point's distance to the polyline ``curve`` (exact, over all its segments: a few
    hundred segments and tens of points, cheaper than a fine resampling and a k-d tree)."""
    p0, d = curve[:-1], np.diff(curve, axis=0)
    rel = points[:, None, :] - p0[None, :, :]
    u = np.clip(np.einsum("ijk,jk->ij", rel, d) / np.maximum(np.einsum("jk,jk->j", d, d), 1e-30), 0.0, 1.0)
    gap = rel - u[:, :, None] * d[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", gap, gap).min(axis=1))


def _residuals(points, edge, r_f, c_f, a, b, sigma, reach, sag=0.0):
    return _distances(points, blur_chain(_corner(edge, r_f, c_f, a, b, reach, sag), sigma))


def fit_sigma(profile_xy_mm: np.ndarray, edge, r_f, c_f, radius_mm: float = 0.3,
              noise_mm: float = 0.002) -> float:
    """The blur a sharp corner at E would need to look like this profile (mm): on a sharp
    tooth, the optics' own; on a worn one, larger."""
    pts = _near(np.asarray(profile_xy_mm, float), edge, radius_mm)
    reach = radius_mm + 0.5

    def cost(s):
        r = _residuals(pts, edge, r_f, c_f, 0.0, 0.0, s, reach)
        return float(np.sum(np.log1p((r / (3.0 * noise_mm)) ** 2)))  # robust: the secondary's bend

    return float(minimize_scalar(cost, bounds=(0.002, 0.2), method="bounded", options={"xatol": 2e-4}).x)


def smallest_chamfer_mm(r_f, c_f, sigma_mm: float, noise_mm: float, sigmas: float = 3.0) -> float:
    """The smallest chamfer (equal legs, mm) whose blurred profile departs from a blurred
    sharp corner by ``sigmas`` times the profile noise somewhere: the least wear the scan
    can tell from a sharp edge."""
    r_f, c_f = np.asarray(r_f, float), np.asarray(c_f, float)
    origin = np.zeros(2)
    reach = 0.5 + 5.0 * sigma_mm
    sharp = blur_chain(_corner(origin, r_f, c_f, 0.0, 0.0, reach), sigma_mm)

    def departs(leg):
        return _distances(blur_chain(_corner(origin, r_f, c_f, leg, leg, reach), sigma_mm), sharp).max() >= \
            sigmas * noise_mm

    lo, hi = 0.0, 0.4
    if not departs(hi):
        return hi
    while hi - lo > 2e-4:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if departs(mid) else (mid, hi)
    return hi


def fit_corner(profile_xy_mm: np.ndarray, edge, r_f, c_f, sigma_mm: float, radius_mm: float = 0.45,
               noise_mm: float = 0.002, min_leg_mm: float = 0.01, sharp_ratio: float = 2.0,
               notch_ratio: float = 1.5) -> CornerFit:
    """The chamfer that, blurred by ``sigma_mm``, best explains the profile within
    ``radius_mm`` of E (robust to the secondary clearance's bend and outliers); legs
    shorter than ``min_leg_mm`` on either face: sharp. A worn corner is then tried as a
    notch (an arc on the chamfer's ends, bowed away from E: ``sag_mm < 0``) and taken
    where its rms is ``notch_ratio`` times smaller than the chamfer's."""
    edge, r_f, c_f = (np.asarray(v, float) for v in (edge, r_f, c_f))
    pts = _near(np.asarray(profile_xy_mm, float), edge, radius_mm)
    reach = radius_mm + 5.0 * sigma_mm
    best = None

    def leg(v: float) -> float:
        # a leg is within the fitted zone: unbounded, a fit wandering off along a face
        # built model chains of 400 mm (32 GB for the blur's distance matrix, or minutes)
        return min(abs(float(v)), radius_mm)

    def robust_cost(p) -> float:   # least_squares' soft_l1 cost, up to its constant factor
        z = (_residuals(pts, edge, r_f, c_f, p[0], p[1], sigma_mm, reach) / (3.0 * noise_mm)) ** 2
        return float(np.sum(np.sqrt(1.0 + z) - 1.0))

    # The fit from the two starts that explain the points best: on the rendered benches the
    # best of five starts' minima is always one of theirs (the corner fits are 80 % of the
    # wear's time, and the paper tool's whole analysis is near its 10 s)
    starts = ((0.03, 0.03), (0.1, 0.1), (0.2, 0.2), (0.08, 0.2), (0.2, 0.08))
    for start in sorted(starts, key=robust_cost)[:2]:
        r = least_squares(lambda p: _residuals(pts, edge, r_f, c_f, leg(p[0]), leg(p[1]), sigma_mm, reach),
                          start, loss="soft_l1", f_scale=3.0 * noise_mm, diff_step=1e-3, x_scale=0.05,
                          xtol=1e-4, ftol=1e-5)  # legs to ~0.01 um: every bench depth the same, half the evaluations
        if best is None or r.cost < best.cost:
            best = r
    a, b = leg(best.x[0]), leg(best.x[1])
    rms = float(np.sqrt(np.mean(best.fun ** 2))) if len(best.fun) else 0.0
    # sharp if the legs are below what the noise lets us tell, or if a sharp corner explains
    # the points nearly as well: the model is not exact and the chain's points share their
    # laser line's error, so a chamfer always fits a little better (on head_1280's sharp
    # teeth the sharp rms is up to 1.8x the chamfer's; on its chamfers at least 2.4x)
    sharp_res = _residuals(pts, edge, r_f, c_f, 0.0, 0.0, sigma_mm, reach)
    sharp_rms = float(np.sqrt(np.mean(sharp_res ** 2))) if len(pts) else 0.0
    departing = int(np.sum(sharp_res > 3.0 * noise_mm))
    if min(a, b) < min_leg_mm or sharp_rms <= sharp_ratio * rms:
        return CornerFit(0.0, 0.0, rms, len(pts), min_leg_mm, n_departing=departing)
    sag = 0.0
    if notch_ratio > 0:
        # A notch (a chip): the worn corner bowed away from E. A chamfer spans it by a chord
        # cut deeper than its ends, its legs 15-27 um too long on the rendered 120 um chip
        # (+12/+24 um of depth). Only a notch is tried: a bow towards E (a round) also fits
        # the blur model's own misfit at a chamfer's corners (head_1280's straight chamfers:
        # rms 1.7-2x smaller, their median depth error 4 um instead of 1), and does not
        # resolve the rendered 40 um round.
        def half_chord(a_: float, b_: float) -> float:
            return 0.5 * float(np.linalg.norm(a_ * r_f - b_ * c_f))

        def notch(p) -> tuple[float, float, float]:
            a_, b_ = leg(p[0]), leg(p[1])   # at most a half circle on its chord
            return a_, b_, -min(abs(float(p[2])), half_chord(a_, b_))

        def notch_residuals(p) -> np.ndarray:
            a_, b_, sag_ = notch(p)
            return _residuals(pts, edge, r_f, c_f, a_, b_, sigma_mm, reach, sag_)

        bowed = None
        for start in (0.25, 0.5):
            r = least_squares(notch_residuals, (a, b, start * half_chord(a, b)), loss="soft_l1", f_scale=3.0 * noise_mm,
                              diff_step=1e-3, x_scale=0.05, xtol=1e-4, ftol=1e-5)
            if bowed is None or r.cost < bowed.cost:
                bowed = r
        a_n, b_n, sag_n = notch(bowed.x)
        rms_n = float(np.sqrt(np.mean(bowed.fun ** 2)))
        # taken where it explains the points clearly better than the chamfer (the rendered
        # chip: 2.4x; straight chamfers: at most 1.06x with a notch)
        if min(a_n, b_n) >= min_leg_mm and rms >= notch_ratio * rms_n:
            a, b, sag, rms, best = a_n, b_n, sag_n, rms_n, bowed
    # Gauss-Newton covariance at the fit (least_squares' jac already carries the robust
    # loss's weights), scaled by the residuals, never below the profile noise. It
    # describes the noise only, not the blur model's misfit: on the rendered twins the
    # keep_* depths' errors are 1-5 times it on chamfers.
    cov = np.linalg.pinv(best.jac.T @ best.jac) * max(rms ** 2, noise_mm ** 2)
    a_se, b_se = (float(np.sqrt(max(v, 0.0))) for v in np.diag(cov)[:2])
    return CornerFit(a, b, rms, len(pts), min_leg_mm, a_se, b_se, departing, sag)


def restore_corner(chain_xy_mm: np.ndarray, edge, r_f, c_f, fit: CornerFit,
                   sigma_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The tooth's chain with its points next to E (within the corner plus 3 sigma, where
    the blur moves them) replaced by the fitted corner: the profile blur-free optics would
    see. Also which of its points are the model's (exact: not to be smoothed as noise)."""
    chain = np.asarray(chain_xy_mm, float)
    edge, r_f, c_f = (np.asarray(v, float) for v in (edge, r_f, c_f))
    zone = max(fit.a_mm, fit.b_mm) + 3.0 * sigma_mm
    d = np.linalg.norm(chain - edge, axis=1)
    k = int(np.argmin(d))
    lo, hi = k, k
    while lo > 0 and d[lo - 1] < zone:
        lo -= 1
    while hi < len(chain) - 1 and d[hi + 1] < zone:
        hi += 1
    model = _corner(edge, r_f, c_f, fit.a_mm, fit.b_mm, zone, fit.sag_mm)
    # the chain's order: does it come from the clearance side (nearer the c_f line) or the rake side?
    before = chain[max(lo - 1, 0)] - edge
    from_clearance = abs(before @ np.array([-c_f[1], c_f[0]])) < abs(before @ np.array([-r_f[1], r_f[0]]))
    out = np.vstack([chain[:lo], model if from_clearance else model[::-1], chain[hi + 1:]])
    is_model = np.zeros(len(out), bool)
    is_model[lo:lo + len(model)] = True
    return out, is_model
