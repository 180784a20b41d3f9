"""Standard uncertainties (formats.md ``NAME_u``) on exact analytic tools: where they are, what they follow.

Clouds cast from exact profiles with Gaussian point noise: the truth is known,
so the coverage (true error within 2 u) is measured, not assumed; the suite's
coverage on rendered scans is bench/bench_classes.py's to report.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import AnalyticMill, cast_cloud  # noqa: E402

from scanner.geometry import GeometryParams, analyse_geometry
from scanner.geometry.uncertainty import UncertaintyParams, calibration_floor_mm
from scanner.result_format import TOOTH_KEYS

Z = [3.0, 5.0, 7.0]
MEASURED = ("edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg")


def _analyse(noise_mm, seed, params=GeometryParams()):
    mill = AnalyticMill()
    cloud = cast_cloud(mill, (0.0, 10.0), dz_mm=0.025, noise_mm=noise_mm, seed=seed)
    return mill, analyse_geometry(cloud, Z, params)[0]


def _pairs(doc, mill):
    """(value, u, error) of every section tooth value, teeth matched to truth by edge angle."""
    out = []
    for s in doc["sections"]:
        truth = mill.truth(s["z_mm"])
        for t in s["teeth"]:
            u = min(truth, key=lambda v: abs((v["edge_angle_deg"] - t["edge_angle_deg"] + 180) % 360 - 180))
            for k in MEASURED:
                if t[k] is not None:
                    out.append((k, t[f"{k}_u"], t[k] - u[k]))
    return out


@pytest.fixture(scope="module")
def noisy():
    return [_analyse(0.006, seed) for seed in range(3)]


def test_every_measured_value_carries_its_uncertainty_and_a_null_value_a_null_one(noisy):
    mill, doc = noisy[0]
    for t in doc["teeth"]:
        for k in (*TOOTH_KEYS, "helix_deg"):
            assert (t[k] is None) == (t[f"{k}_u"] is None), k
            if t[k] is not None:
                assert 0 < t[f"{k}_u"] < 1.0, (k, t[f"{k}_u"])
    for s in doc["sections"]:
        for k in ("diameter_mm", "runout_mm", "envelope_diameter_mm"):
            assert (s[k] is None) == (s[f"{k}_u"] is None), k
        assert s["diameter_mm_u"] == pytest.approx(2 * max(s["teeth"], key=lambda t: t["edge_distance_mm"])
                                                   ["edge_distance_mm_u"])
    tool = doc["tool"]
    assert tool["diameter_mm_u"] == doc["sections"][0]["diameter_mm_u"]
    assert 0 < tool["helix_deg_u"] < 0.2 and tool["runout_mm_u"] > 0


def test_the_true_error_lies_within_two_u_for_nearly_every_value(noisy):
    pairs = [p for mill, doc in noisy for p in _pairs(doc, mill)]
    assert len(pairs) >= 3 * 3 * 4 * 4 * 0.9
    inside = [abs(e) <= 2 * u for _, u, e in pairs]
    assert np.mean(inside) >= 0.9, [(k, round(u, 4), round(e, 4)) for (k, u, e), ok in zip(pairs, inside) if not ok]
    # and it is no blanket: the angles' u is a few tenths of a degree, the edges' a few um
    angles = [u for k, u, _ in pairs if k.endswith("_deg")]
    edges = [u for k, u, _ in pairs if k == "edge_distance_mm"]
    assert np.median(angles) < 0.4 and np.median(edges) < 0.006


def test_the_fit_s_own_part_follows_the_point_noise_and_covers_its_error():
    # floors off: what is left is the fit's (Type A) uncertainty alone
    fit_only = GeometryParams(uncertainty=UncertaintyParams(angle_floor_deg=0.0, length_floor_mm=0.0,
                                                             helix_floor_deg=0.0))
    (m_lo, low), (m_hi, high) = (_analyse(noise, 0, fit_only) for noise in (0.002, 0.012))
    for k in ("rake_deg_u", "clearance_deg_u", "edge_distance_mm_u"):
        lo = np.median([t[k] for s in low["sections"] for t in s["teeth"] if t[k] is not None])
        hi = np.median([t[k] for s in high["sections"] for t in s["teeth"] if t[k] is not None])
        assert 3.0 * lo < hi < 10.0 * lo, (k, lo, hi)  # noise x 6
    pairs = _pairs(low, m_lo) + _pairs(high, m_hi)
    assert np.mean([abs(e) <= 2 * u for _, u, e in pairs]) >= 0.85


def test_the_floors_and_the_calibration_enter_in_quadrature():
    _, base = _analyse(0.004, 1)
    cal = calibration_floor_mm({"cam0": {"reprojection_px": 0.1}, "cam1": {"reprojection_px": 0.2},
                                "laser_plane_mm": 0.003, "axis_mm": 0.004}, pixel_mm=0.02)
    assert cal == pytest.approx(math.sqrt(0.003 ** 2 + 0.004 ** 2 + 0.004 ** 2))
    _, worse = _analyse(0.004, 1, GeometryParams(uncertainty=UncertaintyParams(calibration_mm=cal)))
    for s0, s1 in zip(base["sections"], worse["sections"]):
        for t0, t1 in zip(s0["teeth"], s1["teeth"]):
            assert t1["edge_distance_mm_u"] == pytest.approx(math.hypot(t0["edge_distance_mm_u"], cal), rel=1e-6)
            assert t1["rake_deg_u"] > t0["rake_deg_u"]
    assert calibration_floor_mm(None, 0.02) == 0.0
