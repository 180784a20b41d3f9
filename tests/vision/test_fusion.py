"""Two-camera fusion: average where both agree, keep the one the other cannot see, drop contradictions."""
import numpy as np
import pytest

from scanner.cloud import LaserLine
from scanner.vision import fuse_lines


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
