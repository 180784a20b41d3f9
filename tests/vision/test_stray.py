"""Stray light out of the cloud (scanner.vision.stray) on lines of a known surface with random stray points."""
from __future__ import annotations

import numpy as np
import pytest

from scanner.cloud import LaserLine
from scanner.vision.fusion import order_along_sheet
from scanner.vision.stray import StrayParams, reject_stray

R_MM = 5.0


def _line(step: int, theta_deg: float, camera: str, rng, n_true: int = 200, n_stray: int = 0,
          z_mm=(0.0, 20.0)) -> tuple[LaserLine, np.ndarray]:
    """A cylinder's line at axis angle theta (the sheet through the axis, tool frame) plus stray points
    at random places of the same sheet; returns the line and which of its points are true."""
    phi = np.radians(-theta_deg)          # the sheet's direction in the tool frame
    u = np.array([np.cos(phi), np.sin(phi)])
    z_t = rng.uniform(*z_mm, n_true)
    true = np.column_stack([R_MM * u[0] + rng.normal(0, 0.005, n_true), R_MM * u[1] + rng.normal(0, 0.005, n_true),
                            z_t])
    s = rng.uniform(-30, 30, n_stray)
    stray = np.column_stack([s * u[0], s * u[1], rng.uniform(-5, 25, n_stray)])
    xyz = np.concatenate([true, stray])
    is_true = np.r_[np.ones(n_true, bool), np.zeros(n_stray, bool)]
    order = order_along_sheet(xyz)
    n = len(xyz)
    return LaserLine(step, theta_deg, camera, xyz[order], np.zeros((n, 2)), np.ones(n)), is_true[order]


def _scan(step_deg=2.0, sweep_deg=360.0, n_stray=20, seed=1, drop=()):
    rng = np.random.default_rng(seed)
    lines, truth = [], {}
    for k, th in enumerate(np.arange(0.0, sweep_deg - 1e-9, step_deg)):
        for cam in ("cam0", "cam1"):
            if (k, cam) in drop:
                lines.append(LaserLine.empty(k, float(th), cam, "frame missing"))
                continue
            ln, t = _line(k, float(th), cam, rng, n_stray=n_stray)
            lines.append(ln)
            truth[(k, cam)] = t
    return lines, truth


def _kept(lines_in, lines_out, truth):
    kept_true = kept_stray = all_true = all_stray = 0
    for a, b in zip(lines_in, lines_out):
        t = truth.get((a.step, a.camera))
        if t is None:
            continue
        keep = np.isin(a.xyz_mm.view([("", a.xyz_mm.dtype)] * 3), b.xyz_mm.view([("", b.xyz_mm.dtype)] * 3)).ravel()
        kept_true += int((keep & t).sum())
        kept_stray += int((keep & ~t).sum())
        all_true += int(t.sum())
        all_stray += int((~t).sum())
    return kept_true / all_true, kept_stray / max(all_stray, 1)


def test_stray_points_go_surface_points_stay():
    lines, truth = _scan()
    out, counts = reject_stray(lines)
    true_kept, stray_kept = _kept(lines, out, truth)
    assert true_kept > 0.995
    assert stray_kept < 0.01
    assert counts.envelope_radius_mm == pytest.approx(R_MM, abs=0.05)
    assert counts.points == sum(len(ln) for ln in lines)
    assert counts.unconfirmed + counts.outside_envelope == sum(len(a) - len(b) for a, b in zip(lines, out))
    for a, b in zip(lines, out):     # order along the sheet and the lines' order are kept
        assert (a.step, a.camera) == (b.step, b.camera)
        assert np.all(np.diff(b.xyz_mm[:, 2]) >= 0)


def test_clean_lines_lose_nothing_and_a_full_turn_wraps():
    lines, truth = _scan(n_stray=0)
    out, counts = reject_stray(lines)
    assert counts.unconfirmed == 0 and counts.outside_envelope == 0
    assert [len(a) for a in lines] == [len(b) for b in out]   # the first and last steps confirm each other


def test_a_missed_frame_does_not_count_against_its_neighbours():
    lines, truth = _scan(n_stray=0, drop={(10, "cam0"), (11, "cam1")})
    out, counts = reject_stray(lines)
    assert counts.unconfirmed == 0
    assert [len(a) for a in lines] == [len(b) for b in out]


def test_a_partial_turn_keeps_its_end_steps():
    lines, truth = _scan(sweep_deg=60.0, n_stray=20)
    out, _ = reject_stray(lines)
    true_kept, stray_kept = _kept(lines, out, truth)
    assert true_kept > 0.99 and stray_kept < 0.02
    ends = [b for b in out if b.step in (0, 29)]
    assert all(len(b) >= 195 for b in ends)      # one neighbour and the other camera confirm them


def test_only_stray_light_leaves_an_empty_line_with_the_reason():
    lines, _ = _scan(n_stray=0)
    rng = np.random.default_rng(5)
    junk, _ = _line(7, lines[14].theta_deg, "cam0", rng, n_true=0, n_stray=50)
    lines[14] = junk
    out, counts = reject_stray(lines)
    assert len(out[14]) == 0 and "stray light" in out[14].reason
    assert counts.unconfirmed + counts.outside_envelope == 50


def test_the_confirming_distance_scales_with_the_step():
    coarse, truth = _scan(step_deg=6.0, n_stray=20, seed=2)
    out, _ = reject_stray(coarse)
    true_kept, stray_kept = _kept(coarse, out, truth)
    assert true_kept > 0.995 and stray_kept < 0.03
    strict, _ = reject_stray(coarse, StrayParams(tol_steps=0.01, min_tol_mm=0.001))
    assert sum(len(b) for b in strict) < 0.1 * sum(len(a) for a in coarse)  # the parameter is the one used
