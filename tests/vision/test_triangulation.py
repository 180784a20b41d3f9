"""Triangulation: the full calibrated model, the paper's eq. (1) as its special case, bad calibration."""
import dataclasses

import numpy as np
import pytest

from scanner.calibration import Camera, LaserPlane
from scanner.vision import VisionError, rz, triangulate_eq1, triangulate_line

SHEET = LaserPlane(np.array([0.0, 1.0, 0.0]), 0.0)


def eq1_camera(f_px, u0, v0, alpha_deg, d_mm, r_mm, h_mm, size=(1280, 960)):
    """The geometry eq. (1) assumes, as an OpenCV camera (see triangulate_eq1's docstring)."""
    a = np.radians(alpha_deg)
    centre = np.array([r_mm + d_mm * np.cos(a), d_mm * np.sin(a), h_mm])
    R = np.array([[np.sin(a), -np.cos(a), 0.0],      # image x: horizontal
                  [0.0, 0.0, 1.0],                   # image rows along +z
                  [-np.cos(a), -np.sin(a), 0.0]])    # optical axis: horizontal, towards (r, 0, h)
    K = np.array([[f_px, 0, u0], [0, f_px, v0], [0, 0, 1.0]])
    return Camera("eq1", size, K, np.zeros(5), R, -R @ centre)


@pytest.mark.parametrize("alpha, r, theta", [(45.0, 0.0, 0.0), (45.0, 6.0, 37.0), (30.0, 2.5, -120.0), (60.0, 0.0, 200.0)])
def test_eq1_is_the_full_model_for_its_geometry(alpha, r, theta):
    f, u0, v0, d, h = 1685.0, 640.3, 480.7, 100.0, 47.5
    cam = eq1_camera(f, u0, v0, alpha, d, r, h)
    uv = np.column_stack([np.linspace(100, 1180, 50), np.linspace(30, 930, 50)])
    full = triangulate_line(uv, cam, SHEET, theta)
    paper = triangulate_eq1(uv, theta, f, u0, v0, alpha, d, r, h)
    np.testing.assert_allclose(paper, full, atol=1e-9)
    # and the centre pixel sees the point (r, 0, h), as the paper defines r and h
    centre = triangulate_eq1(np.array([[u0, v0]]), 0.0, f, u0, v0, alpha, d, r, h)
    np.testing.assert_allclose(centre, [[r, 0.0, h]], atol=1e-12)


def head_camera():
    """A camera like the 1280x960 rig's cam0, with lens distortion."""
    s = np.sqrt(0.5)
    R = np.array([[-s, s, 0.0], [0.0, 0.0, -1.0], [-s, -s, 0.0]])
    K = np.array([[1685.0, 0, 639.5], [0, 1685.0, 479.5], [0, 0, 1]])
    return Camera("cam0", (1280, 960), K, np.array([-0.06, 0.02, 0.0003, 0.0002, 0.0]), R,
                  np.array([5.303300859, 47.5, 103.181980515]))


def test_full_model_inverts_projection_with_distortion_and_rotates_into_the_tool_frame():
    cam = head_camera()
    plane = LaserPlane(np.array([0.0, 1.0, 0.0]), -1.5)          # offset sheet
    z = np.linspace(25.0, 70.0, 200)
    p_m = np.column_stack([4.0 + 2.0 * np.sin(z / 5.0), np.full_like(z, -1.5), z])
    uv = cam.project(p_m)
    for theta in (0.0, 33.0, 271.5):
        p_tool = triangulate_line(uv, cam, plane, theta)
        np.testing.assert_allclose(p_tool, p_m @ rz(theta).T, atol=1e-7)
    # geometry.md: at theta the nominal sheet samples the tool along phi = theta
    p = triangulate_line(cam.project(np.array([[5.0, 0.0, 40.0]])), cam, SHEET, 30.0)
    assert np.degrees(np.arctan2(p[0, 1], p[0, 0])) == pytest.approx(30.0, abs=1e-6)


def test_rays_missing_the_plane_are_nan_and_empty_input_is_empty():
    cam = head_camera()
    edge_on = LaserPlane(cam.R[0] / np.linalg.norm(cam.R[0]), float(cam.R[0] @ cam.centre_mm))
    out = triangulate_line(np.array([[639.5, 479.5]]), cam, edge_on, 0.0)   # plane contains the ray
    assert np.isnan(out).all()
    behind = LaserPlane(np.array([1.0, 0.0, 0.0]), 200.0)                     # plane behind the camera
    assert np.isnan(triangulate_line(np.array([[639.5, 479.5]]), cam, behind, 0.0)).all()
    assert triangulate_line(np.zeros((0, 2)), cam, SHEET, 0.0).shape == (0, 3)


@pytest.mark.parametrize("field", ["K", "dist", "R", "t"])
def test_non_finite_calibration_is_a_one_line_error(field):
    cam = head_camera()
    bad = np.array(getattr(cam, field), float)
    bad.flat[0] = np.nan
    cam = dataclasses.replace(cam, **{field: bad})
    with pytest.raises(VisionError, match=f"camera cam0: calibration {field} is not finite") as exc:
        triangulate_line(np.array([[600.0, 400.0]]), cam, SHEET, 0.0)
    assert "\n" not in str(exc.value)


def test_non_finite_laser_plane_or_angle_is_an_error():
    cam = head_camera()
    with pytest.raises(VisionError, match="laser plane"):
        triangulate_line(np.array([[600.0, 400.0]]), cam, LaserPlane(np.array([0.0, np.nan, 0.0]), 0.0), 0.0)
    with pytest.raises(VisionError, match="axis angle"):
        triangulate_line(np.array([[600.0, 400.0]]), cam, SHEET, float("inf"))
