"""Analytic laser-stripe images with exactly known centres: test and benchmark input only.

A stripe is a Gaussian of known ``sigma_px`` across a known polyline (dense, so
that it is the curve to well under 1e-3 px), sampled at pixel centres, with
optional clipping (saturation), additive noise, multiplicative speckle and
ghost stripes (reflections, double peaks). The truth is the polyline itself;
:func:`distance_to_polyline_px` measures extracted centres against it.
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from scanner.calibration import Camera

__all__ = ["curve_px", "stripe_image", "distance_to_polyline_px", "look_at_camera"]


def look_at_camera(name: str, centre_mm, target_mm, up_mm, f_px: float, size_px: tuple[int, int],
                   dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> Camera:
    """A pinhole camera at ``centre_mm`` looking at ``target_mm``, image "up" towards ``up_mm``."""
    c, target, up = (np.asarray(v, float) for v in (centre_mm, target_mm, up_mm))
    z = (target - c) / np.linalg.norm(target - c)
    y = -up + np.dot(up, z) * z           # image rows run down
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.vstack([x, y, z])
    w, h = size_px
    K = np.array([[f_px, 0.0, (w - 1) / 2], [0.0, f_px, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(name, (w, h), K, np.asarray(dist, float), R, -R @ c)


def curve_px(kind: str, size_px: tuple[int, int], step_px: float = 0.05) -> np.ndarray:
    """A dense test curve (N, 2) in pixels: ``steep``, ``slant30``, ``slant45``, ``flat`` or ``corner``."""
    w, h = size_px
    m = 0.04 * min(w, h)
    if kind == "steep":       # near vertical, gently bending (the flank of a tool)
        v = np.arange(m, h - m, step_px)
        pts = np.column_stack([0.5 * w + 0.08 * w * np.sin(v / (0.2 * h)), v])
    elif kind in ("slant30", "slant45"):   # straight, 30 / 45 deg from horizontal
        ang = np.radians(30 if kind == "slant30" else 45)
        L = min((w - 2 * m) / np.cos(ang), (h - 2 * m) / np.sin(ang))
        t = np.arange(-L / 2, L / 2, step_px)
        pts = np.column_stack([0.5 * w + t * np.cos(ang), 0.5 * h + t * np.sin(ang)])
    elif kind == "flat":      # near horizontal, bending (the paper's hard case for row analysis)
        u = np.arange(m, w - m, step_px)
        pts = np.column_stack([u, 0.5 * h + 0.03 * (u - 0.5 * w) + 0.05 * h * np.sin(u / (0.15 * w))])
    elif kind == "corner":    # down the flank, round a 40 px corner, across the end face
        r = 40.0
        v = np.arange(m, 0.7 * h, step_px)
        a = np.arange(0, np.pi / 2, step_px / r)
        u2 = np.arange(0.6 * w + r, w - m, step_px)
        pts = np.concatenate([np.column_stack([np.full_like(v, 0.6 * w), v]),
                              np.column_stack([0.6 * w + r - r * np.cos(a), 0.7 * h + r * np.sin(a)]),
                              np.column_stack([u2, np.full_like(u2, 0.7 * h + r)])])
    else:
        raise ValueError(f"unknown curve kind {kind!r}")
    return pts


def distance_to_polyline_px(points: np.ndarray, curve: np.ndarray, beyond_ends: bool = False,
                            max_segment_px: float = np.inf):
    """Distance (N,) of points to a dense polyline (nearest vertex, then its two segments).

    Segments longer than ``max_segment_px`` are gaps of the curve (a shadow):
    only their end vertices count. With ``beyond_ends`` also a mask of points
    whose foot lies past either end.
    """
    points = np.asarray(points, float).reshape(-1, 2)
    best = np.full(len(points), np.inf)
    beyond = np.zeros(len(points), bool)
    if len(points):
        _, j = cKDTree(curve).query(points)
        for a, b in ((j - 1, j), (j, j + 1)):
            a, b = np.clip(a, 0, len(curve) - 1), np.clip(b, 0, len(curve) - 1)
            pa, seg = curve[a], curve[b] - curve[a]
            ll = np.maximum(np.sum(seg * seg, axis=1), 1e-300)
            t = np.sum((points - pa) * seg, axis=1) / ll
            t = np.where(ll > max_segment_px ** 2, np.round(np.clip(t, 0, 1)), t)
            d = np.linalg.norm(points - pa - np.clip(t, 0, 1)[:, None] * seg, axis=1)
            past = ((a == 0) & (t < 0)) | ((b == len(curve) - 1) & (t > 1))
            beyond = np.where(d < best, past, beyond)
            best = np.minimum(best, d)
    return (best, beyond) if beyond_ends else best


def stripe_image(curve: np.ndarray, size_px: tuple[int, int], sigma_px: float = 1.5,
                 amplitude_dn: float = 180.0, background_dn: float = 10.0, noise_dn: float = 2.0,
                 speckle: float = 0.0, ghosts: tuple[tuple[float, float, float, float], ...] = (),
                 dtype=np.uint8, seed: int = 0) -> np.ndarray:
    """Render a Gaussian stripe along ``curve``; values above the dtype maximum clip (saturate).

    ``ghosts``: (offset_px across the curve, relative amplitude, start, end as
    fractions of the curve length) -- parallel false stripes (reflections,
    double peaks). ``speckle``: relative sigma of a multiplicative, ~1 px
    correlated noise on the laser light.
    """
    w, h = size_px
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float64)
    sources = [(curve, 1.0)]
    if ghosts:
        tang = np.gradient(curve, axis=0)
        nrm = np.column_stack([-tang[:, 1], tang[:, 0]]) / np.linalg.norm(tang, axis=1, keepdims=True)
        for off, rel, f0, f1 in ghosts:
            sl = slice(int(f0 * len(curve)), int(f1 * len(curve)))
            sources.append((curve[sl] + off * nrm[sl], rel))
    reach = int(np.ceil(6 * sigma_px)) + 1
    for pts, rel in sources:
        band = np.zeros((h, w), np.uint8)
        ij = np.round(pts[::max(1, int(0.5 / 0.05))]).astype(int)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        band[ij[ok, 1], ij[ok, 0]] = 1
        band = cv2.dilate(band, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
        vv, uu = np.nonzero(band)
        d, past = distance_to_polyline_px(np.column_stack([uu, vv]).astype(float), pts, beyond_ends=True)
        # the light ends sharply at the curve's ends, as at an occluding edge
        val = np.where(past, 0.0, rel * amplitude_dn * np.exp(-0.5 * (d / sigma_px) ** 2))
        img[vv, uu] = np.maximum(img[vv, uu], val)
    if speckle > 0:
        field = cv2.GaussianBlur(rng.standard_normal((h, w)), (0, 0), 0.7)
        field *= speckle / field.std()
        img *= np.clip(1.0 + field, 0.0, None)
    img += background_dn + noise_dn * rng.standard_normal((h, w))
    top = np.iinfo(dtype).max
    return np.clip(np.round(img), 0, top).astype(dtype)
