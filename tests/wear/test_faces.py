"""Face directions along the flute and their placement on a section's own profile (scanner.wear.faces)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from scanner.tool_model import load_tool
from scanner.wear.faces import place_faces, tooth_faces
from scanner.wear.frame import clearance_deg, rake_deg
from scanner.wear.model_inputs import model_sections


def _dense(poly: np.ndarray, near: np.ndarray, step_mm: float = 0.004, reach_mm: float = 3.5) -> np.ndarray:
    """The closed polygon resampled every ``step_mm``, the part within ``reach_mm`` of ``near``."""
    a, b = poly, np.roll(poly, -1, axis=0)
    pts = [a[i] + f * (b[i] - a[i]) for i in range(len(a))
           for f in np.linspace(0.0, 1.0, max(2, int(np.linalg.norm(b[i] - a[i]) / step_mm)), endpoint=False)]
    pts = np.array(pts)
    return pts[np.linalg.norm(pts - near, axis=1) < reach_mm]


def _turn(v: np.ndarray, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def test_a_land_fitted_on_the_chamfer_is_put_back_as_the_profiles_show_it():
    tool = load_tool("endmill_4f_12_chamfered")  # every tooth chamfered from z = 44 (tooth 3: 48) on
    sharp_sec, worn_sec = model_sections(tool, [40.0, 50.0])
    for sharp, worn in zip(sharp_sec.teeth, worn_sec.teeth):
        # what geometry gives when the land's fit lands on the chamfer's blurred tail
        chain = _dense(worn_sec.profile_xy_mm, worn.edge_xy_mm)
        bad = SimpleNamespace(index=worn.index, edge_xy_mm=worn.edge_xy_mm + np.array([0.05, -0.02]),
                              rake_dir=worn.rake_dir, clearance_dir=_turn(worn.clearance_dir, 10.0),
                              rake_window_mm=worn.rake_window_mm, clearance_window_mm=0.5, profile_xy_mm=chain)
        good = SimpleNamespace(index=sharp.index, edge_xy_mm=sharp.edge_xy_mm, rake_dir=sharp.rake_dir,
                               clearance_dir=sharp.clearance_dir, rake_window_mm=sharp.rake_window_mm,
                               clearance_window_mm=sharp.clearance_window_mm,
                               profile_xy_mm=_dense(sharp_sec.profile_xy_mm, sharp.edge_xy_mm))
        faces = tooth_faces([bad, good])[worn.index]  # the profiles support the true land, not the tilted fit
        assert faces == pytest.approx((rake_deg(sharp.edge_xy_mm, sharp.rake_dir),
                                       clearance_deg(sharp.edge_xy_mm, sharp.clearance_dir),
                                       sharp.rake_window_mm, sharp.clearance_window_mm), abs=1e-9)
        edge, r_f, c_f, scatter = place_faces(chain, bad.edge_xy_mm, *faces)
        assert scatter < 0.001  # an exact profile lies on its faces
        assert np.linalg.norm(edge - worn.edge_xy_mm) < 0.002   # the chamfer removed the true edge: 64 um wrong before
        assert math.degrees(math.acos(min(1.0, c_f @ worn.clearance_dir))) < 0.05
        assert math.degrees(math.acos(min(1.0, r_f @ worn.rake_dir))) < 0.05


def test_too_few_profile_points_along_a_face_places_nothing():
    tool = load_tool("endmill_4f_12")
    (sec,) = model_sections(tool, [40.0])
    t = sec.teeth[0]
    few = t.edge_xy_mm + 0.05 * np.array([t.rake_dir, t.clearance_dir])  # two points, one per face
    angles = (rake_deg(t.edge_xy_mm, t.rake_dir), clearance_deg(t.edge_xy_mm, t.clearance_dir))
    assert place_faces(few, t.edge_xy_mm, *angles, t.rake_window_mm, t.clearance_window_mm) is None
