"""Extraction, triangulation and fusion on the optical twin's frames, against its truth."""
import numpy as np
from scipy.spatial import cKDTree

from scanner.tool_model import signed_distance_mm
from scanner.twin import render_frame, true_stripe_px
from scanner.vision import VisionParams, extract_line, fuse_lines, step_lines
from scanner.vision.synthetic import distance_to_polyline_px


def centre_errors(img, truth):
    lc = extract_line(img)
    d = distance_to_polyline_px(lc.uv_px, truth, max_segment_px=3.0)   # the truth has shadow gaps
    return lc, d, (cKDTree(lc.uv_px).query(truth)[0] <= 1.5).mean()


def test_centres_on_twin_frames(twin):
    tool, rig, frames = twin
    for (th, cam), img in frames.items():
        lc, d, cov = centre_errors(img, true_stripe_px(tool, rig, cam, th))
        assert np.sqrt(np.mean(d ** 2)) <= 0.06 and np.percentile(d, 99) <= 0.2, (th, cam)
        assert cov >= 0.85, (th, cam)


def test_centres_on_a_saturated_twin_frame(twin):
    tool, rig, _ = twin
    hot = rig.with_optics(laser_e=5 * rig.optics.laser_e)
    img = render_frame(tool, hot, "cam1", 10.0, seed=7)
    assert (img == hot.optics.max_dn).sum() > 1000                      # flat tops along the line
    lc, d, cov = centre_errors(img, true_stripe_px(tool, hot, "cam1", 10.0))
    assert np.sqrt(np.mean(d ** 2)) <= 0.08 and cov >= 0.85


def test_fused_points_lie_on_the_tool_within_micrometres(twin):
    tool, rig, frames = twin
    calib = rig.calibration
    for th in sorted({th for th, _ in frames}):
        lines = step_lines(4, th, {cam: frames[(th, cam)] for cam in calib.cameras}, calib, VisionParams())
        assert [ln.camera for ln in lines] == list(calib.cameras) and all(ln.theta_deg == th for ln in lines)
        fused, counts = fuse_lines(lines)
        d_um = np.abs(signed_distance_mm(tool, fused.xyz_mm)) * 1e3
        assert np.median(d_um) <= 3.0 and np.percentile(d_um, 99) <= 15.0, th
        assert counts.averaged > 0.3 * len(fused)
    missed = step_lines(5, 10.0, {"cam0": frames[(10.0, "cam0")]}, calib, VisionParams())
    assert len(missed[0]) > 0 and len(missed[1]) == 0 and missed[1].reason == "frame missing"
