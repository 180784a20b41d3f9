"""Proofs that the twin renders the right stripe, independent of its ray caster (issue 2, item 5).

The truth here is closed-form (a cylinder) or the tool model's exact section
polygons, projected with ``cv2.projectPoints``; the frames are read by a
minimal extractor written only for these tests (row centroid, undistort,
ray/plane, rotate into the tool frame). Frames are rendered with the rig's
full sensor model (noise, speckle, 8-bit), on a band of rows to stay fast.
"""
import os

import cv2
import numpy as np
import pytest

from scanner.tool_model import load_tool, section_mm
from scanner.twin import load_rig, render_frame

RIG = load_rig("default")  # 2560 x 1920, sheet at y = -2.5 mm


def rz(theta_deg):
    c, s = np.cos(np.radians(theta_deg)), np.sin(np.radians(theta_deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def row_centroids(img, background, half_px=4, rel=0.3):
    """Per row, the intensity centroid around the brightest pixel: (N, 2) uv px."""
    im = img.astype(float) - background.astype(float)
    peak = im.max()
    out = []
    for v in range(im.shape[0]):
        u = int(np.argmax(im[v]))
        if im[v, u] < rel * peak or u < half_px or u >= im.shape[1] - half_px:
            continue
        w = im[v, u - half_px:u + half_px + 1]
        out.append((float(np.sum(w * np.arange(u - half_px, u + half_px + 1)) / w.sum()), float(v)))
    return np.array(out)


def reconstruct(uv, camera, theta_deg, rig=RIG):
    """Stripe pixels -> tool-frame points: undistort, ray, the laser plane, Rz(theta)."""
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.dist).reshape(-1, 2)
    dirs = np.column_stack([xy, np.ones(len(xy))]) @ camera.R  # camera -> machine: R.T @ d
    c = -camera.R.T @ camera.t
    n, d = rig.calibration.laser.normal, rig.calibration.laser.d_mm
    s = (d - c @ n) / (dirs @ n)
    return (c + s[:, None] * dirs) @ rz(theta_deg).T


def frames(tool, camera, theta_deg, rows, seed, rig=RIG):
    roi = (0, rows[0], rig.calibration.cameras[camera].size_px[0], rows[1])
    img = render_frame(tool, rig, camera, theta_deg, seed=seed, roi_px=roi)
    bg = render_frame(tool, rig, camera, theta_deg, seed=seed + 1, laser_on=False)
    uv = row_centroids(img, bg)
    return uv[(uv[:, 1] >= rows[0] + 2) & (uv[:, 1] < rows[1] - 2)]


def distance_to_polyline(points, line):
    """Distance of each point (N, 2) to the polyline (M, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a[None], ab) / np.einsum("mk,mk->m", ab, ab), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None] - closest, axis=2), axis=1)


def lines_of(tool, views, rows, seed, rig=RIG):
    """(camera, theta, stripe px) for each (camera, theta) view."""
    return [(cam, theta, frames(tool, cam, theta, rows, seed + k, rig)) for k, (cam, theta) in enumerate(views)]


@pytest.fixture(scope="module")
def cylinder_lines():
    tool = load_tool("cylinder_10")
    assert tool.flutes == 0
    return tool, lines_of(tool, [("cam0", 0.0), ("cam1", 137.0)], (900, 1300), seed=10)


def test_a_cylinder_radius_within_2um(cylinder_lines):
    tool, lines = cylinder_lines
    for cam, theta, uv in lines:
        assert len(uv) > 350, f"{cam}: stripe found on only {len(uv)} rows"
        p = reconstruct(uv, RIG.calibration.cameras[cam], theta)
        err_um = 1000 * (np.median(np.hypot(p[:, 0], p[:, 1])) - tool.radius_mm)
        assert abs(err_um) < 2.0, f"{cam}: radius off by {err_um:.2f} um"


def test_b_cylinder_stripe_where_projectpoints_puts_it(cylinder_lines):
    tool, lines = cylinder_lines
    y = RIG.calibration.laser.d_mm
    z = np.linspace(20, 50, 30001)
    lit = np.column_stack([np.full_like(z, np.sqrt(tool.radius_mm ** 2 - y ** 2)), np.full_like(z, y), z])
    for cam, _, uv in lines:
        c = RIG.calibration.cameras[cam]
        rvec, _ = cv2.Rodrigues(c.R)
        true_uv = cv2.projectPoints(lit.reshape(-1, 1, 3), rvec, c.t, c.K, c.dist)[0].reshape(-1, 2)
        order = np.argsort(true_uv[:, 1])
        offset = uv[:, 0] - np.interp(uv[:, 1], true_uv[order, 1], true_uv[order, 0])
        assert abs(np.median(offset)) < 0.01, f"{cam}: stripe biased by {np.median(offset):.4f} px"
        assert np.median(np.abs(offset)) < 0.05, f"{cam}: median offset {np.median(np.abs(offset)):.4f} px"


def true_lit_curve_tool_frame(tool, theta_deg, z_list):
    """Exact sections cut by the sheet: the intersection nearest the projector (max x), tool frame."""
    y = RIG.calibration.laser.d_mm
    back = rz(theta_deg)
    pts = []
    for z in z_list:
        poly = section_mm(tool, z)
        if len(poly) == 0:
            continue
        xy_m = poly @ rz(-theta_deg)[:2, :2].T
        a, b = xy_m, np.roll(xy_m, -1, axis=0)
        cross = (a[:, 1] - y) * (b[:, 1] - y) <= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y - a[cross, 1]) / (b[cross, 1] - a[cross, 1])
        x = a[cross, 0] + t * (b[cross, 0] - a[cross, 0])
        if len(x):
            pts.append(back @ [np.nanmax(x), y, z])
    return np.array(pts)


@pytest.fixture(scope="module")
def fluted_lines():
    tool = load_tool("endmill_4f_12")
    return tool, lines_of(tool, [("cam0", 10.0), ("cam1", 55.0)], (560, 1390), seed=20)


def test_b_fluted_stripe_where_projectpoints_puts_it(fluted_lines):
    tool, lines = fluted_lines
    z0, z1 = tool.fluted_zone_mm
    for cam, theta, uv in lines:
        c = RIG.calibration.cameras[cam]
        curve = true_lit_curve_tool_frame(tool, theta, np.linspace(z0 + 0.2, z1 - 0.2, 1500)) @ rz(theta)
        rvec, _ = cv2.Rodrigues(c.R)
        true_uv = cv2.projectPoints(curve.reshape(-1, 1, 3), rvec, c.t, c.K, c.dist)[0].reshape(-1, 2)
        # continuous pieces only (a jump of the curve is a shadow or a face seen edge-on)
        pieces = np.split(true_uv, np.flatnonzero(np.linalg.norm(np.diff(true_uv, axis=0), axis=1) > 2.0) + 1)
        inside = (uv[:, 1] > true_uv[:, 1].min() + 3) & (uv[:, 1] < true_uv[:, 1].max() - 3)
        sel = uv[inside]
        assert len(sel) > 150, f"{cam}: stripe on only {len(sel)} rows"
        dist = np.min([distance_to_polyline(sel, p) if len(p) > 1 else np.full(len(sel), np.inf)
                       for p in pieces], axis=0)
        assert np.median(dist) < 0.05, f"{cam}: median offset {np.median(dist):.4f} px"


def test_c_fluted_points_on_true_section(fluted_lines):
    tool, lines = fluted_lines
    z0, z1 = tool.fluted_zone_mm
    for cam, theta, uv in lines:
        p = reconstruct(uv, RIG.calibration.cameras[cam], theta)
        p = p[(p[:, 2] > z0 + 0.2) & (p[:, 2] < z1 - 0.2)]
        assert len(p) > 150
        sample = p[np.linspace(0, len(p) - 1, 250).astype(int)]
        d_um = [1000 * distance_to_polyline(q[None, :2], np.vstack([s, s[:1]]))[0]
                for q in sample for s in [section_mm(tool, q[2])]]
        assert np.median(d_um) < 3.0, f"{cam}: median distance to the section {np.median(d_um):.2f} um"


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="campaign over a turn: set SCANHEAD_SLOW=1")
def test_points_on_the_true_sections_over_a_turn_on_every_rig():
    """(c) at 12 axis angles, both cameras, on the three rigs (about a minute)."""
    tool = load_tool("endmill_4f_12")
    z0, z1 = tool.fluted_zone_mm
    for name in ("default", "head_1280", "paper_2560"):
        rig = load_rig(name)
        h = rig.calibration.cameras["cam0"].size_px[1]
        views = [(cam, float(th)) for th in range(0, 360, 30) for cam in ("cam0", "cam1")]
        for cam, theta, uv in lines_of(tool, views, (int(0.29 * h), int(0.72 * h)), 40, rig):
            p = reconstruct(uv, rig.calibration.cameras[cam], theta, rig)
            p = p[(p[:, 2] > z0 + 0.2) & (p[:, 2] < z1 - 0.2)]
            if len(p) < 50:
                continue  # this camera sees little of the line at this angle
            sample = p[np.linspace(0, len(p) - 1, 100).astype(int)]
            d_um = [1000 * distance_to_polyline(q[None, :2], np.vstack([s, s[:1]]))[0]
                    for q in sample for s in [section_mm(tool, q[2])]]
            limit = 6.0 if name == "head_1280" else 3.0  # the 1280 head has twice the pixel footprint
            assert np.median(d_um) < limit, f"{name} {cam} {theta}: {np.median(d_um):.2f} um"
