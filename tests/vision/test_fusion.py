"""Two-camera fusion: average where both agree, keep the one the other cannot see, drop contradictions."""
import numpy as np
import pytest

from scanner.cloud import LaserLine
from scanner.vision import VisionParams, fuse_lines, order_along_sheet, step_lines
from scanner.vision.fusion import _match


def profile(z):
    return 5.0 + 0.8 * np.sin(z / 2.0)


def camera_line(name, z, noise_mm, seed, drop=None, offset=None, theta=0.0):
    rng = np.random.default_rng(seed)
    keep = np.ones(len(z), bool) if drop is None else ~((z >= drop[0]) & (z <= drop[1]))
    z = z[keep]
    x = profile(z) + noise_mm * rng.standard_normal(len(z))
    if offset is not None:
        lo, hi, dx = offset
        x = x + np.where((z >= lo) & (z <= hi), dx, 0.0)
    xyz = np.column_stack([x, np.zeros_like(z), z])
    uv = np.column_stack([np.arange(len(z)), np.arange(len(z))]).astype(float)
    return LaserLine(3, theta, name, xyz, uv, np.full(len(z), 0.8))


def test_agreeing_cameras_average_occluded_parts_come_from_the_other():
    z0 = np.arange(0.0, 20.0, 0.012)
    z1 = np.arange(0.005, 20.0, 0.013)      # the other camera samples the sheet elsewhere
    a = camera_line("cam0", z0, 0.002, 1, drop=(12.0, 14.0))
    b = camera_line("cam1", z1, 0.002, 2, drop=(5.0, 8.0))
    fused, counts = fuse_lines([a, b], tol_mm=0.015, cover_mm=0.05)
    assert fused.camera == "fused" and fused.step == 3 and fused.reason == ""
    z = fused.xyz_mm[:, 2]
    assert np.all(np.diff(z) >= 0)                                 # ordered along the sheet
    err = fused.xyz_mm[:, 0] - profile(z)
    both = (z < 4.9) | ((z > 8.1) & (z < 11.9)) | (z > 14.1)
    only_a, only_b = (z > 5.1) & (z < 7.9), (z > 12.1) & (z < 13.9)
    assert only_a.sum() > 200 and only_b.sum() > 100                # occluded parts filled from the other
    assert np.all(np.isfinite(fused.uv_px[only_a | only_b]))        # single points keep their pixel
    assert np.isnan(fused.uv_px[both]).all()                         # averaged ones have no single pixel
    assert np.std(err[both]) < 0.8 * np.std(err[only_a | only_b])   # averaging two cameras lowers noise
    assert counts.disagreed == 0 and counts.averaged >= both.sum()
    assert counts.averaged + counts.single == len(fused)
    assert np.all(fused.weight[both] == pytest.approx(1.0))


def test_contradicting_cameras_keep_neither_and_count_it():
    z0 = np.arange(0.0, 20.0, 0.012)
    a = camera_line("cam0", z0, 0.001, 1)
    b = camera_line("cam1", z0 + 0.004, 0.001, 2, offset=(9.0, 10.0, 0.2))   # a reflection on cam1
    fused, counts = fuse_lines([a, b], tol_mm=0.015, cover_mm=0.05)
    z = fused.xyz_mm[:, 2]
    assert not np.any((z > 9.06) & (z < 9.94))      # within cover_mm of the junction it is ambiguous
    n_bad = int(np.sum((z0 >= 9.0) & (z0 <= 10.0)))
    assert counts.disagreed == pytest.approx(2 * n_bad, abs=12)
    assert np.abs(fused.xyz_mm[:, 0] - profile(z)).max() < 0.01


def test_one_camera_passes_through_and_empty_lines_keep_a_reason():
    a = camera_line("cam0", np.arange(0.0, 5.0, 0.01), 0.0, 1)
    fused, counts = fuse_lines([a])
    assert len(fused) == len(a) and counts.single == len(a)
    empty = LaserLine.empty(3, 0.0, "cam1", "no line: frame is dark (max 3 of 255)")
    fused, counts = fuse_lines([a, empty])
    assert len(fused) == len(a) and counts.single == len(a)
    fused, _ = fuse_lines([LaserLine.empty(3, 0.0, "cam0", "frame missing"), empty])
    assert len(fused) == 0 and "frame missing" in fused.reason and "dark" in fused.reason


def nearest_by_definition(p, line, cover_mm):
    """The docstring's rule, point by point and plainly: over b's vertices within cover_mm in z
    and the segments at them (gaps excluded, seen runs extended by cover_mm / 2 at their ends),
    the nearest point: (covered, distance, foot, b's weight there)."""
    xyz, w = line.xyz_mm, line.weight
    m, gap = len(xyz), 2 * cover_mm
    seg_len = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    near = [v for v in range(m) if abs(xyz[v, 2] - p[2]) <= cover_mm]
    best = (np.inf, None, None)
    for v in near:
        best = min(best, (float(np.linalg.norm(p - xyz[v])), xyz[v], w[v]), key=lambda c: c[0])
    for s in sorted({s for v in near for s in (v - 1, v) if 0 <= s < m - 1}):
        if not 0 < seg_len[s] <= gap:
            continue
        ext = 0.5 * gap / seg_len[s]
        lo = -ext if s == 0 or seg_len[s - 1] > gap else 0.0
        hi = 1 + ext if s + 1 == m - 1 or seg_len[s + 1] > gap else 1.0
        d = xyz[s + 1] - xyz[s]
        t = min(max(float(np.dot(p - xyz[s], d) / np.dot(d, d)), lo), hi)
        foot = xyz[s] + t * d
        tc = min(max(t, 0.0), 1.0)
        cand = (float(np.linalg.norm(p - foot)), foot, (1 - tc) * w[s] + tc * w[s + 1])
        best = min(best, cand, key=lambda c: c[0])
    return bool(near), *best


def assert_matches_definition(a, b, tol_mm, cover_mm):
    covered, agree, foot, wb = _match(a, b, tol_mm, cover_mm)
    assert covered.sum() > 0.5 * len(a)
    for i, p in enumerate(a.xyz_mm):
        cov, dist, f, w = nearest_by_definition(p, b, cover_mm)
        assert covered[i] == cov and agree[i] == (cov and dist <= tol_mm), i
        if agree[i]:
            assert np.abs(foot[i] - f).max() <= 1e-9 and abs(wb[i] - w) <= 1e-9, i


def test_matching_follows_its_definition_on_synthetic_lines_with_gaps_and_a_flat_end():
    z0 = np.arange(0.0, 6.0, 0.012)
    z1 = np.arange(0.005, 6.0, 0.013)
    a = camera_line("cam0", z0, 0.002, 1, drop=(2.0, 2.5))
    b = camera_line("cam1", z1, 0.002, 2, drop=(4.0, 4.4), offset=(3.0, 3.3, 0.2))
    b.weight[:] = np.random.default_rng(3).uniform(0.2, 1.0, len(b))
    assert_matches_definition(a, b, 0.015, 0.05)
    assert_matches_definition(b, a, 0.015, 0.05)
    # an end face: many points at one height, ordered by radius, two cameras sampling it apart
    r0, r1 = np.arange(0.5, 5.0, 0.02), np.arange(0.51, 5.0, 0.023)
    face = [LaserLine(0, 0.0, c, np.column_stack([r, np.zeros_like(r), 1e-4 * np.sin(7 * r)]),
                      np.zeros((len(r), 2)), np.full(len(r), 0.7)) for c, r in (("cam0", r0), ("cam1", r1))]
    face = [LaserLine(ln.step, 0.0, ln.camera, ln.xyz_mm[order_along_sheet(ln.xyz_mm)], ln.uv_px, ln.weight)
            for ln in face]
    assert_matches_definition(face[0], face[1], 0.015, 0.05)


def test_matching_follows_its_definition_on_twin_lines(twin):
    _, rig, frames = twin
    calib = rig.calibration
    for th in sorted({th for th, _ in frames}):
        a, b = step_lines(0, th, {cam: frames[(th, cam)] for cam in calib.cameras}, calib, VisionParams())
        assert_matches_definition(a, b, 0.03, 0.05)
        assert_matches_definition(b, a, 0.03, 0.05)


def test_three_cameras_fuse_pairwise_and_unordered_lines_are_refused():
    z = np.arange(0.0, 5.0, 0.012)
    lines = [camera_line(f"cam{k}", z + 0.004 * k, 0.001, k) for k in range(3)]
    fused, counts = fuse_lines(lines, tol_mm=0.015, cover_mm=0.05)
    assert np.all(np.diff(fused.xyz_mm[:, 2]) >= 0) and counts.disagreed == 0
    assert counts.averaged >= 2 * len(z) - 10 and np.abs(fused.xyz_mm[:, 0] - profile(fused.xyz_mm[:, 2])).max() < 0.005
    shuffled = LaserLine(3, 0.0, "cam1", lines[1].xyz_mm[::-1], lines[1].uv_px, lines[1].weight)
    with pytest.raises(ValueError, match="not ordered along the sheet"):
        fuse_lines([lines[0], shuffled])
