"""Sub-pixel laser-line centres: Gaussian peak fitted across the local line direction.

The reference paper's improved method, done for speed and robustness:

1. **Coarse search** on a 4x-reduced, Gaussian-smoothed copy (two ``cv2.pyrDown``):
   pixels above the noise threshold that are maxima across the line. The local
   line direction comes from the Hessian there; a steep piece keeps its row
   maxima, a flat (near-horizontal) piece its column maxima, so every part of
   the line is found once whatever its direction.
2. **Fine sampling**: each coarse hit stands for 4 full-resolution rows
   (columns); for each, a profile of ``2 * half_window_px + 1`` samples is read
   across the line, along the line normal (bilinear) when the line is more than
   ``resample_above_deg`` off the pixel axis, else straight along the pixel row
   (no interpolation at all).
3. **Fit**: weighted least squares of a parabola to ``log(I)`` with weights
   ``I**2`` (Guo's Gaussian fit), over the contiguous peak only (stops at the
   floor or where the profile rises again, so a double peak is not averaged)
   and on **unsaturated samples only**: a clipped flat top carries no position
   information and its flanks are still exact Gaussian, so the centre stays
   unbiased when the laser saturates the sensor. On a side that ends on a
   rise (a second peak) only the upper half is fitted.
4. **Continuity**: pieces (connected coarse hits) shorter than ``min_chain_px``
   are dropped, centres jumping from the running median of their piece are
   dropped, and of two pieces overlapping across the scan direction within
   ``conflict_px`` only the brighter survives (a reflection is a second, weaker
   line beside the true one).

Everything is vectorised over the line's points; the only Python loop runs
over the (few) pieces of a frame.
"""
from __future__ import annotations

import cv2
import numpy as np

from scanner.vision.line import LineCentres, Window, order_along_line
from scanner.vision.params import VisionParams
from scanner.vision.preprocess import Frame

__all__ = ["END_TRIM_PX", "REACHES_EDGE", "extract_gaussian"]

_SCALE = 4        # two pyrDown levels
_FINE = np.arange(-_SCALE // 2, _SCALE // 2)  # full-res rows/cols one coarse pixel stands for
_PYR2_NOISE_GAIN = 0.1236
_CHAIN_REACH = 3  # coarse pixels along the scan direction that still link two hits of a chain
_DIAGONAL_MARGIN = np.tan(np.radians(40.0))
END_TRIM_PX = 2.0  # a centre needs lit line this far on both sides along the line: a line's ends lose it
_SAME_LINE_PX = 3.0   # centres closer than this across the scan direction are the same line
_CONFLICT_RATIO = 1.3
_DOUBLE_PEAK_KEEP = 0.5   # fraction of the peak above which the side towards a second peak is fitted
REACHES_EDGE = "line reaches the edge of the searched window"


def extract_gaussian(frame: Frame, params: VisionParams, guard_px: tuple[int, int, int, int] | None = None,
                     ring_px: tuple[int, int, int, int] | None = None) -> LineCentres:
    """Line centres of a prepared frame (see the module docstring for the method).

    ``guard_px`` (left, top, right, bottom): the window's margins in which a
    line seed means the line may go on outside the window (a searched band):
    the result is then empty with the reason :data:`REACHES_EDGE`.
    ``ring_px``: margins whose seeds are dropped (a recorded crop: its reduced
    frame there is not the whole frame's). The result's ``reach`` is the
    rectangle of the seeds' profiles and ``stats`` (when the frame's level is
    measured here) carries the reduced frame's level.
    """
    if frame.problem:
        return LineCentres.empty(frame.problem)
    seeds = _coarse_seeds(frame, params, guard_px, ring_px)
    if seeds is None:
        return LineCentres.empty("no line: nothing above the noise threshold")
    if isinstance(seeds, str):
        return LineCentres.empty(seeds)
    bu, bv, nu, nv, steep, chain, piece, bright, dup, level = seeds
    hw = params.half_window_px
    out = (int(np.floor(bu.min())) - hw - 2, int(np.floor(bv.min())) - hw - 2,
           int(np.ceil(bu.max())) + hw + 3, int(np.ceil(bv.max())) + hw + 3)
    reach = Window(*out)
    # close to the pixel axis: read the profile straight along the row/column (exact pixel values)
    tangent = np.column_stack([nv, -nu])
    snap = np.where(steep, np.abs(nu), np.abs(nv)) >= np.cos(np.radians(params.resample_above_deg))
    bu, bv, nu, nv = _snap(bu, bv, nu, nv, steep, snap)
    P, sat, inside = _profiles(frame, bu, bv, nu, nv, hw)
    # interpolated samples next to a clipped plateau mix in saturated pixels and are lost to the
    # fit; along the pixel axis only the truly clipped pixels are, which keeps both flanks usable
    redo = sat.any(axis=1) & ~snap
    if redo.any():
        bu[redo], bv[redo], nu[redo], nv[redo] = _snap(bu[redo], bv[redo], nu[redo], nv[redo], steep[redo], True)
        P[redo], sat[redo], inside[redo] = _profiles(frame, bu[redo], bv[redo], nu[redo], nv[redo], hw)
    uv, amp, weight, ok = _fit_profiles(frame, params, P, sat, inside, bu, bv, nu, nv)
    ok &= _line_continues(frame, uv, tangent, P.max(axis=1))
    if not ok.any():
        return _with(LineCentres.empty("no line: no profile across the bright pixels is a peak"), reach, level)
    uv, weight, steep, chain, piece, bright, dup = (a[ok] for a in (uv, weight, steep, chain, piece, bright, dup))
    keep = _continuity(uv, bright, steep, chain, piece, params)
    if not keep.any():
        return _with(LineCentres.empty(f"no line: only pieces shorter than {params.min_chain_px} px or jumping"),
                     reach, level)
    keep &= ~dup
    uv, weight = uv[keep], weight[keep]
    order = order_along_line(uv)
    return _with(LineCentres(uv[order], weight[order]), reach, level)


def _with(centres: LineCentres, reach: Window, reduced_level_dn: float) -> LineCentres:
    centres.reach, centres.reduced_level_dn = reach, reduced_level_dn
    return centres


def _coarse_seeds(frame: Frame, params: VisionParams, guard_px=None, ring_px=None):
    c = cv2.pyrDown(cv2.pyrDown(frame.image))   # frame dtype: the full-frame masks stay 8/16 bit
    level = float(np.median(c[::4, ::4])) if frame.reduced_level_dn is None else frame.reduced_level_dn
    # white noise through two pyrDowns keeps 0.1236 of its sigma (measured); the coarse frame is
    # quantised again (1/12 DN^2): estimating it from the coarse pixels would see mostly quantisation
    noise = float(np.hypot(_PYR2_NOISE_GAIN * frame.noise_dn, np.sqrt(1 / 12)))
    # the smoothing roughly halves a thin line's peak: half the contrast demanded at full resolution
    thr = level + max(params.min_snr * noise, 0.5 * params.min_contrast * frame.full_scale)
    inner = c[1:-1, 1:-1]
    above = inner > int(thr)
    rowmax = above & (inner >= c[1:-1, :-2]) & (inner > c[1:-1, 2:])
    colmax = above & (inner >= c[:-2, 1:-1]) & (inner > c[2:, 1:-1])
    hits = np.flatnonzero(rowmax | colmax)  # flat, then divmod: 2-D nonzero is ~10x slower here
    if len(hits) == 0:
        return None
    is_row, is_col = rowmax.ravel()[hits], colmax.ravel()[hits]
    vi, ui = np.divmod(hits, inner.shape[1])
    vi, ui = vi + 1, ui + 1

    def g(dv, du):  # coarse values around the hits, as float
        return c[vi + dv, ui + du].astype(np.float32)

    cc = g(0, 0)
    left, right, up, down = g(0, -1), g(0, 1), g(-1, 0), g(1, 0)
    hxx, hyy = left - 2 * cc + right, up - 2 * cc + down
    hxy = 0.25 * (g(1, 1) - g(1, -1) - g(-1, 1) + g(-1, -1))
    phi = 0.5 * np.arctan2(2 * hxy, hxx - hyy)  # direction of the largest eigenvalue: along the ridge
    tu, tv = np.cos(phi), np.sin(phi)
    root = np.sqrt(0.25 * (hxx - hyy) ** 2 + hxy ** 2)
    lam_min, lam_max = 0.5 * (hxx + hyy) - root, 0.5 * (hxx + hyy) + root
    # a ridge: curved down across much more than along (a line's flank is not, whatever its noise)
    ridge = lam_min < -np.abs(lam_max)
    # steep pieces keep row maxima, flat ones column maxima; within +-5 deg of the diagonal both,
    # so that a 45 deg line does not fall apart into alternating short pieces
    steep_ok = np.abs(tv) >= np.abs(tu) * _DIAGONAL_MARGIN
    flat_ok = np.abs(tu) >= np.abs(tv) * _DIAGONAL_MARGIN
    take_row = steep_ok & is_row & ridge
    take_col = flat_ok & is_col & ridge
    sel = np.concatenate([np.flatnonzero(take_row), np.flatnonzero(take_col)])
    if len(sel) == 0:
        return None
    if guard_px is not None:
        gl, gt, gr, gb = (-(-g // _SCALE) for g in guard_px)  # coarse pixels, rounded outwards
        vs, us = vi[sel], ui[sel]
        if ((us < gl) | (vs < gt) | (us >= c.shape[1] - gr) | (vs >= c.shape[0] - gb)).any():
            return REACHES_EDGE
    steep = np.r_[np.ones(take_row.sum(), bool), np.zeros(take_col.sum(), bool)]
    # near the diagonal a pixel can be taken both ways: both link the chains, the row one is output
    dup = np.r_[np.zeros(take_row.sum(), bool), take_row[take_col]]
    if ring_px is not None:
        rl, rt, rr, rb = (-(-g // _SCALE) for g in ring_px)
        vs, us = vi[sel], ui[sel]
        m = (us >= rl) & (vs >= rt) & (us < c.shape[1] - rr) & (vs < c.shape[0] - rb)
        sel, steep, dup = sel[m], steep[m], dup[m]
        if len(sel) == 0:
            return None
    vi, ui, tu, tv = vi[sel], ui[sel], tu[sel], tv[sel]
    l_, r_, u_, d_, cc = left[sel], right[sel], up[sel], down[sel], cc[sel]
    a, b = np.where(steep, l_, u_), np.where(steep, r_, d_)
    den = a - 2 * cc + b
    with np.errstate(divide="ignore", invalid="ignore"):
        sub = np.clip(np.where(den < 0, 0.5 * (a - b) / den, 0.0), -0.5, 0.5)
    chain, piece = _label_pieces(c.shape, vi, ui, steep)

    # each coarse hit -> 4 full-resolution rows (steep) or columns (flat), along the local tangent
    rep = len(_FINE)
    k = _FINE[None, :].astype(np.float64)
    slope = np.where(steep, tu / np.where(steep, tv, 1.0), tv / np.where(steep, 1.0, tu))[:, None]
    # full-frame positions: a window's coarse pixel (i, j) is the frame's (i + v0/4, j + u0/4); with
    # the origin a multiple of 4 the sums are exact, so a window gives the whole frame's numbers
    ou, ov = frame.origin[0] / _SCALE, frame.origin[1] / _SCALE
    cross0 = (np.where(steep, ui + ou, vi + ov) + sub)[:, None] * _SCALE
    along = np.where(steep, vi + ov, ui + ou)[:, None] * _SCALE + k
    cross = cross0 + k * slope
    st = np.repeat(steep, rep)
    base_u = np.where(st, cross.ravel(), along.ravel())
    base_v = np.where(st, along.ravel(), cross.ravel())
    nu, nv = np.repeat(-tv, rep), np.repeat(tu, rep)
    bright = np.repeat(cc - level, rep)  # smoothed brightness of the line there (for conflicts)
    return (base_u, base_v, nu, nv, st, np.repeat(chain, rep), np.repeat(piece, rep), bright,
            np.repeat(dup, rep), level)


def _label_pieces(shape, vi, ui, steep):
    """Labels of coarse hits: ``chain`` (connected, steep and flat apart, so each is monotone in
    its scan direction) and ``piece`` (chains joined where their hits touch: the length test).

    Two steep hits chain when they are at most 1 column and 3 rows apart (flat:
    the transpose): that bridges the gaps a noisy ridge leaves, without merging
    a parallel reflection a few coarse pixels beside the line. Pieces join
    chains only through hits that touch (8-neighbours), so a stray hit between
    a line and its reflection does not glue them together. Built as a graph on
    the hits (not on the whole coarse frame): a few hundred gathers.
    """
    n = len(vi)
    ids = np.arange(n)
    pad = _CHAIN_REACH
    width = shape[1] + 2 * pad
    # hits keyed by (mode, row, column) in one sorted array: neighbour lookup by binary search
    key = ((~steep).astype(np.int64) * (shape[0] + 2 * pad) + vi + pad) * width + ui + pad
    order = np.argsort(key)
    sorted_key = key[order]
    mode_step = (shape[0] + 2 * pad) * width

    def links(sel, offsets, modes):  # every (hit, offset) key looked up in one binary search
        base = ((vi[sel] + pad) * width + ui[sel] + pad).astype(np.int64)
        step = np.array([m * mode_step + dv * width + du for dv, du in offsets for m in modes], np.int64)
        want = (base[:, None] + step).ravel()
        at = np.minimum(np.searchsorted(sorted_key, want), n - 1)
        ok = sorted_key[at] == want
        return np.repeat(ids[sel], len(step))[ok], order[at[ok]]

    reach = range(-pad, pad + 1)
    s_src, s_dst = links(steep, [(dv, du) for dv in reach for du in (-1, 0, 1)], (0,))
    f_src, f_dst = links(~steep, [(dv, du) for dv in (-1, 0, 1) for du in reach], (1,))
    t_src, t_dst = links(np.ones(n, bool), [(dv, du) for dv in (-1, 0, 1) for du in (-1, 0, 1)], (0, 1))
    c_src, c_dst = np.r_[s_src, f_src], np.r_[s_dst, f_dst]
    chain = _components(n, c_src, c_dst)
    piece = _components(n, np.r_[c_src, t_src], np.r_[c_dst, t_dst])
    return chain, piece


def _components(n: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Connected-component labels (each component named by its smallest node) of the graph of edges src-dst.

    By hand rather than scipy.sparse.csgraph: on a few hundred hits scipy's
    graph validation costs several times the work, and importing scipy.sparse
    takes 0.3 s in every pool worker. Hooking each edge's larger root onto the
    smaller and compressing the paths; hits are numbered along the image rows,
    so one or two rounds settle a frame.
    """
    label = np.arange(n)
    while True:
        ls, ld = label[src], label[dst]
        apart = ls != ld
        if not apart.any():
            return label
        ls, ld = ls[apart], ld[apart]
        np.minimum.at(label, np.maximum(ls, ld), np.minimum(ls, ld))
        while True:
            root = label[label]
            if np.array_equal(root, label):
                break
            label = root


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray, origin: tuple[int, int] = (0, 0)):
    """Bilinear samples of ``img`` at float full-frame positions, the max of the 4 source pixels,
    and inside (``img`` is the window of the frame starting at ``origin``)."""
    h, w = img.shape
    if origin != (0, 0):  # an integer off a float position: exact, the same fractions as the whole frame's
        x, y = x - origin[0], y - origin[1]
    x0, y0 = np.floor(x), np.floor(y)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    idx = np.where(inside, y0 * w + x0, 0).astype(np.intp)
    flat = img.ravel()
    p00, p01, p10, p11 = flat[idx], flat[idx + 1], flat[idx + w], flat[idx + w + 1]
    top = p00 + fx * (p01.astype(np.float32) - p00)
    bot = p10 + fx * (p11.astype(np.float32) - p10)
    val = top + fy * (bot - top)
    # only corners that carry weight count: an exact pixel sample is not "saturated" by its neighbour
    gx, gy = fx > 0, fy > 0
    corner_max = np.maximum(np.maximum(p00, np.where(gx, p01, p00)),
                            np.maximum(np.where(gy, p10, p00), np.where(gx & gy, p11, p00)))
    return val, corner_max, inside


def _snap(bu, bv, nu, nv, steep, snap):
    """Profiles of the ``snap`` points run along the row (steep) / column (flat) through a pixel."""
    nu2 = np.where(snap, steep.astype(float), nu)
    nv2 = np.where(snap, (~steep).astype(float), nv)
    bu2 = np.where(snap & steep, np.round(bu), bu)
    bv2 = np.where(snap & ~steep, np.round(bv), bv)
    return bu2, bv2, nu2, nv2


def _profiles(frame: Frame, bu, bv, nu, nv, hw: int):
    """Background-levelled profiles (M, 2*hw+1) across the line, their saturation and validity."""
    s = np.arange(-hw, hw + 1, dtype=np.float64)
    X = bu[:, None] + s * nu[:, None]
    Y = bv[:, None] + s * nv[:, None]
    P, cmax, inside = _bilinear(frame.image, X, Y, frame.origin)
    if frame.raw is not frame.image:  # saturation is the raw frame's: a second look only if it clips at all
        cmax = _bilinear(frame.raw, X, Y, frame.origin)[1] if frame.clipped else np.zeros_like(cmax)
    # local background: the darker end of the profile (ambient light and vignetting vary over a frame)
    ends = np.minimum(P[:, :3].mean(axis=1), P[:, -3:].mean(axis=1))
    return P - ends[:, None], cmax >= frame.saturated, inside


def _fit_profiles(frame: Frame, params: VisionParams, P, sat, inside, bu, bv, nu, nv):
    """Guo's weighted log-parabola fit of every profile, on its unsaturated contiguous peak."""
    hw = params.half_window_px
    s = np.arange(-hw, hw + 1, dtype=np.float64)
    m, K = P.shape
    J = np.arange(K)
    rows = np.arange(m)

    search = np.where((np.abs(s) <= hw // 2)[None, :] & inside, P, -np.inf)
    j0 = np.argmax(search, axis=1)
    peak = P[rows, j0]
    noise = max(frame.noise_dn, 0.5)
    floor = np.maximum(params.fit_floor * peak, 3 * noise)[:, None]
    rise = (3 * noise + 0.05 * peak)[:, None]
    below = (P < floor) | ~inside
    d = np.diff(P, axis=1)
    rising_r = np.zeros_like(below)
    rising_r[:, 1:] = d > rise           # P[j] - P[j-1] > rise: next peak begins at j (right side)
    rising_l = np.zeros_like(below)
    rising_l[:, :-1] = -d > rise         # P[j] - P[j+1] > rise (left side)
    stop_r_mask = (J > j0[:, None]) & (below | rising_r)
    stop_l_mask = (J < j0[:, None]) & (below | rising_l)
    stop_r = np.where(stop_r_mask.any(1), np.argmax(stop_r_mask, axis=1), K)
    stop_l = np.where(stop_l_mask.any(1), K - 1 - np.argmax(stop_l_mask[:, ::-1], axis=1), -1)
    use = (J > stop_l[:, None]) & (J < stop_r[:, None]) & ~sat & (P > 0) & inside
    # a side that ended on a rise leans on a second peak: keep only its upper part, least touched
    # by the neighbour's tail
    hit_l = stop_l >= 0
    hit_l &= rising_l[np.arange(m), np.maximum(stop_l, 0)]
    hit_r = stop_r < K
    hit_r &= rising_r[np.arange(m), np.minimum(stop_r, K - 1)]
    low = P < _DOUBLE_PEAK_KEEP * peak[:, None]
    use &= ~(low & (hit_l[:, None] & (J < j0[:, None]) | hit_r[:, None] & (J > j0[:, None])))

    with np.errstate(divide="ignore"):
        y = np.where(use, np.log(np.where(use, P, 1.0)), 0.0).astype(np.float64)
    wgt = np.where(use, P, 0.0).astype(np.float64) ** 2
    # power sums as two small matrix products (M, K) @ (K, 5): |s| <= hw keeps them well conditioned
    powers = s[:, None] ** np.arange(5)
    S = wgt @ powers
    wy = wgt * y
    T = wy @ powers[:, :3]
    n_use = use.sum(axis=1)
    fit = n_use >= 3
    # the 3x3 normal equations (Hankel in the power sums) solved in closed form, all profiles at once
    s0, s1, s2, s3, s4 = S.T
    c00, c01, c02 = s2 * s4 - s3 * s3, s2 * s3 - s1 * s4, s1 * s3 - s2 * s2
    c11, c12, c22 = s0 * s4 - s2 * s2, s1 * s2 - s0 * s3, s0 * s2 - s1 * s1
    det = s0 * c00 + s1 * c01 + s2 * c02
    fit &= det > 0
    det = np.where(fit, det, 1.0)
    t0, t1, t2 = T.T
    a0 = (c00 * t0 + c01 * t1 + c02 * t2) / det
    b1 = (c01 * t0 + c11 * t1 + c12 * t2) / det
    c2 = (c02 * t0 + c12 * t1 + c22 * t2) / det
    coef = np.column_stack([a0, b1, c2])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        centre = -b1 / (2 * c2)
        sigma = np.sqrt(-1.0 / (2 * c2))
        amp = np.exp(np.minimum(a0 - b1 ** 2 / (4 * c2), 700.0))
        # weighted log residual with weights I^2 is the relative rms residual of the intensities
        rel_rms = np.sqrt(np.maximum(np.sum(wy * y, axis=1) - np.sum(coef * T, axis=1), 0.0) / S[:, 0])
    lo, hi = params.sigma_px_range
    # the centre must be bracketed by fitted samples on both sides: no extrapolated peaks
    n_left = np.sum(use & (s[None, :] < centre[:, None]), axis=1)
    n_right = np.sum(use & (s[None, :] > centre[:, None]), axis=1)
    min_amp = max(params.min_snr * frame.noise_dn, params.min_contrast * frame.full_scale)
    ok = (fit & (c2 < 0) & (sigma >= lo) & (sigma <= hi) & (amp >= min_amp) & (n_left >= 1)
          & (n_right >= 1) & (np.abs(centre) < hw - 1) & np.isfinite(centre))
    snr = np.where(ok, amp, 0.0) / noise
    weight = np.where(ok, snr ** 2 / (snr ** 2 + 100.0) / (1.0 + (np.where(ok, rel_rms, 0.0) / 0.1) ** 2), 0.0)
    centre = np.where(ok, centre, 0.0)
    uv = np.column_stack([bu + centre * nu, bv + centre * nv])
    return uv, amp, weight, ok


def _line_continues(frame: Frame, uv, tangent, peak) -> np.ndarray:
    """Whether the line is lit 2 px before and after each centre along its tangent.

    At a line's end (an occluding edge) the last profiles cut the lit stripe
    obliquely and peak at the cut, off the centre line; they are dropped here.
    """
    ok = np.isfinite(uv).all(axis=1)
    p = np.where(ok[:, None], uv, 0.0)
    lit = np.ones(len(uv), bool)
    for sign in (-1.0, 1.0):
        val, _, inside = _bilinear(frame.image, p[:, 0] + sign * END_TRIM_PX * tangent[:, 0],
                                   p[:, 1] + sign * END_TRIM_PX * tangent[:, 1], frame.origin)
        lit &= inside & (val - frame.level_dn >= 0.5 * peak)
    return ok & lit


def _continuity(uv, bright, steep, chain, piece, params: VisionParams) -> np.ndarray:
    keep = np.ones(len(uv), bool)
    if params.conflict_px > 0:
        keep &= ~_losers(uv, steep, bright, keep, params.conflict_px)
    scan = np.where(steep, uv[:, 1], uv[:, 0])
    cross = np.where(steep, uv[:, 0], uv[:, 1])
    keep &= _follow_chains(scan, cross, chain, keep, params.continuity_px)
    return keep & _long_enough(piece, keep, params.min_chain_px)


def _follow_chains(scan, cross, chain, keep, tol_px: float, half_window: int = 4) -> np.ndarray:
    """Points (of ``keep``) that follow the running median of their chain.

    A point that jumps from its neighbours (a double peak the fit locked onto,
    a glint) is rejected; the median of a monotone run is its middle value, so
    a smooth line passes untouched.
    """
    out = np.zeros(len(scan), bool)
    idx0 = np.flatnonzero(keep)
    order = idx0[np.lexsort((scan[idx0], chain[idx0]))]
    ch = chain[order]
    new_chain = np.r_[True, ch[1:] != ch[:-1]]
    starts = np.flatnonzero(new_chain)
    run = np.cumsum(new_chain) - 1
    lo, hi = starts[run], np.r_[starts[1:], len(ch)][run] - 1
    # every point's window along its chain at once, clamped at the chain's ends (edge values repeat);
    # the middle of 2 * half_window + 1 sorted values is the median
    win = np.clip(np.arange(len(ch))[:, None] + np.arange(-half_window, half_window + 1), lo[:, None], hi[:, None])
    x = cross[order]
    med = np.partition(x[win], half_window, axis=1)[:, half_window]
    out[order] = np.abs(x - med) <= tol_px
    return out


def _long_enough(piece, keep, min_len) -> np.ndarray:
    counts = np.bincount(piece[keep], minlength=piece.max() + 1)
    return counts[piece] >= min_len


def _losers(uv, steep, amp, keep, conflict_px) -> np.ndarray:
    """Points beside a clearly brighter line across their scan direction (a reflection).

    A steep point competes with the brightest point of its row, a flat one with
    that of its column, whatever its direction: farther than the line's own
    width, closer than ``conflict_px`` and dimmer by ``_CONFLICT_RATIO`` (the
    brightness of the smoothed coarse frame there, robust to speckle), it
    loses. Comparable lines are both kept: the other camera settles that in fusion.
    """
    out = np.zeros(len(uv), bool)
    idx0 = np.flatnonzero(keep)
    for mode, scan_col in ((True, 1), (False, 0)):
        bins = np.round(uv[idx0, scan_col]).astype(np.int64)
        order = np.lexsort((-amp[idx0], bins))
        idx, b = idx0[order], bins[order]
        first = np.r_[True, b[1:] != b[:-1]]
        best = idx[first][np.cumsum(first) - 1]
        gap = np.abs(uv[idx, 1 - scan_col] - uv[best, 1 - scan_col])
        lose = ((steep[idx] == mode) & (gap > _SAME_LINE_PX) & (gap < conflict_px)
                & (amp[best] > _CONFLICT_RATIO * amp[idx]))
        out[idx[lose]] = True
    return out
