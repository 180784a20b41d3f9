"""Edge recovery: fit the rake and clearance faces of one tooth, extend them to the sharp edge.

The reference paper's procedure: find where the profile turns sharply, drop
the points next to that corner, fit each face run with a B-spline and extend
neighbouring fits until they intersect -- the recovered sharp edge. Here the
face points come from the section and its neighbouring heights carried along
the helix (``CloudIndex.gather``), so a steep face that spans less than one
laser step still gets enough points.

Face directions are written as one angle ``psi`` measured at the edge from
``-e_t`` turning inwards (towards ``-e_r``): the clearance face has
``psi = alpha``, the rake face ``psi = 90 - gamma``, the wedge is their
difference (``geometry.md``: ``alpha + beta + gamma = 90``).

Pure functions over numpy arrays; lengths in mm, angles in degrees unless
``_rad``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_splrep

__all__ = ["EdgeParams", "FaceFit", "ToothFit", "fit_tooth", "psi_deg", "oblique_xy"]


@dataclass(frozen=True)
class EdgeParams:
    """Tuning of the edge recovery (defaults suit 6-25 mm end mills at 0.5-2 degree steps)."""

    corner_gap_mm: float = 0.03        # points this close to the edge are dropped (the corner zone) ...
    edge_blur_spacings: float = 1.0    # ... and at least this many line point spacings (stripe cut off)
    bias_spacings: float = 3.0         # a face bending slightly this close to the gap: the stripe's bias there
    max_bias_bend_deg: float = 6.0     # (a land meets its secondary clearance at a sharper bend)
    min_wear_bend_deg: float = 20.0    # a sharper bend within worn_zone_mm of a face's start is wear
                                       # there, not the face's end (secondaries: 10-15 deg more than lands)
    worn_zone_mm: float = 0.3          # (a chamfer's leg on the land: up to 0.2 mm on the twins)
    max_angle_se_deg: float = 0.35     # a face whose direction is more uncertain than this is not reported
    min_angle_span_gaps: float = 2.5   # ... nor one spread over fewer corner zones (~ pixel footprints): its
                                       # bin scatter promises too much (2f6 land: +-0.18 deg, 0.85-1.05 off)
    max_gap_mm: float = 0.2            # a wider corner zone than this: the faces are not resolved at the edge
    min_face_points: int = 4           # fewer points on a face: the face is not observable
    min_face_span_mm: float = 0.06     # face points must spread at least this far along the face
    misfit_noise_ratio: float = 4.0    # a face's scatter up to this many times the points' noise is theirs: clean
                                       # faces 1.1-3x; a partial turn's rough helix rate smears a rake face to 6-9.5x
                                       # (0.35 deg off), other faces' or heights' points 10-24x (up to 4.7 deg off)
    spline_degree: int = 1             # faces of a ground tool are planes; a cubic's end tangent is ~4x noisier
    iterations: int = 4
    straightness_sigmas: float = 4.0   # a bend must improve the fit by this many standard deviations
    min_bend_deg: float = 3.0          # ... and turn the face by at least this much to end it
    min_window_mm: float = 0.08
    min_sag_mm: float = 0.002          # floor of the bin scatter when judging a bend
    bin_mm: float = 0.02               # straightness is judged on bin medians of this length along the face
    max_extrapolation_mm: float = 0.02  # a face extended to the edge must place it this well (else: not seen)
    max_land_deg: float = 20.0         # the steepest primary clearance a land may have (lands 4-15 deg, secondaries
                                       # steeper): bounds how far a worn edge lies outside the outermost point
    max_worn_land_mm: float = 1.2      # a clearance face straight this far from a worn corner is the secondary:
                                       # the land left between is shorter than min_window_mm (short-lands twin:
                                       # 2.1 mm runs read 16.8 deg for an 8 deg land, the edge 0.33 mm off)
    profile_slice_mm: float = 0.5      # the dense profile for wear is gathered only from the slices (this long
    profile_change_mm: float = 0.04    # in z) whose edge is not this much sharper than the section's
    profile_near_mm: float = 0.3       # (closest approach of their points to the edge, looked for this near)


_NAMES = {"c": "clearance", "r": "rake"}


@dataclass
class FaceFit:
    """One face near the edge: a B-spline of the offset ``b(t)`` along a frame leaving the edge.

    ``origin`` + ``t * u`` + ``b(t) * n`` traces the face; ``direction`` is
    its unit tangent at the recovered edge, pointing away from the edge.
    ``window_mm`` = (first, last) distance from the edge of the points used.
    """

    origin: np.ndarray
    u: np.ndarray
    n: np.ndarray
    spline: object
    window_mm: tuple[float, float]
    n_points: int
    sigma_mm: float
    angle_se_deg: float                # standard error of the face's direction (from its bin medians)
    direction: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def point(self, t: float) -> np.ndarray:
        return self.origin + t * self.u + float(self.spline(t)) * self.n

    def tangent(self, t: float) -> np.ndarray:
        v = self.u + float(self.spline(t, 1)) * self.n
        return v / np.linalg.norm(v)


@dataclass
class ToothFit:
    """The recovered edge of one tooth in one section (consumed by geometry and wear).

    ``rake_dir`` is ``r_f`` (unit, leaving the edge inwards along the rake
    face), ``clearance_dir`` is ``c_f``; either is None when that face was not
    observable. ``rake_window_mm``: length from the edge of the straight rake
    face found and fitted; ``clearance_window_mm``: length from the edge along
    c_f over the land and the secondary clearance's straight run (0 when not
    observable). ``values`` holds the contract's per-tooth values (None
    where not measurable) and ``reasons`` why a value is missing.
    """

    index: int
    edge_xy_mm: np.ndarray | None
    rake_dir: np.ndarray | None
    clearance_dir: np.ndarray | None
    rake_window_mm: float
    clearance_window_mm: float
    n_rake_points: int
    n_clearance_points: int
    values: dict
    reasons: list[str] = field(default_factory=list)
    worn_mm: float = 0.0               # how far from the edge the faces leave their lines (0: sharp)
    corner_mm: float = 0.0             # points this close to the edge were left out (blurred stripe)
    outermost_xy_mm: np.ndarray | None = None  # the outermost measured point near the edge (where the fit began)
    profile_xy_mm: np.ndarray | None = None  # the tooth's dense profile, in order along its boundary
    edge_spread_mm: float | None = None  # 1 sigma along its face of a one-face edge placed beyond its points
    rake: FaceFit | None = None
    clearance: FaceFit | None = None


def psi_deg(direction: np.ndarray, edge_xy: np.ndarray) -> float:
    """Angle of a face direction at the edge, from ``-e_t`` turning towards ``-e_r`` (degrees)."""
    er = edge_xy / np.linalg.norm(edge_xy)
    et = np.array([-er[1], er[0]])
    return float(np.degrees(np.arctan2(-direction @ er, -direction @ et)))


def _binned(t: np.ndarray, b: np.ndarray, t0: float, t1: float, width_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean position and median offset per bin of ``width_mm`` along the face (bins with points only).

    Points carried from one laser line share that line's error, so the
    points are far from independent; bin medians are, nearly, and their
    scatter shows the real noise of the face.
    """
    m = (t >= t0) & (t <= t1)
    if not m.any():
        return np.zeros(0), np.zeros(0)
    idx = ((t[m] - t0) / width_mm).astype(int)
    bins, inv, counts = np.unique(idx, return_inverse=True, return_counts=True)
    tc = np.bincount(inv, weights=t[m]) / counts
    order = np.lexsort((b[m], inv))  # by bin, then by offset: each bin's middle element is its median
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    bs = b[m][order]
    med = 0.5 * (bs[starts + (counts - 1) // 2] + bs[starts + counts // 2])
    return tc, med


def _hinge(tt: np.ndarray, bb: np.ndarray, taus: np.ndarray) -> tuple[float, float, float, float]:
    """Best hinged line ``c0 + c1 t + c2 max(t - tau, 0)`` over ``taus``: (rss, tau, c2, rss of the plain line).

    All hinges at once from their normal equations.
    """
    h = np.maximum(tt[None, :] - taus[:, None], 0.0)                      # (T, n)
    one, t1 = np.ones_like(tt), tt
    G = np.empty((len(taus), 3, 3))
    G[:, 0, 0], G[:, 0, 1], G[:, 1, 1] = len(tt), t1.sum(), (t1 * t1).sum()
    G[:, 0, 2] = G[:, 2, 0] = h.sum(axis=1)
    G[:, 1, 2] = G[:, 2, 1] = h @ t1
    G[:, 2, 2] = (h * h).sum(axis=1)
    G[:, 1, 0] = G[:, 0, 1]
    g = np.stack([np.full(len(taus), bb.sum()), np.full(len(taus), t1 @ bb), h @ bb], axis=1)
    ok = np.abs(np.linalg.det(G)) > 1e-18
    if not ok.any():
        return np.inf, None, 0.0, np.inf
    coef = np.linalg.solve(G[ok], g[ok][..., None])[..., 0]
    rss = bb @ bb - np.einsum("ij,ij->i", coef, g[ok])
    k = int(np.argmin(rss))
    A1 = np.column_stack([one, t1])
    r1 = bb - A1 @ np.linalg.lstsq(A1, bb, rcond=None)[0]
    return float(max(rss[k], 0.0)), float(taus[ok][k]), float(coef[k, 2]), float(r1 @ r1)


def _straight_window(t: np.ndarray, b: np.ndarray, t0: float, t_max: float, params: EdgeParams,
                     bias_mm: float = 0.0, corner_mm: float = 0.0) -> tuple[float, float]:
    """The straight run [S, W] of a face within [t0, t_max], judged on bin medians.

    Top-down: the hinged line (straight, then bent) that best fits the run;
    when the bend is significant and at least ``min_bend_deg``, the run is
    cut at the hinge and tried again. A slight bend (below
    ``max_bias_bend_deg``) within ``bias_mm`` of the run's start is the
    stripe's bias next to the edge (cut off by the edge, blurred by the
    camera): the run then starts there; so it does after any bend closer to
    the start than ``min_window_mm``, too short a run to be a face. A turn
    sharper than ``min_wear_bend_deg`` within ``worn_zone_mm`` is a worn corner's:
    the run starts ``corner_mm`` past it. Any other hinge ends
    the run -- the land at the secondary clearance, the rake face where the
    flute curve begins -- ``corner_mm`` before it: the stripe's blur rounds
    that bend too, and a land's last blurred points tilt a short land's fit
    by a degree.
    """
    tc, bc = _binned(t, b, t0, t_max, params.bin_mm)
    start, end = float(t0), float(t_max)
    for _ in range(8):
        lo = start + params.min_window_mm
        m = (tc >= start) & (tc <= end)
        if m.sum() < 5 or end - lo < params.min_window_mm:
            break
        tt, bb = tc[m], bc[m]
        rss, tau, bend, rss1 = _hinge(tt, bb, np.linspace(min(lo, start + 0.5 * bias_mm), tt.max() - 0.5 * params.min_window_mm, 24))
        sigma2 = max(rss / max(len(tt) - 3, 1), (0.5 * params.min_sag_mm) ** 2)
        turn = abs(np.degrees(np.arctan(bend)))
        if tau is None or rss1 - rss <= params.straightness_sigmas ** 2 * sigma2 or turn < params.min_bend_deg:
            break
        # Next to the edge a bend is the stripe's bias if slight, or if the run before it is
        # too short to be a face at all: one biased bin there makes a steep first piece (a
        # demo tooth's 6 um at 0.04 mm bent its rake face by 9.7 deg, ending it at 0.11 mm)
        if tau - start < bias_mm and (turn < params.max_bias_bend_deg or tau - start < params.min_window_mm):
            start = tau
        elif tau - start < params.worn_zone_mm and turn > params.min_wear_bend_deg:
            # a sharp turn soon after the start is a worn corner's (a chamfer leaves the land at
            # 25-40 deg), not the face's end: ended there, a tooth 1 mm into its chamfer had its
            # land fitted on the chamfer and its edge placed 76 um in. The run starts a corner
            # zone past it: the stripe's blur rounds that turn too
            start = tau + corner_mm
        else:
            end = max(tau - corner_mm, start + params.min_window_mm)
    return start, end


def _line_fit(t: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``b = c0 + c1 t`` refitted once without > 3-sigma outliers; (c0, c1, robust sigma)."""
    keep = np.ones(len(t), bool)
    for _ in range(2):
        c1, c0 = np.polyfit(t[keep], b[keep], 1)
        res = b - (c0 + c1 * t)
        sigma = float(1.4826 * np.median(np.abs(res[keep])) + 1e-9)
        new = np.abs(res) <= 3.0 * sigma
        if new.sum() < 2 or (new == keep).all():
            break
        keep = new
    return float(c0), float(c1), sigma


def _slope_se_deg(t: np.ndarray, b: np.ndarray, bin_mm: float, sigma0: float) -> float:
    """Standard error of a face's direction (deg), from the scatter of its bin medians.

    Bins rather than points: the points carried from one laser line share
    its error, so the points' own scatter would promise far too much.
    """
    tc, bc = _binned(t, b, float(t.min()), float(t.max()), bin_mm)
    if len(tc) < 4:  # a few clusters (straight flutes): fine if each holds many points, else unknown
        return 0.0 if len(tc) >= 2 and np.ptp(tc) > 0 and len(t) >= 10 * len(tc) else float("inf")
    c1, c0 = np.polyfit(tc, bc, 1)
    res = bc - (c0 + c1 * tc)
    sigma = max(float(np.sqrt(res @ res / (len(tc) - 2))), 0.3 * sigma0)
    return float(np.degrees(sigma / np.sqrt(np.sum((tc - tc.mean()) ** 2))))


def _tls(p: np.ndarray, sigma0: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Total-least-squares line through points, refitted without > 3-sigma outliers.

    Returns (centroid, unit direction, robust sigma of the distances).
    """
    keep = np.ones(len(p), bool)
    for _ in range(3):
        c = p[keep].mean(axis=0)
        d = np.linalg.svd(p[keep] - c, full_matrices=False)[2][0]
        r = (p - c) @ np.array([-d[1], d[0]])
        sigma = float(1.4826 * np.median(np.abs(r[keep])) + 1e-9)
        new = np.abs(r) <= 3.0 * max(sigma, 0.5 * sigma0)
        along = (p - c) @ d
        # Outliers lie off the line, not along most of it: on clustered points (one
        # cluster per laser line, straight flutes) the robust sigma of one cluster
        # would otherwise shed the others and leave that cluster's own direction.
        if new.sum() < 2 or (new == keep).all() or np.ptp(along[new]) < 0.5 * np.ptp(along):
            break
        keep = new
    return c, d, sigma


def _intersect_lines(p1, d1, p2, d2) -> np.ndarray | None:
    A = np.column_stack([d1, -d2])
    if abs(np.linalg.det(A)) < 1e-9:
        return None
    s = np.linalg.solve(A, p2 - p1)
    return p1 + s[0] * d1


def _spline_face(t: np.ndarray, b: np.ndarray, sigma: float, origin, u, degree: int) -> object:
    """Smoothing B-spline ``b(t)``; the smoothing target is the chi-square bound of the point noise."""
    order = np.argsort(t)
    t, b = t[order], b[order]
    keep = np.concatenate([[True], np.diff(t) > 1e-9])  # the spline wants strictly increasing t
    t, b = t[keep], b[keep]
    m = len(t)
    k = min(degree, m - 1)
    s = m + 3.0 * np.sqrt(2.0 * m)
    return make_splrep(t, b, w=np.full(m, 1.0 / max(sigma, 1e-6)), k=k, s=s)


def _spread_window(dist: np.ndarray, start_mm: float, reach_mm: float, span_mm: float) -> float:
    """The smallest window >= ``start_mm`` whose points spread over ``span_mm`` (sparse data), within reach."""
    d = np.sort(dist[dist <= reach_mm])
    if not len(d):
        return start_mm
    far = d[d >= d[0] + span_mm]
    return float(min(max(start_mm, far[0] if len(far) else d[-1]), reach_mm))


def fit_tooth(q_xy_mm: np.ndarray, key_rad: np.ndarray, coarse_edge_xy_mm: np.ndarray,
              reach_clearance_mm: float, reach_rake_mm: float, noise_mm: float, spacing_mm: float = 0.0,
              index: int = 0, params: EdgeParams = EdgeParams(), dz_mm: np.ndarray | None = None) -> ToothFit:
    """Recover one tooth's sharp edge from the points near it.

    ``q_xy_mm`` (M, 2) are the points of the section (and carried neighbours)
    around the tooth; ``key_rad`` (M,) their order along the profile: the
    sheet direction each was lit from (axis angle, carried along the helix
    like the point). Ordered so, the points before the edge are the clearance
    side and those after it the rake side -- no guessing which face a point
    is on. ``coarse_edge_xy_mm`` is the edge as the section points show it;
    faces are looked for up to ``reach_*_mm`` from the edge. ``noise_mm`` is
    the point noise, ``spacing_mm`` the spacing of points along a laser line
    (about one pixel's footprint): next to an edge the stripe is cut off and
    its centre biased over a few pixels, so those points are left out too.
    ``dz_mm`` (M,): each point's height above the section, if carried; the
    tooth's dense profile then leaves out the heights where the tooth is
    less worn (:func:`wear_slices`).
    """
    sigma0 = max(float(noise_mm) if np.isfinite(noise_mm) else 0.005, 0.0005)
    e0 = np.asarray(coarse_edge_xy_mm, float)
    reach = {"c": float(reach_clearance_mm), "r": float(reach_rake_mm)}
    near = np.linalg.norm(q_xy_mm - e0, axis=1) <= 1.2 * max(reach.values())
    q, key = q_xy_mm[near], np.asarray(key_rad)[near]
    dz = np.asarray(dz_mm)[near] if dz_mm is not None else None
    close = np.linalg.norm(q - e0, axis=1) <= 0.5 * reach["c"]
    if not close.any():
        return _finish(index, q, e0, {}, {}, {}, sigma0, params, ["no points near the edge (shadow?)"],
                       key=(key - key[0] + np.pi) % (2 * np.pi) if len(key) else key)
    # The sharp edge is the outermost point near the coarse edge (the land rises towards it).
    k = np.flatnonzero(close)[np.argmax(np.hypot(*q[close].T))]
    corner = q[k].copy()
    rel = (key - key[k] + np.pi) % (2 * np.pi) - np.pi
    side = {"c": rel < 0, "r": rel > 0}
    spacing = spacing_mm if np.isfinite(spacing_mm) else 0.0
    gap = max(params.corner_gap_mm, 3 * sigma0, params.edge_blur_spacings * spacing)
    bias = params.bias_spacings * spacing
    if gap > params.max_gap_mm:
        return _finish(index, q, e0, {}, {}, {}, sigma0, params,
                       [f"laser line points {spacing_mm:.3f} mm apart are too coarse to resolve the faces next "
                        f"to the edge ({gap:.2f} mm left out, at most {params.max_gap_mm:g})"],
                       key=(key - key[0] + np.pi) % (2 * np.pi) if len(key) else key)
    unseen: dict[str, str] = {}  # why a face was not fitted, where more is known than "too few points"
    edge, window, start, lines = _iterate(q, side, corner, gap, bias, reach, sigma0, params, ("c", "r"))
    # A face is extended from its points to the edge, and its direction's
    # uncertainty grows into the edge's position over that stretch.
    # Past max_extrapolation_mm it does not place the edge: typically a positive
    # rake the sheet does not light, whose flute bottom is lit -- a short
    # curved piece, not the face. The other face is then refitted from the
    # outermost point, as when only it is seen.
    if len(lines) == 2:
        for f in ("r", "c"):
            m, t, b = _face_points(q, edge, side[f], lines[f], start[f], window[f], sigma0, params.bin_mm)
            span = float(np.ptp(t[m])) if m.any() else 0.0
            if m.sum() < params.min_face_points or span < params.min_face_span_mm:
                unseen[f] = f"{_NAMES[f]} face has too few well-spread points ({int(m.sum())} over {span:.3f} mm)"
            else:
                # the fitted line pivots about its centroid: that far from the edge
                # its direction's uncertainty moves the edge
                se = _slope_se_deg(t[m], b[m], params.bin_mm, sigma0)
                err = float(t[m].mean()) * np.tan(np.radians(min(se, 89.0)))  # se is inf when unknown
                if err > params.max_extrapolation_mm:
                    unseen[f] = (f"{_NAMES[f]} face not seen next to the edge (nearest points {t[m].min():.2f} mm "
                                 f"away, too few or scattered to extend to it: +-{1000 * err:.0f} um)")
            if f in unseen:
                other = "c" if f == "r" else "r"
                edge, window, start, lines = _iterate(q, side, corner, gap, bias, reach, sigma0, params, (other,))
                break
    return _finish(index, q, edge, side, window, start, sigma0, params, [], lines, corner, rel, gap,
                   reach["c"], unseen, dz)


def _iterate(q, side, corner, gap, bias, reach, sigma0, params, faces):
    """Fit the faces ``faces`` by turns, the edge moved to their intersection: (edge, window, start, lines)."""
    edge = corner.copy()
    window: dict[str, float] = {}
    straight: dict[str, float] = {}
    start = {"c": gap, "r": gap}  # where each face's straight run begins: past the corner gap and any wear
    lines: dict[str, tuple] = {}
    band_mm = max(12.0 * sigma0, 0.05)  # how far from a face's line its points may lie
    for _ in range(params.iterations):
        prev, lines = lines, {}
        v = q - edge
        dist = np.linalg.norm(v, axis=1)
        for f in faces:
            if f in prev:
                c, d, s = prev[f]
                n = np.array([-d[1], d[0]])
                t, b = v @ d, (q - c) @ n
                # A worn zone (chamfer, rounding, chip) next to the edge leaves the
                # face's line: the run starts past the last point that does, and
                # past the stripe's blur there. (A chamfer lies on the rake side of
                # the outermost point; a rounding reaches onto the land too.)
                # The land's window ends in the bend to the secondary, so there a
                # worn zone ends at the first stretch of points on the line; the
                # rake face's may hold such stretches (a chip's floor), so
                # there any point off the line within half the window counts.
                near_edge = side[f] & (t >= gap) & (t < 0.5 * window[f]) & (np.abs(b) < 0.5 * window[f])
                # The land's, never before where the last pass found its straight run to start:
                # its line, fitted on a chamfer as well, is close to the chamfer's points, which
                # then do not count as off it (1 mm into a 100/150 um chamfer, 0.05 mm of land
                # was left: not seen)
                start[f] = max(_worn_end(t[near_edge], np.abs(b[near_edge]) > max(5.0 * s, 3.0 * sigma0), gap,
                                         params.bin_mm, 0.5 * window[f] if f == "r" else max(gap, bias)),
                               start[f] if f == "c" else gap)
                # Near the previous line only: carried points of another face (a helix
                # carries rake points to sheet angles before the edge) or a false
                # reflection must not tilt it. The rake face's own scatter can be
                # wider (a partial turn's rough helix rate smears it): 4 sigma of it.
                cand = side[f] & (t >= start[f]) & (np.abs(b) <= (band_mm if f == "c" else max(band_mm, 4.0 * s)))
                pos = t
            else:
                # First look where no wear reaches: the worn zone of a tooth lies on
                # the rake side of the outermost point, so the rake face is first
                # fitted away from the edge; the land may be short, so the
                # clearance face is first fitted close to it.
                cand = side[f] & (dist >= (max(gap, 0.15 * reach[f]) if f == "r" else gap))
                pos = dist
            # At first part of the reach; then as far as the face was found
            # straight -- but always far enough to hold well-spread points.
            spread = _spread_window(pos[cand], 0.0, reach[f], 2 * params.min_face_span_mm)
            window[f] = max(straight.get(f, (0.5 if f == "r" else 0.1) * reach[f]), spread)
            m = cand & (pos <= window[f])
            if m.sum() < 2 or np.ptp(pos[m]) < params.min_face_span_mm:
                continue
            c, d, s = _tls(q[m], sigma0)
            if d @ (c - edge) < 0:
                d = -d
            lines[f] = (c, d, s)
            # where the face stops being straight, judged on a band wide enough to see it bend
            n = np.array([-d[1], d[0]])
            t, b = v @ d, (q - c) @ n
            band = side[f] & (np.abs(b) <= band_mm) & (t >= start[f]) & (t <= reach[f])
            start[f], straight[f] = _straight_window(t[band], b[band], start[f], reach[f], params, bias, gap)
        if "c" in lines and "r" in lines:
            e = _intersect_lines(lines["c"][0], lines["c"][1], lines["r"][0], lines["r"][1])
            if e is not None and np.linalg.norm(e - corner) < 0.5 * reach["c"]:
                edge = e
    return edge, window, start, lines


def _worn_end(t: np.ndarray, off: np.ndarray, gap_mm: float, bin_mm: float, stretch_mm: float) -> float:
    """Where a worn zone next to the edge ends: ``gap_mm`` past the last point ``off`` its face's line
    in the bins, from the corner gap outwards, where most points are off it -- until a stretch
    of ``stretch_mm`` is on the line.

    A face is worn from the edge on (a chamfer, a rounding, a chip), the stripe
    blurred at each bend of it; points leaving the line beyond such a stretch
    (the bend to the secondary clearance, a reflection) are not wear.
    """
    if not len(t):
        return gap_mm
    idx = ((t - gap_mm) // bin_mm).astype(int)
    n_bins = int(idx.max()) + 1
    total = np.bincount(idx, minlength=n_bins)
    worn = np.flatnonzero(np.bincount(idx, weights=off.astype(float), minlength=n_bins) > 0.5 * total)
    if not len(worn):
        return gap_mm
    apart = np.diff(np.r_[-1, worn]) * bin_mm > stretch_mm
    if apart[0]:
        return gap_mm
    last = worn[:np.argmax(apart)][-1] if apart.any() else worn[-1]
    return float(t[off & (idx <= last)].max() + gap_mm)  # a worn bin holds points off the line


def _face_points(q, edge, on_side, line, start_mm, window_mm, sigma0, bin_mm):
    """The points of one face's straight run about its line: (mask, t along it from the edge, offset b).

    The run's end is a bin centre (``_straight_window``), so the points of
    that last bin, up to half a bin beyond it, belong to the run.
    """
    c, d, s = line
    n = np.array([-d[1], d[0]])
    v = q - edge
    t, b = v @ d, v @ n
    b0 = (c - edge) @ n
    m = on_side & (t >= start_mm) & (t <= window_mm + 0.5 * bin_mm) & (np.abs(b - b0) <= max(4.0 * s, 3.0 * sigma0))
    return m, t, b


def _chain(q: np.ndarray, key: np.ndarray, per: int = 8) -> np.ndarray:
    """The points in the order of ``key``, averaged ``per`` at a time: a clean open chain."""
    o = np.argsort(key, kind="stable")
    n = len(o) // per * per
    if n == 0:
        return q[o]
    return q[o[:n]].reshape(-1, per, 2).mean(axis=1)


def wear_slices(q_xy_mm: np.ndarray, dz_mm: np.ndarray, edge_xy_mm: np.ndarray, params: EdgeParams = EdgeParams()
                ) -> np.ndarray:
    """Which carried points (bool (M,)) show the tooth as worn as at its section.

    Points are carried along the helix because one height's points sample the
    profile too sparsely near the edge (at 2 deg steps on head_1280 a sharp
    corner alone then reads as 50-120 um of wear). That assumes the tooth is
    the same over the carry; a chip 2 mm long read 33-47 um short, its
    unchipped neighbours mixed in. So the carry is cut into
    ``profile_slice_mm`` slices in z, and each slice's closest approach to the
    edge (a chip or chamfer keeps points away from it) is compared with the
    section's (one of its two middle slices, see below): outwards from the section,
    slices are kept up to the first whose edge is sharper by more than
    ``profile_change_mm``. Only sharper neighbours cut: a slice that misses the
    corner reads blunter by up to 20 um (its sampling; bench twins), and a more
    worn neighbour makes the stock removal larger.
    """
    dz = np.asarray(dz_mm, float)
    d = np.minimum(np.linalg.norm(q_xy_mm - edge_xy_mm, axis=1), params.profile_near_mm)
    k = np.floor(dz / params.profile_slice_mm).astype(int)
    close = {int(j): float(d[k == j].min()) for j in np.unique(k)}
    # The section's own slice: the sharper of the two it lies between (a slice that misses
    # the corner reads blunter), unless the blunter one's next neighbour is as blunt: the
    # section is then just inside a worn stretch (a chip's end 0.2 mm away), whose sharp
    # heights, kept, had its corner restored sharp and hid the chip (min_removal 23/20 um
    # for a 115 um chip).
    mid = sorted((j for j in (-1, 0) if j in close), key=lambda j: close[j])
    seed = mid[0] if mid else 0
    if len(mid) == 2:
        blunt = mid[1]
        beyond = close.get(blunt + (1 if blunt == 0 else -1))
        if close[blunt] - close[seed] > params.profile_change_mm and beyond is not None \
                and abs(beyond - close[blunt]) <= params.profile_change_mm:
            seed = blunt
    here = close.get(seed, params.profile_near_mm)
    lo = hi = seed
    while lo - 1 in close and here - close[lo - 1] <= params.profile_change_mm:
        lo -= 1
    while hi + 1 in close and here - close[hi + 1] <= params.profile_change_mm:
        hi += 1
    return (k >= lo) & (k <= hi)


def oblique_xy(p_xy_mm: np.ndarray, edge: np.ndarray, r_f: np.ndarray, c_f: np.ndarray) -> np.ndarray:
    """Tool-frame points (N, 2) to (x along r_f, y along c_f) from the edge: p - E = x r_f + y c_f."""
    basis = np.stack([np.asarray(r_f, float), np.asarray(c_f, float)], axis=1)
    return (np.asarray(p_xy_mm, float) - np.asarray(edge, float)) @ np.linalg.inv(basis).T


def boundary_order(q_xy_mm: np.ndarray, edge_xy_mm: np.ndarray, r_f: np.ndarray, c_f: np.ndarray) -> np.ndarray:
    """A parameter along the tooth's boundary (mm, (M,)): ``-y`` on the clearance side of
    the wedge bisector, ``x`` on the rake side, with (x, y) the point's oblique coordinates
    along the rake and clearance directions from the edge. It rises from the clearance
    faces over the edge (a chamfer or round included) out along the rake face.

    Why not the sheet angle: where the sheet does not pass through the axis, a point's
    sheet angle is not monotonic along a nearly radial face, and the chain folded back
    on itself along it (2f6's rake face: out 0.5 mm and back to the edge, so the corner
    was restored at the chain's far end and its chord read as 40-90 um of wear).
    """
    x, y = oblique_xy(q_xy_mm, edge_xy_mm, r_f, c_f).T
    return np.where(x >= y, x, -y)


def _profile(q, key, dz, edge, dirs, params: EdgeParams) -> np.ndarray:
    """The tooth's dense profile: its points at the heights as worn as the section's, in profile
    order (along the boundary when both face directions are known, else by sheet angle)."""
    if dz is not None and edge is not None:
        keep = wear_slices(q, dz, edge, params)
        q, key = q[keep], key[keep]
    return _chain(q, boundary_order(q, edge, *dirs) if edge is not None and dirs is not None else key)


def _secondary_end(q: np.ndarray, on_side: np.ndarray, edge: np.ndarray, c_f: np.ndarray, land_mm: float,
                   reach_mm: float, params: EdgeParams, sigma0: float, corner_mm: float) -> float:
    """How far from the edge (along c_f) the clearance faces reach: the land, then the secondary's straight run.

    The land's run ends ``corner_mm`` before its bend, whose blur reaches as far
    beyond it: the secondary's run is looked for from there (else the blurred
    bend itself ends it, and the window stopped 0.1 mm past a 0.5 mm land).
    """
    v = q - edge
    t = v @ c_f
    t0 = land_mm + 2.0 * corner_mm
    beyond = on_side & (t > t0) & (t <= reach_mm)
    first = beyond & (t <= t0 + 0.25 * (reach_mm - t0))
    if first.sum() < 6 or np.ptp(t[first]) < params.min_face_span_mm:
        return land_mm
    c, d, _ = _tls(q[first], sigma0)
    b = (q - c) @ np.array([-d[1], d[0]])
    band = beyond & (np.abs(b) <= max(12.0 * sigma0, 0.05))
    return max(land_mm, _straight_window(t[band], b[band], t0, reach_mm, params)[1])


def _finish(index, q, edge, side, window, start, sigma0, params, reasons, lines=None, corner=None,
            key=None, gap=0.0, reach_clearance_mm=0.0, unseen=None, dz=None) -> ToothFit:
    """Final B-spline fits of the faces, their intersection, the values and the observability verdicts."""
    faces: dict[str, FaceFit] = {}
    vague: set[str] = set()
    names = _NAMES
    lines = lines or {}
    unseen = unseen or {}
    for f in ("c", "r"):
        if f not in lines:
            if side:
                reasons.append(unseen.get(f, f"{names[f]} face not seen (too few points along it near the edge)"))
            continue
        d = lines[f][1]
        n = np.array([-d[1], d[0]])
        m, t, b = _face_points(q, edge, side[f], lines[f], start[f], window[f], sigma0, params.bin_mm)
        n_pts = int(m.sum())
        span = float(np.ptp(t[m])) if n_pts else 0.0
        if n_pts < params.min_face_points or span < params.min_face_span_mm:
            reasons.append(f"{names[f]} face has too few well-spread points ({n_pts} over {span:.3f} mm)")
            continue
        c0, c1, _ = _line_fit(t[m], b[m])
        # The smoothing target comes from the scatter about the face line: a
        # straight face then stays one line, a bent one gets knots.
        res = b[m] - (c0 + c1 * t[m])
        sigma = max(float(np.sqrt(np.mean(res ** 2))), 0.3 * sigma0)
        # Scatter beyond what the points' noise explains is a misfit (points of another face or
        # height gathered with it), which the bin medians' scatter does not show: such a face's
        # direction is uncertain by about that excess over its length (a uniform tilt's 1 sigma).
        excess = np.sqrt(max(sigma ** 2 - (params.misfit_noise_ratio * sigma0) ** 2, 0.0))
        se = float(np.hypot(_slope_se_deg(t[m], b[m], params.bin_mm, sigma0),
                            np.degrees(np.arctan(np.sqrt(12.0) * excess / max(span, 1e-6)))))
        if se > params.max_angle_se_deg:
            reasons.append(f"{names[f]} face too short or scattered to measure its angle "
                           f"(+-{se:.2f} deg over {span:.3f} mm, at most +-{params.max_angle_se_deg:g})")
            vague.add(f)  # still good enough to place the edge
        elif span < params.min_angle_span_gaps * gap:
            reasons.append(f"{names[f]} face too short to measure its angle ({span:.3f} mm of points, "
                           f"at least {params.min_angle_span_gaps * gap:.3f})")
            vague.add(f)
        first = float(t[m].min())
        # worn: the rake face's straight run starts past a worn zone too (a chamfer has two legs);
        # a sharp tooth's land may just be seen only from farther out (a partial turn)
        worn = start.get("r", gap) - gap > params.min_face_span_mm
        if f == "c" and worn and first > gap + params.min_face_span_mm and span > params.max_worn_land_mm:
            reasons.append(f"clearance face not told from the secondary clearance: straight over {span:.2f} mm "
                           f"from {first:.2f} mm past a worn corner, the land between too short to see")
            continue
        sp = _spline_face(t[m], b[m], sigma, edge, d, params.spline_degree)
        faces[f] = FaceFit(edge.copy(), d, n, sp, (float(t[m].min()), float(t[m].max())), n_pts, sigma, se)
    # Worn: the rake face's straight run starts past a worn zone (a chamfer, a rounding), so its
    # points do not reach the outermost point. A land too short to measure its angle there may be
    # the chamfer's leg or its tail: it does not place the edge (short-lands twin: 0.1 mm off).
    worn_rake = "r" in faces and corner is not None and start.get("r", gap) - gap > params.min_face_span_mm
    # (Its direction is still kept for the wear analysis, which weighs it against the tooth's other sections.)
    land_unmeasured = worn_rake and ("c" not in faces or "c" in vague)
    if land_unmeasured and "c" in faces:
        reasons.append("clearance face next to a worn corner too short to tell from the wear: not used "
                       "to place the edge")
    edge_spread = None
    if "c" in faces and "r" in faces and not land_unmeasured:
        edge = _intersect_faces(faces["c"], faces["r"], edge)
    elif land_unmeasured:
        # The sharp edge lies on the rake face extended across the worn zone, and outside the
        # outermost point by the land's drop from the edge to it (unseen: between none and that
        # distance times the steepest land's slope).
        edge, reach = _at_radius(faces["r"], edge, float(np.hypot(*corner)))
        edge_spread = float(np.linalg.norm(edge - corner)) * np.sin(np.radians(params.max_land_deg)) / np.sqrt(3.0)
        reasons.append(f"worn tooth, land not measured: edge taken where the rake face, extended "
                       f"{1000 * reach:.0f} um across the wear, reaches the outermost point's radius")
    elif len(faces) == 1:
        # One face only: the edge is where its points end -- the outermost point,
        # measured, not extrapolated.
        edge = corner.copy()
        reasons.append("edge taken where the seen face ends (the other face is not observable)")
    values = {"edge_angle_deg": None, "edge_distance_mm": None, "rake_deg": None,
              "clearance_deg": None, "wedge_deg": None}
    if faces:
        values["edge_angle_deg"] = float(np.degrees(np.arctan2(edge[1], edge[0])) % 360.0)
        values["edge_distance_mm"] = float(np.hypot(*edge))
    for f, ff in faces.items():
        ff.direction = ff.tangent(_param_at(ff, edge))
    psi_c = psi_deg(faces["c"].direction, edge) if "c" in faces and "c" not in vague else None
    psi_r = psi_deg(faces["r"].direction, edge) if "r" in faces and "r" not in vague else None
    if psi_c is not None:
        values["clearance_deg"] = psi_c
    if psi_r is not None:
        values["rake_deg"] = 90.0 - psi_r
    if psi_c is not None and psi_r is not None:
        values["wedge_deg"] = psi_r - psi_c
    return ToothFit(index=index, edge_xy_mm=edge if faces else None,
                    rake_dir=faces["r"].direction if "r" in faces else None,
                    clearance_dir=faces["c"].direction if "c" in faces else None,
                    rake_window_mm=faces["r"].window_mm[1] if "r" in faces else 0.0,
                    clearance_window_mm=_secondary_end(q, side["c"], edge, faces["c"].direction,
                                                       faces["c"].window_mm[1], reach_clearance_mm, params, sigma0,
                                                       gap)
                    if "c" in faces else 0.0,
                    n_rake_points=faces["r"].n_points if "r" in faces else 0,
                    n_clearance_points=faces["c"].n_points if "c" in faces else 0,
                    values=values, reasons=reasons,
                    worn_mm=max([start[f] - gap for f in faces] + [0.0]), corner_mm=gap,
                    outermost_xy_mm=None if corner is None else corner.copy(), edge_spread_mm=edge_spread,
                    profile_xy_mm=_profile(q, key, dz, edge if faces else None,
                                           (faces["r"].direction, faces["c"].direction)
                                           if "r" in faces and "c" in faces else None, params)
                    if len(q) else None,
                    rake=faces.get("r"), clearance=faces.get("c"))


def _at_radius(ff: FaceFit, guess: np.ndarray, radius_mm: float) -> tuple[np.ndarray, float]:
    """The point of a fitted face, extended beyond its first point towards the edge, at ``radius_mm``
    from the axis, and how far it lies beyond that first point (mm)."""
    t_first = ff.window_mm[0]
    p0, d = ff.point(t_first), -ff.tangent(t_first)    # leaving the face's points towards the edge
    # |p0 + s d| = R: the root ahead (s >= 0); the face rises towards the edge, so one exists
    b = float(p0 @ d)
    disc = b * b - float(p0 @ p0) + radius_mm ** 2
    s = max(-b + np.sqrt(max(disc, 0.0)), 0.0)
    return p0 + s * d, s


def _param_at(ff: FaceFit, p: np.ndarray) -> float:
    return float((p - ff.origin) @ ff.u)


def _intersect_faces(a: FaceFit, b: FaceFit, guess: np.ndarray) -> np.ndarray:
    """Where the two fitted faces, extended across the corner gap, meet (Newton on both parameters)."""
    ta, tb = _param_at(a, guess), _param_at(b, guess)
    for _ in range(20):
        r = a.point(ta) - b.point(tb)
        J = np.column_stack([a.u + float(a.spline(ta, 1)) * a.n, -(b.u + float(b.spline(tb, 1)) * b.n)])
        if abs(np.linalg.det(J)) < 1e-12:
            break
        dt = np.linalg.solve(J, -r)
        ta, tb = ta + dt[0], tb + dt[1]
        if np.abs(dt).max() < 1e-9:
            break
    return a.point(ta)
