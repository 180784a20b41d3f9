"""Ray-cast laser frames: what a camera of a rig sees of a tool at an axis angle.

Image formation, per frame:

1. **Where the light is.** Fan rays from the laser projector, in the sheet's
   centre plane, are traced to their first hit on the tool (sphere tracing
   with the tool's SDF, bisection to 0.1 um): the *lit curve*. It is refined
   until consecutive points are closer than half a pixel footprint, except
   across shadow jumps. Everything the laser lights lies in a thin band
   around this curve, so the frame is cast only near its image: each curve
   point marks a square of pixels whose half-width covers 4 sigma of the
   band's image (wider where the sheet grazes the surface), inside the
   tool's bounding cylinder by construction.
2. **What the camera sees.** In those pixels, ``ss_u x ss_v`` sub-pixel
   camera rays (through OpenCV's distortion model, ``Camera.rays``) are traced
   to the first hit (occlusion comes for free). The counts are chosen per
   pixel from the band's width and direction in the image so that the
   sampling resolves it across (spacing h <= 1.4 sigma: the periodic error of
   the samples' centroid, ``~ h/pi exp(-2 pi^2 (sigma/h)^2)``, is then below
   1e-4 px; at h = 2 sigma the benchmark already sees ~0.003 px).
3. **How bright.** Irradiance ``laser_e * exp(-s^2 / 2 sigma^2) * cos(i)``
   with ``s`` the hit's distance to the sheet's centre plane and ``cos(i)``
   Lambert's factor from the SDF normal, zero where the projector does not
   see the hit (a shadow ray to the projector origin).
4. **Lens and pixels.** The sub-pixel samples are convolved with the lens PSF
   (Gaussian) *before* integrating over the pixel's area: each sample adds
   ``(box * PSF)(pixel - sample)`` to the pixels around it, done as separable
   filters per sub-pixel phase. Integrating the narrow band over the pixel
   first would leave a sub-pixel bias of the stripe's centre of up to ~0.1 px.
5. **Sensor.** Multiplicative speckle (grain ~ the PSF), an optional weaker
   displaced ghost of the line (false reflection), optional stray light
   (straight streaks and round glints at random places, each frame anew:
   secondary reflections off flutes and holder), ambient light with
   vignetting, shot and read noise, saturation at the full well (flat tops),
   quantisation to the rig's bit depth.

A laser-off frame is ambient and noise only. Everything is deterministic per
seed.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from scipy.special import ndtr

from scanner.calibration import Camera
from scanner.twin.rig import Rig
from scanner.twin.trace import Surface, cylinder_span, first_hit, normals, unblocked

__all__ = ["LitCurve", "lit_curve", "laser_signal", "render_frame", "sensor", "speckle", "true_stripe_px", "rz"]

_BAND_SIGMAS = 4.0      # the band is cast out to 4 sheet sigmas (exp(-8) = 3e-4 of the peak)
_MAX_HALF_WIDTH_PX = 32  # cap of the cast half-width where the sheet grazes a face
_SS_RANGE = (1, 8)       # sub-pixel rays per pixel and axis
_REFINE_LEVELS = 2
_BLOCK = 3               # pixels per side of the blocks whose centre ray opens the way
_REFINE_SPLIT = 32


def rz(theta_deg: float) -> np.ndarray:
    """``Rz(theta)``: machine-frame point to tool frame, ``p_tool = Rz(theta) @ p_m``."""
    c, s = np.cos(np.radians(theta_deg)), np.sin(np.radians(theta_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _surface(tool) -> Surface:
    return tool if isinstance(tool, Surface) else Surface.of_tool(tool)


def _footprint_mm(surface: Surface, rig: Rig) -> float:
    """Smallest pixel footprint (mm per px) of the rig's cameras on the tool's bounding cylinder."""
    axis_point = np.array([0.0, 0.0, 0.5 * (surface.z_min_mm + surface.z_max_mm)])
    out = np.inf
    for cam in rig.calibration.cameras.values():
        depth = np.linalg.norm(cam.centre_mm - axis_point) - surface.r_max_mm
        out = min(out, depth / max(cam.K[0, 0], cam.K[1, 1]))
    return float(out)


@dataclass(frozen=True)
class LitCurve:
    """Points of the sheet's centre plane that the projector lights, in the tool frame.

    ``points_mm`` (N, 3) ordered along the fan, ``normals`` (N, 3) outward,
    ``connected`` (N-1,) true where points i and i+1 lie on one continuous
    piece (false across a shadow jump or the end of the tool).
    """

    points_mm: np.ndarray
    normals: np.ndarray
    connected: np.ndarray


def lit_curve(tool, rig: Rig, theta_deg: float) -> LitCurve:
    """The lit curve at axis angle ``theta_deg`` (tool frame)."""
    surface = _surface(tool)
    R = rz(theta_deg)
    n = R @ rig.calibration.laser.normal
    d = rig.calibration.laser.d_mm
    P = R @ rig.optics.projector_mm
    e = np.array([0.0, 0.0, 1.0]) - n[2] * n
    e /= np.linalg.norm(e)
    A0 = d * n
    step = 0.5 * _footprint_mm(surface, rig)
    r = surface.r_max_mm
    w = np.arange(surface.z_min_mm - r - 1.0, surface.z_max_mm + r + 1.0, step)

    def trace(w_: np.ndarray) -> np.ndarray:
        dirs = A0 + w_[:, None] * e - P
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        t_in, t_out = cylinder_span(surface, P, dirs)
        t = first_hit(surface, P, dirs, t_in, t_out)
        return P + np.where(np.isfinite(t), t, np.nan)[:, None] * dirs

    pts = trace(w)
    for _ in range(_REFINE_LEVELS):
        hit = np.isfinite(pts[:, 0])
        gap = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        need = np.flatnonzero((hit[:-1] & hit[1:] & (gap > step)) | (hit[:-1] != hit[1:]))
        if need.size == 0:
            break
        # split each gap into enough parts for a continuous piece to close in one level; a jump
        # (shadow, end of the tool) stays open and is narrowed by that factor per level
        parts = np.clip(np.ceil(np.nan_to_num(gap[need], nan=2 * step) / step), 2, _REFINE_SPLIT).astype(int)
        frac = np.concatenate([np.arange(1, k) / k for k in parts])
        at = np.repeat(need, parts - 1)
        wm = w[at] + frac * (w[at + 1] - w[at])
        w = np.insert(w, at + 1, wm)
        pts = np.insert(pts, at + 1, trace(wm), axis=0)
    hit = np.flatnonzero(np.isfinite(pts[:, 0]))
    pts = pts[hit]
    connected = (np.diff(hit) == 1) & (np.linalg.norm(np.diff(pts, axis=0), axis=1) <= step)
    return LitCurve(pts, normals(surface, pts) if len(pts) else np.zeros((0, 3)), connected)


def _band_in_image(curve: LitCurve, rig: Rig, cam: Camera, theta_deg: float):
    """The band's image near each curve point facing the camera.

    Returns the points' pixels (N, 2), the band's sigma in the image (N,) px
    and the unit image direction across the band (N, 2).
    """
    Rt = rz(theta_deg).T
    X = curve.points_mm @ Rt.T
    nrm = curve.normals @ Rt.T
    C = cam.centre_mm
    facing = np.einsum("ij,ij->i", nrm, C - X) > 0
    X, nrm = X[facing], nrm[facing]
    uv = cam.project(X)
    if len(uv) == 0:
        return uv, np.zeros(0), np.zeros((0, 2))
    ns = rig.calibration.laser.normal
    grad = np.empty_like(uv)  # mm of sheet distance per px, on the tangent plane
    for k, du in enumerate(((1.0, 0.0), (0.0, 1.0))):
        dirs = cam.rays(uv + du)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.einsum("ij,ij->i", nrm, X - C) / np.einsum("ij,ij->i", nrm, dirs)
        grad[:, k] = (C + tt[:, None] * dirs - X) @ ns
    g = np.hypot(grad[:, 0], grad[:, 1])
    ok = np.isfinite(g) & (g > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma_px = np.where(ok, rig.optics.sheet_sigma_mm / g, np.inf)
        across = np.where(ok[:, None], grad / g[:, None], 1.0)
    return uv, sigma_px, np.abs(across)


def _cast_map(uv: np.ndarray, sigma_px: np.ndarray, across: np.ndarray, size_px: tuple[int, int],
              roi_px: tuple[int, int, int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Which pixels to cast, with how many sub-pixel rays along u and along v (0: not cast).

    A pixel within ``4 sigma + 1.7`` px (Chebyshev) of a curve point's pixel
    may see the band (band half-width, pixel half-diagonal twice, curve
    sampling). Sub-pixel spacing along each axis is at most ``1.4 sigma /
    |across_axis|`` (and 1 px): across the band that keeps the periodic
    (sub-pixel phase) error of its centre negligible; along it the
    pixel-and-PSF kernel smooths.
    """
    w, h = size_px
    ss_u = np.zeros((h, w), np.uint8)
    ss_v = np.zeros((h, w), np.uint8)
    half = np.minimum(np.ceil(_BAND_SIGMAS * sigma_px + 1.7), _MAX_HALF_WIDTH_PX).astype(int)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.clip(np.ceil(0.7 * across / sigma_px[:, None]), *_SS_RANGE)
    need = np.where(np.isfinite(need), need, _SS_RANGE[0])
    levels = np.array([1, 2, 3, 4, 6, 8])  # few sampling groups
    need = levels[np.searchsorted(levels, need)].astype(np.uint8)
    pix = np.round(uv).astype(int)
    m = _MAX_HALF_WIDTH_PX
    ok = (pix[:, 0] >= -m) & (pix[:, 0] < w + m) & (pix[:, 1] >= -m) & (pix[:, 1] < h + m)
    pix, half, need = pix[ok], half[ok], need[ok]
    if len(pix) == 0:
        return ss_u, ss_v
    widths = np.array([2, 3, 4, 5, 6, 8, 12, 20, m])  # few distinct dilations
    half = widths[np.searchsorted(widths, half)]
    u0, v0 = max(pix[:, 0].min() - m, 0), max(pix[:, 1].min() - m, 0)
    u1, v1 = min(pix[:, 0].max() + m + 1, w), min(pix[:, 1].max() + m + 1, h)
    if u1 <= u0 or v1 <= v0:
        return ss_u, ss_v
    keys = np.column_stack([half, need])
    for hw, nu, nv in np.unique(keys, axis=0):
        sel = np.all(keys == (hw, nu, nv), axis=1)
        mark = np.zeros((v1 - v0 + 2 * m, u1 - u0 + 2 * m), np.uint8)
        mark[pix[sel, 1] - v0 + m, pix[sel, 0] - u0 + m] = 1
        mark = cv2.dilate(mark, np.ones((2 * hw + 1, 2 * hw + 1), np.uint8))[m:m + v1 - v0, m:m + u1 - u0]
        np.maximum(ss_u[v0:v1, u0:u1], mark * np.uint8(nu), out=ss_u[v0:v1, u0:u1])
        np.maximum(ss_v[v0:v1, u0:u1], mark * np.uint8(nv), out=ss_v[v0:v1, u0:u1])
    if roi_px is not None:
        ru0, rv0, ru1, rv1 = roi_px
        keep = np.zeros((h, w), np.uint8)
        keep[max(rv0, 0):rv1, max(ru0, 0):ru1] = 1
        ss_u *= keep
        ss_v *= keep
    return ss_u, ss_v


def _pixel_kernel(delta: float, sigma_px: float, radius: int) -> np.ndarray:
    """Correlation kernel: weight a sample at sub-pixel offset ``delta`` gives pixel ``m`` away.

    ``(box * Gaussian)(m - delta)``: the PSF-blurred sample integrated over
    the pixel; laid out for ``cv2.sepFilter2D`` (correlation), tap ``j`` is
    the pixel ``m = radius - j`` away.
    """
    m = radius - np.arange(2 * radius + 1)
    x = m - delta
    return (ndtr((x + 0.5) / sigma_px) - ndtr((x - 0.5) / sigma_px)).astype(np.float32)


def _offsets(g: int) -> np.ndarray:
    """Sub-pixel sample offsets from the pixel centre, ``g`` per axis."""
    return (np.arange(g) + 0.5) / g - 0.5


def _sub_pixels(pu: np.ndarray, pv: np.ndarray, gu: int, gv: int) -> np.ndarray:
    """(N * gv * gu, 2) sample positions: per pixel, v phase major, u phase minor."""
    su = pu[:, None, None] + _offsets(gu)[None, None, :] + np.zeros((1, gv, 1))
    sv = pv[:, None, None] + _offsets(gv)[None, :, None] + np.zeros((1, 1, gu))
    return np.column_stack([su.ravel(), sv.ravel()])


def _laser_image(surface: Surface, rig: Rig, cam: Camera, theta_deg: float,
                 ss_u: np.ndarray, ss_v: np.ndarray) -> tuple[np.ndarray, tuple[int, int]]:
    """Laser signal (electrons) over a bounding box of the cast pixels, and its corner (u0, v0)."""
    opt = rig.optics
    R = rz(theta_deg)
    C = R @ cam.centre_mm
    n = R @ rig.calibration.laser.normal
    d = rig.calibration.laser.d_mm
    P = R @ opt.projector_mm
    sig = opt.sheet_sigma_mm
    radius = int(np.ceil(4 * opt.psf_sigma_px)) + 1
    vv, uu = np.nonzero(ss_u)
    h, w = ss_u.shape
    u0, v0 = max(uu.min() - radius, 0), max(vv.min() - radius, 0)
    u1, v1 = min(uu.max() + radius + 1, w), min(vv.max() + radius + 1, h)
    # padded so that the filters never see the box edge
    acc = np.zeros((v1 - v0 + 2 * radius, u1 - u0 + 2 * radius), np.float32)
    ones = np.ones(1, np.float32)
    # all sub-pixel rays of all pixels in one batch (the tracer's cost is per step, not per ray)
    gu_px, gv_px = ss_u[vv, uu].astype(int), ss_v[vv, uu].astype(int)
    groups, group_of = np.unique(np.column_stack([gu_px, gv_px]), axis=0, return_inverse=True)
    group_of = group_of.ravel()
    order = np.argsort(group_of, kind="stable")
    vv, uu, gu_px, gv_px, group_of = vv[order], uu[order], gu_px[order], gv_px[order], group_of[order]
    per_px = gu_px * gv_px
    uv = np.concatenate([_sub_pixels(uu[group_of == k], vv[group_of == k], gu, gv)
                         for k, (gu, gv) in enumerate(groups)])
    dirs = cam.rays(uv) @ R.T
    t_in, t_out = cylinder_span(surface, C, dirs)
    # one ray per block of _BLOCK x _BLOCK pixels first: the sub-pixel rays of the block start
    # where it left open space (most of a ray's steps are the approach to the tool)
    block, blk = np.unique(np.column_stack([uu // _BLOCK, vv // _BLOCK]), axis=0, return_inverse=True)
    dc = cam.rays(block * _BLOCK + (_BLOCK - 1) / 2) @ R.T
    tc_in, tc_out = cylinder_span(surface, C, dc)
    reach_px = _BLOCK / np.sqrt(2) + 0.5  # block centre to the farthest sub-pixel ray
    clear_mm = reach_px * np.max(tc_out[tc_in < tc_out], initial=0.0) / min(cam.K[0, 0], cam.K[1, 1])
    _, t_clear = first_hit(surface, C, dc, tc_in, _slab_exit(C, dc, n, d, sig, tc_out), clear_mm)
    t_in = np.maximum(t_in, np.repeat(t_clear[blk.ravel()], per_px))
    t = first_hit(surface, C, dirs, t_in, _slab_exit(C, dirs, n, d, sig, t_out))
    E = np.zeros(len(t))
    hit = np.flatnonzero(np.isfinite(t))
    X = C + t[hit, None] * dirs[hit]
    s = X @ n - d
    band = np.abs(s) < _BAND_SIGMAS * sig
    hit, X, s = hit[band], X[band], s[band]
    if hit.size:
        nrm = normals(surface, X)
        to_p = P - X
        cos_i = np.einsum("ij,ij->i", nrm, to_p) / np.linalg.norm(to_p, axis=1)
        lit = unblocked(surface, X, nrm, P)
        E[hit] = opt.laser_e * np.exp(-0.5 * (s / sig) ** 2) * np.where(lit, cos_i, 0.0)
    start = 0
    for k, (gu, gv) in enumerate(groups):
        sel = group_of == k
        Eg = E[start:start + sel.sum() * gu * gv].reshape(-1, gv, gu) / (gu * gv)
        start += sel.sum() * gu * gv
        offs_u, offs_v = _offsets(gu), _offsets(gv)
        py, px = vv[sel] - v0 + radius, uu[sel] - u0 + radius
        # filter only this group's own box (its samples reach `radius` px at most)
        y0, x0 = py.min() - radius, px.min() - radius
        box = (py.max() + radius + 1 - y0, px.max() + radius + 1 - x0)
        out = acc[y0:y0 + box[0], x0:x0 + box[1]]
        for b in range(gv):
            row = np.zeros(box, np.float32)
            for a in range(gu):
                img = np.zeros(box, np.float32)
                img[py - y0, px - x0] = Eg[:, b, a]
                row += cv2.sepFilter2D(img, cv2.CV_32F, _pixel_kernel(offs_u[a], opt.psf_sigma_px, radius),
                                       ones, borderType=cv2.BORDER_CONSTANT)
            out += cv2.sepFilter2D(row, cv2.CV_32F, ones, _pixel_kernel(offs_v[b], opt.psf_sigma_px, radius),
                                   borderType=cv2.BORDER_CONSTANT)
    return acc[radius:-radius, radius:-radius], (u0, v0)


def _slab_exit(C: np.ndarray, dirs: np.ndarray, n: np.ndarray, d: float, sigma_mm: float,
               t_out: np.ndarray) -> np.ndarray:
    """``t_out`` cut where each ray leaves the lit slab ``|n.X - d| < 4 sigma``: a hit beyond is dark."""
    k = dirs @ n
    with np.errstate(divide="ignore"):
        t_exit = (np.sign(k) * _BAND_SIGMAS * sigma_mm - (C @ n - d)) / k
    return np.minimum(t_out, np.where(np.isfinite(t_exit), t_exit, np.inf))


@lru_cache(maxsize=8)
def _ambient(size_px: tuple[int, int], ambient_e: float, vignetting: float) -> np.ndarray:
    """Ambient light (electrons): uniform with a separable vignetting fall-off; read-only."""
    w, h = size_px
    x = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / ((w - 1) / 2)
    y = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / ((h - 1) / 2)
    k = np.float32(1.0 - np.sqrt(1.0 - vignetting))  # corners: (1-k)^2 = 1 - vignetting
    out = np.outer(np.float32(ambient_e) * (1 - k * y * y), 1 - k * x * x)
    out.setflags(write=False)
    return out


def render_frame(tool, rig: Rig, camera: str, theta_deg: float, seed: int,
                 laser_on: bool = True, roi_px: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """The frame (H, W) uint8/uint16 camera ``camera`` takes at axis angle ``theta_deg``.

    ``tool`` is a :mod:`scanner.tool_model` end mill (or a :class:`Surface`).
    ``laser_on=False`` gives the laser-off frame (ambient and noise).
    ``roi_px = (u0, v0, u1, v1)`` casts rays only in that window (the rest of
    the frame is ambient and noise), for tests and benchmarks on crops.
    """
    cam = rig.calibration.cameras[camera]
    opt = rig.optics
    rng = np.random.default_rng(seed)
    signal = _ambient(cam.size_px, opt.ambient_e, opt.vignetting).copy()
    if laser_on:
        lit = laser_signal(tool, rig, camera, theta_deg, roi_px)
        if lit is not None:
            laser, (u0, v0) = lit
            speckle(laser, rng, opt)
            _add(signal, laser, u0, v0)
            if opt.false_reflection_gain > 0:
                du, dv = np.round(opt.false_reflection_offset_px).astype(int)
                _add(signal, opt.false_reflection_gain * laser, u0 + du, v0 + dv)
        if opt.stray_peak_e > 0 and (opt.stray_streaks_per_frame > 0 or opt.stray_glints_per_frame > 0):
            # its own generator: stray light on or off leaves the rest of the frame's noise as it was
            signal += _stray_light(cam.size_px, opt, np.random.default_rng([seed, 0x57A7]))
    return sensor(signal, rng, opt)


def laser_signal(tool, rig: Rig, camera: str, theta_deg: float,
                 roi_px: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, tuple[int, int]] | None:
    """The laser light camera ``camera`` collects at axis angle ``theta_deg``, before speckle and noise.

    ``(patch, (u0, v0))``: electrons (float32) over a box of the frame whose
    top-left pixel is ``(u0, v0)``; None where the camera sees no lit point.
    Steps 1 to 4 of the module's image formation; ``tool`` is an end mill or
    any :class:`Surface` (the calibration target, ``scanner.twin.calib_render``).
    """
    cam = rig.calibration.cameras[camera]
    surface = _surface(tool)
    curve = lit_curve(surface, rig, theta_deg)
    ss_u, ss_v = _cast_map(*_band_in_image(curve, rig, cam, theta_deg), cam.size_px, roi_px)
    if not ss_u.any():
        return None
    return _laser_image(surface, rig, cam, theta_deg, ss_u, ss_v)


def speckle(laser: np.ndarray, rng: np.random.Generator, opt) -> None:
    """Multiplicative speckle (grain ~ the PSF) on the laser signal ``laser``, in place."""
    if opt.speckle_contrast > 0:
        grain = cv2.GaussianBlur(rng.standard_normal(laser.shape, dtype=np.float32), (0, 0), opt.psf_sigma_px)
        grain *= opt.speckle_contrast * 2 * np.sqrt(np.pi) * opt.psf_sigma_px  # unit std after the blur
        laser *= np.maximum(1 + grain, 0)


def sensor(signal: np.ndarray, rng: np.random.Generator, opt) -> np.ndarray:
    """The frame the sensor reads out of ``signal`` (electrons, float32 (H, W), overwritten)."""
    return _sensor(signal, rng.standard_normal(signal.shape, dtype=np.float32), opt)


def _stray_light(size_px: tuple[int, int], opt, rng: np.random.Generator) -> np.ndarray:
    """Streaks and glints (electrons, float32 (H, W)) at uniformly random places, angles and lengths.

    A streak is a straight segment blurred across by ``stray_width_px``; a
    glint a round Gaussian spot of 1.5-5 px sigma. Both are laser light, so
    they are as sharp as the lens makes them and may saturate the sensor.
    """
    w, h = size_px
    out = np.zeros((h, w), np.float32)
    for _ in range(rng.poisson(opt.stray_streaks_per_frame)):
        c = rng.uniform((0, 0), (w, h))
        a = rng.uniform(0, np.pi)
        half = 0.5 * rng.uniform(*opt.stray_length_px) * np.array([np.cos(a), np.sin(a)])
        line = np.zeros((h, w), np.uint8)
        p0, p1 = np.round((c - half) * 16).astype(int), np.round((c + half) * 16).astype(int)
        cv2.line(line, tuple(map(int, p0)), tuple(map(int, p1)), 255, 1, cv2.LINE_AA, shift=4)
        out += line.astype(np.float32) * np.float32(rng.uniform(0.3, 1.0) / 255.0)
    if out.any():
        out = cv2.GaussianBlur(out, (0, 0), opt.stray_width_px)
        out *= np.float32(opt.stray_peak_e * np.sqrt(2 * np.pi) * opt.stray_width_px)  # peak 1 across -> peak_e
    for _ in range(rng.poisson(opt.stray_glints_per_frame)):
        cu, cv_ = rng.uniform((0, 0), (w, h))
        s = rng.uniform(1.5, 5.0)
        r = int(4 * s) + 1
        y = np.arange(max(int(cv_) - r, 0), min(int(cv_) + r + 1, h), dtype=np.float32)[:, None]
        x = np.arange(max(int(cu) - r, 0), min(int(cu) + r + 1, w), dtype=np.float32)[None, :]
        if y.size and x.size:
            spot = np.exp(-((x - cu) ** 2 + (y - cv_) ** 2) / (2 * s * s))
            out[int(y[0, 0]):int(y[-1, 0]) + 1, int(x[0, 0]):int(x[0, -1]) + 1] += np.float32(
                rng.uniform(0.5, 2.0) * opt.stray_peak_e) * spot
    return out


def _sensor(signal: np.ndarray, z: np.ndarray, opt) -> np.ndarray:
    """Shot and read noise (Gaussian, variance = signal + read^2), saturation, quantisation.

    ``z`` is standard normal noise, overwritten. OpenCV's element-wise ops
    because this runs over every pixel of every frame.
    """
    var = cv2.add(signal, float(opt.read_noise_e ** 2))
    cv2.sqrt(var, var)
    cv2.multiply(var, z, z)
    cv2.add(z, signal, z)
    np.maximum(z, 0, out=z)
    scale = opt.max_dn / opt.full_well_e
    if opt.bit_depth == 8:
        return cv2.convertScaleAbs(z, alpha=scale)  # rounds and saturates at 255
    return np.minimum(z * scale + 0.5, opt.max_dn).astype(np.uint16)


def _add(dst: np.ndarray, patch: np.ndarray, u0: int, v0: int) -> None:
    """``dst[v0:, u0:] += patch``, clipped to ``dst``."""
    h, w = dst.shape
    ph, pw = patch.shape
    a0, b0 = max(v0, 0), max(u0, 0)
    a1, b1 = min(v0 + ph, h), min(u0 + pw, w)
    if a1 > a0 and b1 > b0:
        dst[a0:a1, b0:b1] += patch[a0 - v0:a1 - v0, b0 - u0:b1 - u0]


def true_stripe_px(tool, rig: Rig, camera: str, theta_deg: float) -> np.ndarray:
    """The true lit curve as the camera sees it (N, 2) px: for extraction tests and benchmarks only.

    Points of the sheet's centre plane that the projector lights and the
    camera sees (no occluder on the way), projected with ``cv2.projectPoints``
    and kept inside the image, in fan order.
    """
    surface = _surface(tool)
    cam = rig.calibration.cameras[camera]
    curve = lit_curve(surface, rig, theta_deg)
    R = rz(theta_deg)
    seen = unblocked(surface, curve.points_mm, curve.normals, R @ cam.centre_mm)
    uv = cam.project(curve.points_mm[seen] @ R)  # tool -> machine: R.T @ p
    w, h = cam.size_px
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
    return uv[inside]
