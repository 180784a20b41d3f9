"""The trust gate (scanner.trust): each check refuses what it is for and passes a consistent scan."""
from __future__ import annotations

import copy

import pytest

from scanner.trust import ScanNotTrusted, TrustLimits, distrust
from scanner.wear.reference import Reference


def _doc(n=4, helix=30.0, radius=6.0, pitch_jitter=(0.0, 0.0, 0.0, 0.0), turn_deg=358.0):
    teeth = [{"index": i, "edge_angle_deg": (10.0 + 360.0 * i / n + pitch_jitter[i % len(pitch_jitter)]) % 360.0,
              "edge_distance_mm": radius, "helix_deg": helix} for i in range(n)]
    teeth.sort(key=lambda t: t["edge_angle_deg"])
    return {"tool": {"flutes": n, "diameter_mm": 2 * radius, "runout_mm": 0.0, "helix_deg": helix}, "teeth": teeth,
            "analysis": {"turn_deg": turn_deg, "step_deg": 2.0}}


CLEAN = {"fusion": {"averaged": 70000, "single": 50000, "disagreed": 40},
         "stray": {"points": 350000, "unconfirmed": 150000, "outside_envelope": 900}}
FAMILY = Reference(source="family endmill-4f-d12", kind="nominal", flutes=4, diameter_mm=12.0, rake_deg=8.0,
                   clearance_deg=8.0, wedge_deg=74.0, helix_deg=30.0, diameter_tol_mm=0.05, angle_tol_deg=1.0)


def test_a_consistent_scan_passes_with_and_without_its_family():
    assert distrust(_doc(), CLEAN) == []
    assert distrust(_doc(), CLEAN, FAMILY) == []
    # variable pitch and helix within what such tools have
    doc = _doc(pitch_jitter=(0.0, 8.0, -3.0, 5.0))
    doc["teeth"][1]["helix_deg"] = 32.0
    assert distrust(doc, CLEAN, FAMILY) == []


def test_cameras_contradicting_each_other_refuse():
    stats = copy.deepcopy(CLEAN)
    stats["fusion"].update(averaged=1000, disagreed=9000)
    (reason,) = distrust(_doc(), stats)
    assert "contradict each other on 90 %" in reason


def test_a_scan_that_is_mostly_stray_light_refuses():
    stats = copy.deepcopy(CLEAN)
    stats["stray"].update(unconfirmed=300000)
    (reason,) = distrust(_doc(), stats)
    assert "86 % of the laser-line points were stray light" in reason


def test_many_points_beyond_the_envelope_refuse():
    stats = copy.deepcopy(CLEAN)
    stats["stray"].update(outside_envelope=10000, envelope_radius_mm=6.0)
    (reason,) = distrust(_doc(), stats)
    assert "5.0 % of the points the scan confirms lie beyond the tool's envelope (6.000 mm radius" in reason


def test_edges_far_apart_in_radius_refuse():
    doc = _doc()
    doc["tool"].update(diameter_mm=145.2, runout_mm=27.2)
    assert any("not the edges of one tool" in r for r in distrust(doc, CLEAN))


def test_teeth_disagreeing_on_helix_or_pitch_refuse():
    doc = _doc(n=13)
    for t, h in zip(doc["teeth"], [30, -11, 42, 30, 29, 86, -5, 31, 30, 30, 12, 30, 30]):
        t["helix_deg"] = float(h)
    reasons = distrust(doc, CLEAN)
    assert any("disagree on the helix" in r and "tooth 1 -11.0 deg" in r for r in reasons)
    doc = _doc(pitch_jitter=(0.0, 25.0, 0.0, 0.0))
    (reason,) = distrust(doc, CLEAN)
    assert "pitch varies" in reason


@pytest.mark.parametrize("change, words", [
    (dict(n=13), "13 flutes measured, the family (family endmill-4f-d12) has 4"),
    (dict(radius=65.0), "diameter 130.000 mm measured, the family (family endmill-4f-d12) allows"),
    (dict(radius=5.0), "diameter 10.000 mm measured"),
    (dict(helix=-11.0), "helix -11.0 deg measured, the family (family endmill-4f-d12) has 30 deg"),
])
def test_what_the_family_rules_out_refuses(change, words):
    reasons = distrust(_doc(**change), CLEAN, FAMILY)
    assert any(words in r for r in reasons), reasons


def test_a_partial_turn_is_not_refused_for_missing_teeth_but_for_a_wrong_helix():
    assert distrust(_doc(n=1, turn_deg=58.0), CLEAN, FAMILY) == []
    (reason,) = distrust(_doc(n=1, helix=8.2, turn_deg=58.0), CLEAN, FAMILY)
    assert "helix 8.2 deg" in reason


def test_limits_are_the_ones_used_and_the_error_lists_every_reason():
    stats = copy.deepcopy(CLEAN)
    stats["fusion"].update(averaged=1000, disagreed=60)   # 5.7 %
    assert distrust(_doc(), stats) == []
    assert distrust(_doc(), stats, limits=TrustLimits(max_contradicted=0.05))
    exc = ScanNotTrusted(["first", "second"])
    assert exc.reasons == ["first", "second"] and str(exc) == "the scan cannot back a result: first; second"
