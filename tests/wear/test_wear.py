"""Wear per tooth and section on exact polygons."""
import math

import numpy as np
import pytest

from scanner.wear import WearParams, wear_per_tooth
from scanner.wear.polygon import area, clip_convex, line_intervals

FINE = WearParams(tol_mm=1e-5)


def _tooth_wear(section, params=FINE):
    return wear_per_tooth([section], None, params)["sections"][0]["teeth"][0]


def test_chamfer_wear(tooth):
    a, b = 0.1, 0.2
    t = tooth(chamfer=(a, b))
    w = _tooth_wear(t.section())
    assert w["rake_wear_mm"] == pytest.approx(a, abs=3e-4)
    assert w["flank_wear_mm"] == pytest.approx(b, abs=3e-4)
    # bisector x = y (oblique) meets the chamfer x / a + y / b = 1
    s = np.linalg.norm(t.r_f + t.c_f) / (1 / a + 1 / b)
    assert w["edge_recession_mm"] == pytest.approx(s, abs=3e-4)
    lost = np.linalg.norm(t.edge) - max(np.linalg.norm(t.edge + a * t.r_f), np.linalg.norm(t.edge + b * t.c_f))
    assert w["edge_distance_loss_mm"] == pytest.approx(lost, abs=1e-6)
    assert not w["chipped"]


def test_rounded_edge_wear(tooth):
    rho = 0.05
    t = tooth(round_mm=rho)
    w = _tooth_wear(t.section())
    half = t.beta_rad / 2
    assert w["edge_recession_mm"] == pytest.approx(rho * (1 / math.sin(half) - 1), abs=3e-4)
    assert w["equivalent_radius_mm"] == pytest.approx(rho, rel=0.02)
    assert w["rake_wear_mm"] == pytest.approx(rho / math.tan(half), abs=2e-3)


def test_sharp_and_notched_flank(tooth):
    w = _tooth_wear(tooth().section())
    assert all(w[k] == pytest.approx(0.0, abs=1e-4) for k in
               ("rake_wear_mm", "flank_wear_mm", "edge_recession_mm", "edge_distance_loss_mm"))
    w = _tooth_wear(tooth(notches=[("clearance", 0.3, 0.4, 0.03)]).section())
    assert w["flank_wear_mm"] == pytest.approx(0.4, abs=3e-4)  # the land is intact only past the notch
    assert w["edge_recession_mm"] == pytest.approx(0.0, abs=1e-4)


def test_chipped_zone_along_z(tooth):
    zs = [4.0, 8.0, 12.0, 16.0, 20.0]
    secs = [tooth(chamfer=(0.05, 0.05), notches=[("rake", 0.2, 0.3, 0.05)] if z in (12.0, 16.0) else [])
            .section(z) for z in zs]
    block = wear_per_tooth(secs, None, FINE)
    t = block["teeth"][0]
    assert t["chipped_zones_mm"] == [[12.0, 16.0]]
    assert t["rake_wear_mm"] == pytest.approx(0.3, abs=3e-4)  # worst section
    flags = [s["teeth"][0]["chipped"] for s in block["sections"]]
    assert flags == [False, False, True, True, False]


def test_line_intervals_and_clipping():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    iv = line_intervals(square, np.array([-1.0, 0.5]), np.array([1.0, 0.0]), 0.0, (-5, 5))
    assert np.allclose(iv, [[1.0, 2.0]])
    # along an edge: inside within tol, including the end discs
    iv = line_intervals(square, np.array([-1.0, 0.0]), np.array([1.0, 0.0]), 0.01, (-5, 5))
    assert np.allclose(iv, [[0.99, 2.01]])
    assert len(line_intervals(square, np.array([-1.0, 1.5]), np.array([1.0, 0.0]), 0.01, (-5, 5))) == 0
    # a tolerance per edge: none on the bottom edge, a line just below it meets only the side edges' end discs
    w = math.sqrt(0.01 ** 2 - 0.005 ** 2)
    iv = line_intervals(square, np.array([-1.0, -0.005]), np.array([1.0, 0.0]), [0.0, 0.01, 0.01, 0.01], (-5, 5))
    assert np.allclose(iv, [[1.0 - w, 1.0 + w], [2.0 - w, 2.0 + w]])
    u = np.array([1.0, 1.0]) / math.sqrt(2)
    iv = line_intervals(square, np.array([0.0, 0.0]), u, 0.0, (0.0, 1.0))
    assert np.allclose(iv, [[0.0, 1.0]])  # clipped to the range
    notch = np.array([[0, 0], [3, 0], [3, 1], [2, 1], [2, 0.5], [1, 0.5], [1, 1], [0, 1]], float)
    iv = line_intervals(notch, np.array([-1.0, 0.75]), np.array([1.0, 0.0]), 0.0, (-5, 5))
    assert np.allclose(iv, [[1.0, 2.0], [3.0, 4.0]])
    half = clip_convex(notch, [(np.array([1.0, 0.0]), 1.5)])
    assert area(half) == pytest.approx(1.0 + 0.25)
    assert area(notch) == pytest.approx(2.5)


def test_plot_writes_png(tmp_path, tooth, two_teeth):
    from matplotlib.image import imread

    from scanner.wear import stock_removal
    from scanner.wear.plots import plot_stock_removal

    secs = [two_teeth(tooth(chamfer=(0.1, 0.15)), tooth(round_mm=0.04, phi_deg=210.0), z) for z in (5.0, 10.0)]
    out = plot_stock_removal(secs, stock_removal(secs, None), wear_per_tooth(secs), tmp_path / "p" / "wear.png")
    img = imread(out)
    assert img.shape[0] > 500 and img.shape[1] > 1000
    assert img[..., :3].std() > 0.05  # something drawn
