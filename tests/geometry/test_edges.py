"""Edge recovery on hand-made face points: what may place an edge, and what may not.

A 10 mm radius tooth at (10, 0): clearance 6 deg, rake +15 deg, 1 um noise.
The points' key is the sheet angle that lit them (clearance side before the
edge, rake side after it), as ``CloudIndex.gather`` gives them.
"""
from __future__ import annotations

import numpy as np
import pytest

from scanner.geometry.edges import fit_tooth

EDGE = np.array([10.0, 0.0])


def _direction(psi_deg: float) -> np.ndarray:
    """Face direction at EDGE, ``psi`` from -e_t turning towards -e_r (edges.py's convention)."""
    p = np.radians(psi_deg)
    return np.array([-np.sin(p), -np.cos(p)])


def _face(psi_deg, t0, t1, n, rng, sign):
    t = np.linspace(t0, t1, n)
    pts = EDGE + t[:, None] * _direction(psi_deg) + rng.normal(0, 0.001, (n, 2))
    return pts, sign * (1e-3 + t * 1e-2)


@pytest.mark.parametrize("rake_seen", [True, False])
def test_a_far_curved_piece_on_the_rake_side_does_not_place_the_edge(rake_seen):
    rng = np.random.default_rng(4)
    clearance, kc = _face(6.0, 0.005, 0.8, 400, rng, -1)
    parts, keys = [clearance], [kc]
    if rake_seen:
        rake, kr = _face(75.0, 0.005, 1.5, 600, rng, +1)
        parts.append(rake)
        keys.append(kr)
    # A lit flute bottom 2 mm from the edge, curving away from the rake face's line
    # (the unlit rake face of a positive rake under an offset sheet).
    # (6f25 on the twin: 10-15 points 2.0-2.2 mm out, spanning 0.1-0.3 mm, a few um of scatter.)
    a = np.radians(np.linspace(0.0, 15.0, 12))
    centre = EDGE + 2.0 * _direction(75.0) + 0.6 * _direction(165.0)
    flute = centre - 0.6 * np.column_stack([np.cos(a), np.sin(a)]) @ np.array([_direction(165.0), _direction(75.0)])
    parts.append(flute + rng.normal(0, 0.003, flute.shape))
    keys.append(0.5 + np.arange(len(flute)) * 1e-3)
    q, key = np.concatenate(parts), np.concatenate(keys)
    tf = fit_tooth(q, key, EDGE, 3.0, 2.2, 0.001, 0.01)
    assert tf.values["clearance_deg"] == pytest.approx(6.0, abs=0.2)
    if rake_seen:
        assert tf.values["rake_deg"] == pytest.approx(15.0, abs=0.2)
        assert np.linalg.norm(tf.edge_xy_mm - EDGE) < 0.003
    else:
        assert tf.values["rake_deg"] is None and tf.rake_dir is None
        assert any("not seen next to the edge" in r for r in tf.reasons), tf.reasons
        # the edge stays where the measured points end, not where the flute's piece would put it
        assert np.linalg.norm(tf.edge_xy_mm - EDGE) < 0.01


def _carried_tooth(rng, dz, chip_mm=0.0):
    """Points of the tooth at EDGE at heights ``dz``, sampled sparsely near the corner as a
    2 deg scan samples it (each height's points start 10-50 um from the edge); within
    ``chip_mm`` of the edge there are none (a notch about the edge)."""
    pts, hs = [], []
    for h in dz:
        for psi, sign in ((6.0, -1), (75.0, +1)):
            t = np.arange(rng.uniform(0.01, 0.05), 0.6, 0.02)
            t = t[t > chip_mm]
            pts.append(EDGE + t[:, None] * _direction(psi) + rng.normal(0, 0.001, (len(t), 2)))
            hs.append(np.full(len(t), h))
    return np.concatenate(pts), np.concatenate(hs)


def test_the_wear_profile_leaves_out_the_heights_where_the_tooth_is_sharper():
    from scanner.geometry.edges import wear_slices

    rng = np.random.default_rng(7)
    dz = np.arange(-2.0, 2.0, 0.05)
    # a chip over dz -1..1 (0.12 mm about the edge): its unchipped neighbours are left out
    q1, h1 = _carried_tooth(rng, dz[np.abs(dz + 0.025) < 1.0], chip_mm=0.12)
    q2, h2 = _carried_tooth(rng, dz[np.abs(dz + 0.025) >= 1.0])
    q, h = np.concatenate([q1, q2]), np.concatenate([h1, h2])
    keep = wear_slices(q, h, EDGE)
    assert keep[:len(q1)].all() and not keep[len(q1):].any()
    # a sharp tooth, or one as worn all along, keeps the whole carry
    q, h = _carried_tooth(rng, dz)
    assert wear_slices(q, h, EDGE).all()
    q, h = _carried_tooth(rng, dz, chip_mm=0.08)
    assert wear_slices(q, h, EDGE).all()
    # a more worn neighbour is kept: it can only make the stock removal larger
    q1, h1 = _carried_tooth(rng, dz[dz < 1.0])
    q2, h2 = _carried_tooth(rng, dz[dz >= 1.0], chip_mm=0.12)
    assert wear_slices(np.concatenate([q1, q2]), np.concatenate([h1, h2]), EDGE).all()


def test_a_section_just_inside_a_chip_keeps_only_its_chipped_heights():
    """0.2 mm inside a chip's end the slice the section shares with the sharp heights
    looked sharp: kept with them, the corner was restored sharp and min_removal read
    23/20 um for a 115 um chip (bench_repeat.py --wear)."""
    from scanner.geometry.edges import wear_slices

    rng = np.random.default_rng(8)
    dz = np.arange(-2.0, 2.0, 0.05)
    q1, h1 = _carried_tooth(rng, dz[dz >= -0.2], chip_mm=0.12)
    q2, h2 = _carried_tooth(rng, dz[dz < -0.2])
    keep = wear_slices(np.concatenate([q1, q2]), np.concatenate([h1, h2]), EDGE)
    assert keep[:len(q1)][h1 >= 0].all() and not keep[len(q1):].any()
    # one slice reading blunter between sharp ones (it missed the corner) is not the section's
    q1, h1 = _carried_tooth(rng, dz[(dz >= 0) & (dz < 0.5)], chip_mm=0.06)
    q2, h2 = _carried_tooth(rng, dz[(dz < 0) | (dz >= 0.5)])
    assert wear_slices(np.concatenate([q1, q2]), np.concatenate([h1, h2]), EDGE).all()


def _binned_face(t, b, rng, noise_mm=0.0005):
    return t, b + rng.normal(0.0, noise_mm, len(t))


def test_a_biased_bin_next_to_the_edge_does_not_end_the_face():
    """The stripe's bias next to the edge: one bin 6 um off at 0.04 mm bent a demo tooth's
    rake face by 9.7 deg there, and its straight run (1.2 mm) ended at 0.11 mm."""
    from scanner.geometry.edges import EdgeParams, _straight_window
    rng = np.random.default_rng(0)
    t = np.linspace(0.03, 1.43, 1400)
    b = np.where(t > 1.25, -np.tan(np.radians(8.0)) * (t - 1.25), 0.0)   # the flute curve begins
    b = b + np.where(t < 0.05, 0.006, 0.0)
    start, end = _straight_window(*_binned_face(t, b, rng), 0.03, 1.43, EdgeParams(), bias_mm=0.091, corner_mm=0.03)
    assert start < 0.1 and 1.15 < end < 1.26


def test_a_short_land_still_ends_at_its_secondary_clearance():
    from scanner.geometry.edges import EdgeParams, _straight_window
    rng = np.random.default_rng(1)
    t = np.linspace(0.03, 1.0, 1000)
    b = np.where(t > 0.16, -np.tan(np.radians(12.0)) * (t - 0.16), 0.0)  # a 0.13 mm land
    start, end = _straight_window(*_binned_face(t, b, rng), 0.03, 1.0, EdgeParams(), bias_mm=0.091, corner_mm=0.03)
    assert start < 0.05 and 0.1 < end < 0.17


@pytest.mark.parametrize("chamfer_mm", [0.13, 0.2])
def test_a_chamfer_at_the_start_of_the_land_is_skipped_not_taken_for_the_land(chamfer_mm):
    """1 mm into a 100/150 um chamfer the land's first fit ended where the chamfer meets it
    (a 26 deg bend 0.13 mm out): the land was fitted on the chamfer, the edge placed 76 um
    in (bench_repeat.py --wear, one scan in four). The paper tool's 120/200 um chamfer meets
    its land 0.2 mm out: at 1 deg on the 2560 head that land was not seen at all."""
    from scanner.geometry.edges import EdgeParams, _straight_window
    rng = np.random.default_rng(2)
    t = np.linspace(0.03, 1.0, 1000)
    b = np.where(t < chamfer_mm, -np.tan(np.radians(35.0)) * (chamfer_mm - t), 0.0)   # the chamfer
    b = b + np.where(t > 0.5, -np.tan(np.radians(12.0)) * (t - 0.5), 0.0)            # the secondary
    start, end = _straight_window(*_binned_face(t, b, rng), 0.03, 1.0, EdgeParams(), bias_mm=0.091, corner_mm=0.03)
    # on the land: past the chamfer, short of the secondary, and long enough to be fitted
    assert chamfer_mm <= start and start + 0.15 < end < 0.51


@pytest.mark.parametrize("b_mm", [0.15, 0.2])
def test_a_land_behind_a_chamfer_is_fitted_on_the_land(b_mm):
    """A 0.1 mm x ``b_mm`` chamfer between the rake face and a 0.5 mm land (then a 12 deg
    steeper secondary): the faces and the edge are the unworn ones, and the land's window
    reaches past the chamfer to the secondary."""
    rng = np.random.default_rng(5)
    r_f, c_f = _direction(75.0), _direction(6.0)
    land_end = EDGE + 0.5 * c_f
    parts, keys = [], []
    t = np.arange(b_mm + 0.002, 0.5, 0.002)                               # the land
    parts.append(EDGE + t[:, None] * c_f)
    keys.append(-(1e-3 + t * 1e-2))
    t = np.arange(0.0, 0.7, 0.002)                                        # the secondary
    parts.append(land_end + t[:, None] * _direction(18.0))
    keys.append(-(1e-3 + (0.5 + t) * 1e-2))
    u = np.linspace(0.0, 1.0, 60)[:, None]                                # the chamfer, land to rake face
    parts.append(EDGE + (1 - u) * b_mm * c_f + u * 0.1 * r_f)
    keys.append(1e-4 * (u[:, 0] - 0.5))
    t = np.arange(0.102, 1.5, 0.002)                                      # the rake face
    parts.append(EDGE + t[:, None] * r_f)
    keys.append(1e-3 + t * 1e-2)
    q = np.concatenate(parts)
    q = q + rng.normal(0, 0.001, q.shape)
    tf = fit_tooth(q, np.concatenate(keys), EDGE + 0.5 * b_mm * c_f, 3.0, 2.2, 0.001, 0.01)
    assert tf.values["clearance_deg"] == pytest.approx(6.0, abs=0.2), tf.reasons
    assert tf.values["rake_deg"] == pytest.approx(15.0, abs=0.2), tf.reasons
    assert np.linalg.norm(tf.edge_xy_mm - EDGE) < 0.003
    assert b_mm < tf.clearance_window_mm
