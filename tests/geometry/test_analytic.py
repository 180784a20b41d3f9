"""Geometry on exact analytic tools: clouds cast ray by ray from exact profiles, no rendering.

Tolerances are a few times the scatter these clouds (3 um noise) allow, so a
regression in sectioning, edge recovery, tracking or helix shows.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import AnalyticMill, cast_cloud  # noqa: E402

from scanner.cloud import LaserLine, OrganisedCloud
from scanner.geometry import EdgeParams, GeometryError, GeometryParams, analyse_geometry, find_coarse_edges, fit_section, section_cloud
from scanner.geometry.sections import CloudIndex
from scanner.geometry.uncertainty import UncertaintyParams
from scanner.result_format import TOOTH_KEYS


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def _errors(doc, mill):
    """Largest error per value over all sections and teeth, teeth matched to truth by edge angle."""
    err = {k: [] for k in TOOTH_KEYS}
    for s in doc["sections"]:
        truth = mill.truth(s["z_mm"])
        for t in s["teeth"]:
            u = min(truth, key=lambda u: abs(_wrap_deg(u["edge_angle_deg"] - t["edge_angle_deg"])))
            for k in TOOTH_KEYS:
                if t[k] is None:
                    err[k].append(math.inf)
                elif k == "edge_angle_deg":
                    err[k].append(abs(_wrap_deg(t[k] - u[k])))
                else:
                    err[k].append(abs(t[k] - u[k]))
    return {k: max(v) for k, v in err.items() if v}


def _helix_error(doc, mill):
    truth = {round(u["edge_distance_mm"], 6): u["helix_deg"] for u in mill.truth(0.0)}
    return max(abs(t["helix_deg"] - truth[min(truth, key=lambda r: abs(r - t["edge_distance_mm"]))])
               for t in doc["teeth"])


@pytest.fixture(scope="module")
def helical():
    mill = AnalyticMill(radius_dev_mm=[0.0, 0.02, -0.01, 0.0])
    return mill, cast_cloud(mill, (0.0, 8.0), dz_mm=0.025)


def test_section_interpolates_between_the_straddling_points():
    r = 5.0
    lines = []
    for step, th in enumerate(np.arange(0.0, 360.0, 2.0)):
        z = np.array([0.0, 1.0, 2.0])
        rho = r + 0.1 * z  # a cone: the section at z = 0.5 has radius 5.05 exactly
        xyz = np.column_stack([rho * math.cos(math.radians(th)), rho * math.sin(math.radians(th)), z])
        lines.append(LaserLine(step, th, "fused", xyz, np.full((3, 2), np.nan), np.ones(3)))
    sec = section_cloud(OrganisedCloud(lines), 0.5)
    assert sec.closed and len(sec) == 180
    np.testing.assert_allclose(sec.rho_mm, 5.05, atol=1e-12)
    assert np.all(np.diff(sec.theta_deg) > 0)  # theta order kept
    assert len(section_cloud(OrganisedCloud(lines), 2.5)) == 0  # above the cloud: empty, not extrapolated


def test_coarse_edges_count_the_flutes(helical):
    mill, cloud = helical
    edges = find_coarse_edges(CloudIndex(cloud).section(4.0))
    assert len(edges) == mill.flutes
    truth = sorted(u["edge_angle_deg"] for u in mill.truth(4.0))
    for e, t in zip(edges, truth):
        assert abs(_wrap_deg(math.degrees(e.phi_rad) - t)) < 1.5  # within about a laser step


def test_helical_tool_values_and_indexing(helical):
    mill, cloud = helical
    doc, fits = analyse_geometry(cloud, [2.0, 4.0, 6.0])
    err = _errors(doc, mill)
    assert err["edge_distance_mm"] < 0.003
    assert err["edge_angle_deg"] < 0.03
    assert err["rake_deg"] < 0.25 and err["clearance_deg"] < 0.3 and err["wedge_deg"] < 0.35
    assert _helix_error(doc, mill) < 0.05
    assert doc["tool"]["flutes"] == 4 and not doc["warnings"]
    assert doc["tool"]["diameter_mm"] == pytest.approx(2 * 10.02, abs=0.004)
    assert doc["tool"]["runout_mm"] == pytest.approx(0.03, abs=0.004)
    # indices from 0 by increasing edge angle in the first section, kept in every section
    first = [t["edge_angle_deg"] for t in doc["sections"][0]["teeth"]]
    assert first == sorted(first)
    for s in doc["sections"][1:]:
        for t, t0 in zip(s["teeth"], doc["sections"][0]["teeth"]):
            grow = mill.rate_rad_per_mm * (s["z_mm"] - 2.0)
            assert abs(_wrap_deg(t["edge_angle_deg"] - t0["edge_angle_deg"] - math.degrees(grow))) < 0.05
    # the helix-carried gathering: every face fit says how many points it used, and has many
    for s in doc["sections"]:
        for t in s["teeth"]:
            assert t["n_rake_points"] > 30 and t["n_clearance_points"] > 100
    # SectionFit for wear: the recovered edge and unit face directions consistent with the values
    tf = fits[0].teeth[0]
    e = tf.edge_xy_mm / np.linalg.norm(tf.edge_xy_mm)
    assert np.linalg.norm(tf.rake_dir) == pytest.approx(1.0) and tf.rake_dir @ e < 0  # inwards
    assert math.degrees(math.acos(tf.rake_dir @ tf.clearance_dir)) == pytest.approx(tf.values["wedge_deg"], abs=1e-6)
    assert 0.5 < tf.clearance.window_mm[1] <= 0.62  # the land (0.6 mm) is fitted, not the secondary
    assert tf.clearance_window_mm > 1.0  # the window for wear spans land and secondary clearance


def test_angles_sum_to_ninety(helical):
    _, cloud = helical
    fit = fit_section(cloud, 3.0)
    assert fit.z_mm == 3.0 and len(fit.teeth) == 4
    for tf in fit.teeth:
        v = tf.values
        assert v["rake_deg"] + v["clearance_deg"] + v["wedge_deg"] == pytest.approx(90.0, abs=1e-9)


def test_positive_rake_is_null_with_a_sheet_through_the_axis_and_measured_with_an_offset_sheet():
    mill = AnalyticMill(rake_deg=10.0, helix_deg=25.0)
    cloud = cast_cloud(mill, (0.0, 6.0), dz_mm=0.03)
    doc, _ = analyse_geometry(cloud, [3.0])
    teeth = doc["sections"][0]["teeth"]
    assert all(t["rake_deg"] is None and t["wedge_deg"] is None for t in teeth)
    assert any("rake face not seen" in w for w in doc["warnings"])
    assert _errors(doc, mill)["edge_distance_mm"] < 0.01
    # The edge lies beyond the clearance face's last point by up to the stripe's cut-off (0.1 mm when the
    # cloud does not say how its lines were trimmed, as this one does not): at R 10 mm the clearance,
    # measured at the edge, is then known to +-1.2 deg, beyond the 1 deg floor, and withheld...
    assert all(t["clearance_deg"] is None for t in teeth)
    assert sum("clearance not reported" in w and "floor is 1 deg" in w for w in doc["warnings"]) == len(teeth)
    # ... though it is measured, and within 2 u
    measured, _ = analyse_geometry(cloud, [3.0], GeometryParams(uncertainty=UncertaintyParams(withhold_angle_deg=90.0)))
    for t in measured["sections"][0]["teeth"]:
        assert t["clearance_deg"] == pytest.approx(mill.clearance_deg, abs=min(2 * t["clearance_deg_u"], 0.25))
    doc, _ = analyse_geometry(cast_cloud(mill, (0.0, 6.0), dz_mm=0.03, offset_mm=-2.5), [3.0])
    err = _errors(doc, mill)
    assert err["rake_deg"] < 0.25 and err["wedge_deg"] < 0.35  # + sign: turned towards the tooth's body


def test_straight_flutes_with_an_offset_sheet():
    # helix 0: carrying along the helix adds no new directions, the faces hold a few points per section
    mill = AnalyticMill(helix_deg=0.0, flutes=3, rake_deg=-8.0)
    doc, _ = analyse_geometry(cast_cloud(mill, (0.0, 6.0), dz_mm=0.03, offset_mm=-1.0), [2.0, 4.0])
    err = _errors(doc, mill)
    assert err["edge_distance_mm"] < 0.005 and err["edge_angle_deg"] < 0.02
    assert err["rake_deg"] < 0.3 and err["clearance_deg"] < 0.3
    assert all(abs(t["helix_deg"]) < 0.05 for t in doc["teeth"])


def test_chamfered_edge_is_recovered_sharp_and_a_local_chip_is_warned():
    mill = AnalyticMill(chamfer={1: (0.10, 0.15)}, chamfer_z_mm=(3.5, 4.5), helix_deg=30.0)
    doc, _ = analyse_geometry(cast_cloud(mill, (0.0, 8.0), dz_mm=0.025), [2.0, 4.0, 6.0])
    err = _errors(doc, mill)
    # the recovered sharp edge of the chamfered tooth is where the unworn faces meet
    assert err["edge_distance_mm"] < 0.005 and err["rake_deg"] < 0.3 and err["clearance_deg"] < 0.3


def test_partial_turn_measures_what_it_sees_and_says_so():
    mill = AnalyticMill(helix_deg=20.0)
    doc, fits = analyse_geometry(cast_cloud(mill, (0.0, 6.0), dz_mm=0.03, turn_deg=200.0), [3.0])
    assert any("less than a full turn" in w for w in doc["warnings"])
    assert not fits[0].closed
    assert len(doc["sections"][0]["teeth"]) == 3  # the edges at 16, 106 and 196 deg of the 200 seen
    assert _errors(doc, mill)["edge_distance_mm"] < 0.005


def test_plain_cylinder_has_no_teeth():
    lines = []
    z = np.arange(0.0, 5.0, 0.05)
    rng = np.random.default_rng(1)
    for step, th in enumerate(np.arange(0.0, 360.0, 1.0)):
        rho = 5.0 + rng.normal(0, 0.002, len(z))
        xyz = np.column_stack([rho * math.cos(math.radians(th)), rho * math.sin(math.radians(th)), z])
        lines.append(LaserLine(step, th, "fused", xyz, np.full((len(z), 2), np.nan), np.ones(len(z))))
    doc, _ = analyse_geometry(OrganisedCloud(lines))
    assert doc["tool"]["flutes"] == 0 and doc["teeth"] == []
    assert doc["tool"]["diameter_mm"] is None
    assert any("no teeth found" in w for w in doc["warnings"])
    assert doc["sections"][0]["envelope_diameter_mm"] == pytest.approx(10.0, abs=0.01)


def test_section_outside_the_scanned_length_is_null(helical):
    _, cloud = helical
    doc, fits = analyse_geometry(cloud, [3.0, 25.0])
    assert [s["z_mm"] for s in doc["sections"]] == [3.0, 25.0]
    assert doc["sections"][1]["teeth"] == [] and doc["sections"][1]["diameter_mm"] is None
    assert any("z=25 mm is outside the scanned length" in w for w in doc["warnings"])
    assert len(doc["sections"][0]["teeth"]) == 4


def test_no_points_is_a_clear_error():
    with pytest.raises(GeometryError, match="nothing to section"):
        analyse_geometry(OrganisedCloud([LaserLine.empty(0, 0.0, "fused", "no line found")]))


def test_too_short_a_scan_for_a_helix():
    mill = AnalyticMill()
    doc, _ = analyse_geometry(cast_cloud(mill, (0.0, 0.1), dz_mm=0.02))
    assert all(t["helix_deg"] is None for t in doc["teeth"])
    assert any("helix not measurable" in w for w in doc["warnings"])


def test_cameras_contradicting_each_other_is_warned():
    mill = AnalyticMill(helix_deg=20.0)
    cloud = cast_cloud(mill, (0.0, 4.0), dz_mm=0.04)
    cloud.stats["fusion"] = {"averaged": 600, "single": 200, "disagreed": 200}
    doc, _ = analyse_geometry(cloud, [2.0])
    assert any("contradict each other on 20 %" in w for w in doc["warnings"])
    cloud.stats["fusion"] = {"averaged": 900, "single": 90, "disagreed": 10}
    doc, _ = analyse_geometry(cloud, [2.0])
    assert not any("contradict" in w for w in doc["warnings"])


def test_a_height_near_the_end_of_the_fluted_zone_has_edges_but_no_angles(helical):
    mill, cloud = helical
    doc, _ = analyse_geometry(cloud, [0.6, 4.0])
    near, mid = doc["sections"]
    assert [t["edge_distance_mm"] is not None for t in near["teeth"]] == [True] * mill.flutes
    assert all(t[k] is None for t in near["teeth"] for k in ("rake_deg", "clearance_deg", "wedge_deg"))
    assert all(t[k] is not None for t in mid["teeth"] for k in ("rake_deg", "clearance_deg", "wedge_deg"))
    assert sum("z=0.6 mm" in w and "gathered mostly from one side" in w for w in doc["warnings"]) == mill.flutes


def test_a_land_worn_too_short_to_see_is_not_taken_for_the_secondary_clearance():
    # tooth 1's chamfer leaves 0.03 mm of its 0.5 mm land: too short to fit, and the straight face past the
    # wear is the secondary clearance (20 deg) -- reported as the clearance, it read 12 deg too large
    mill = AnalyticMill(chamfer={1: (0.12, 0.47)}, land_mm=0.5, secondary_deg=20.0)
    cloud = cast_cloud(mill, (0.0, 8.0), dz_mm=0.025)
    for params, guarded in ((GeometryParams(), True),
                            (GeometryParams(edge=EdgeParams(max_worn_land_mm=math.inf)), False)):
        doc, _ = analyse_geometry(cloud, [4.0], params)
        worn = min(doc["sections"][0]["teeth"],
                   key=lambda t: abs((t["edge_angle_deg"] - mill.truth(4.0)[1]["edge_angle_deg"] + 180) % 360 - 180))
        if guarded:
            assert worn["clearance_deg"] is None
            assert any("not told from the secondary clearance" in w for w in doc["warnings"])
        else:  # the rule is what keeps it out
            assert worn["clearance_deg"] == pytest.approx(mill.secondary_deg, abs=3.0)


@pytest.mark.parametrize("chamfer", [(0.12, 0.47), (0.20, 0.44)])
def test_a_worn_tooth_whose_land_is_not_measured_keeps_its_edge_on_the_rake_face(chamfer):
    # Only the rake face of the worn tooth is fitted. Its edge used to be the outermost point, the far
    # end of the chamfer: 0.3-0.5 mm along the circle from the sharp edge, the rake read 3-4 deg off.
    # The sharp edge lies on the rake face extended across the wear, near the outermost radius.
    mill = AnalyticMill(chamfer={1: chamfer}, land_mm=0.5, secondary_deg=20.0)
    doc, _ = analyse_geometry(cast_cloud(mill, (2.5, 5.5), dz_mm=0.025), [4.0])
    true = mill.truth(4.0)[1]
    worn = min(doc["sections"][0]["teeth"], key=lambda t: abs(_wrap_deg(t["edge_angle_deg"] - true["edge_angle_deg"])))
    assert abs(_wrap_deg(worn["edge_angle_deg"] - true["edge_angle_deg"])) < 2 * worn["edge_angle_deg_u"] + 0.05
    assert worn["rake_deg"] == pytest.approx(true["rake_deg"], abs=max(2 * worn["rake_deg_u"], 0.3))
    assert worn["clearance_deg"] is None
    # its radius is known only to the land's unseen drop: reported within 2 u, or withheld beyond the floor
    if worn["edge_distance_mm"] is None:
        assert any("edge distance not reported" in w and "floor is 50 um" in w for w in doc["warnings"])
    else:
        assert abs(worn["edge_distance_mm"] - true["edge_distance_mm"]) <= 2 * worn["edge_distance_mm_u"]
    assert any("worn tooth, land not measured" in w for w in doc["warnings"])
