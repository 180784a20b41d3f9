"""The per-tooth quality word (teeth[i].quality, NC toothN.quality): measured bits and within-target bits."""
from __future__ import annotations

from scanner.trust import QUALITY_VALUES, QualityLimits, tooth_quality

FULL = {"edge_distance_mm": 6.0, "edge_distance_mm_u": 0.004, "rake_deg": 8.0, "rake_deg_u": 0.1,
        "clearance_deg": 8.0, "clearance_deg_u": 0.12, "wedge_deg": 74.0, "wedge_deg_u": 0.12,
        "helix_deg": 30.0, "helix_deg_u": 0.05}


def test_a_tooth_measured_within_every_target_sets_both_bits_of_every_value():
    assert QUALITY_VALUES == ("edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg", "helix_deg")
    assert tooth_quality(FULL) == 0x1F1F


def test_a_value_not_measured_sets_neither_bit_and_one_too_uncertain_only_its_measured_bit():
    t = dict(FULL, rake_deg=None, rake_deg_u=None, clearance_deg_u=0.2)  # 2 u = 0.4 deg > 0.25
    q = tooth_quality(t)
    assert q & 0x1F == 0b11101 and (q >> 8) & 0x1F == 0b11001
    # a value without an uncertainty (a result from elsewhere) is measured but not backed
    assert tooth_quality(dict(FULL, helix_deg_u=None)) == 0x0F1F


def test_the_bounds_are_the_expanded_uncertainty_and_configurable():
    edge_at_limit = dict(FULL, edge_distance_mm_u=0.005)          # 2 u = 10 um: within
    assert tooth_quality(edge_at_limit) & 0x100
    assert not tooth_quality(dict(FULL, edge_distance_mm_u=0.0051)) & 0x100
    assert tooth_quality(dict(FULL, edge_distance_mm_u=0.0051), QualityLimits(length_mm=0.020)) & 0x100
    assert tooth_quality({}) == 0
