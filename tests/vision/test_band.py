"""Band-limited line search and cropped recordings: the whole frame's line, number for number.

A twin scan of consecutive 2-degree steps (``head_1280``): each frame searched
in the band around the step before's line gives exactly the whole frame's
search; a line outside the band, or running out of it, sends the search to
the whole frame; a streak far from the line stays outside. Recorded as crops
of those bands (with the whole frame's statistics), the scan analyses to the
same cloud, also mixed with whole frames.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from scanner.scan_format import RecordedCrop, open_scan
from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.scan import render_scan
from scanner.vision import VisionParams, Window, band_around, build_cloud, extract_line, record_cropped

STEPS = 5
BAND_PX = 96  # the band's margin (off by default: docs/vision.md)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("band") / "scan"
    render_scan(load_tool("endmill_4f_12"), load_rig("head_1280"), out, step_deg=2.0, turns=STEPS * 2.0 / 360,
                seed=4, workers=2)
    return open_scan(out)


def _same(a, b) -> bool:
    return a.reason == b.reason and np.array_equal(a.uv_px, b.uv_px) and np.array_equal(a.weight, b.weight)


def _lines_equal(c1, c2) -> None:
    assert len(c1.per_camera) == len(c2.per_camera)
    for a, b in zip(c1.per_camera, c2.per_camera):
        assert (a.step, a.camera, a.reason) == (b.step, b.camera, b.reason)
        assert np.array_equal(a.xyz_mm, b.xyz_mm) and np.array_equal(a.uv_px, b.uv_px)
        assert np.array_equal(a.weight, b.weight)


def test_the_band_around_the_step_befores_line_gives_the_whole_frames_line(scan):
    cam = "cam0"
    size = scan.cameras[cam].size_px
    bg = scan.background_frame(cam)
    prev = extract_line(scan.frame(0, cam), background=bg, size_px=size)
    for i in range(1, STEPS):
        img = scan.frame(i, cam)
        full = extract_line(img, background=bg, size_px=size)
        band = band_around(prev.uv_px, size, BAND_PX)
        got = extract_line(img, background=bg, size_px=size, band=band)
        assert got.searched == "band" and band.area_px() < 0.5 * img.size
        assert len(full) > 300 and _same(got, full)
        prev = got


def test_a_line_outside_the_band_or_running_out_of_it_is_searched_in_the_whole_frame(scan):
    cam = "cam1"
    size = scan.cameras[cam].size_px
    img, bg = scan.frame(2, cam), scan.background_frame(cam)
    full = extract_line(img, background=bg, size_px=size)
    u, v = full.uv_px[:, 0], full.uv_px[:, 1]
    far = Window(0, 0, 128, 128) if u.min() > 300 else Window(size[0] - 128, 0, size[0], 128)
    middle = int(np.median(v)) // 16 * 16     # the band's lower edge cuts the line
    cut = Window(int(u.min()) // 16 * 16 - 96, 0, min(size[0], int(u.max()) // 16 * 16 + 112), middle)
    for band in (far, cut):
        got = extract_line(img, background=bg, size_px=size, band=band)
        assert got.searched == "frame" and _same(got, full)


def test_a_streak_far_from_the_line_does_not_come_back_through_the_band(scan):
    cam = "cam0"
    size = scan.cameras[cam].size_px
    bg = scan.background_frame(cam)
    line = extract_line(scan.frame(1, cam), background=bg, size_px=size)
    img = scan.frame(2, cam).copy()
    # a stray streak (a reflection off the holder) 300 px beside the line, as bright as the line
    col = int(line.uv_px[:, 0].max()) + 300 if line.uv_px[:, 0].max() + 320 < size[0] else int(line.uv_px[:, 0].min()) - 300
    rows = slice(100, size[1] - 100)
    img[rows, col - 2:col + 3] = np.maximum(img[rows, col - 2:col + 3], np.array([40, 140, 255, 140, 40], np.uint8))
    full = extract_line(img, background=bg, size_px=size)
    band = band_around(line.uv_px, size, BAND_PX)
    got = extract_line(img, background=bg, size_px=size, band=band)
    assert np.sum(np.abs(full.uv_px[:, 0] - col) < 3) > 0.5 * (rows.stop - rows.start)  # the full search sees it
    assert got.searched == "band" and not np.any(np.abs(got.uv_px[:, 0] - col) < 50)
    # and the line itself is the whole frame's: the streak far away changes none of its points
    inside = (full.uv_px[:, 0] >= band.u0) & (full.uv_px[:, 0] < band.u1)
    assert np.array_equal(np.sort(got.uv_px[:, 1]), np.sort(full.uv_px[inside, 1]))


def test_the_cloud_from_bands_is_the_cloud_from_whole_frames(scan):
    banded = build_cloud(scan, VisionParams(workers=1, band_px=BAND_PX))
    whole = build_cloud(scan, VisionParams(workers=1))
    _lines_equal(banded, whole)
    n = STEPS * len(scan.cameras)
    assert banded.stats["searched"] == {"frame": len(scan.cameras), "band": n - len(scan.cameras)}
    assert whole.stats["searched"] == {"frame": n}


def _record_live(scan, folder, params, whole_every: int = 0):
    """What the station records (every ``whole_every``-th step whole, on request); the live cloud."""
    return record_cropped(scan, folder, params, lambda i: bool(whole_every) and i % whole_every == 1)


@pytest.mark.parametrize("band_px", [0, BAND_PX])
def test_a_cropped_recording_analyses_to_the_live_lines(scan, tmp_path, band_px):
    params = VisionParams(workers=1, band_px=band_px)
    live = _record_live(scan, tmp_path / "crops", params)
    doc = json.loads((tmp_path / "crops" / "scan.json").read_text())
    crops = [e for st in doc["steps"] for e in st["frames"].values() if isinstance(e, dict)]
    assert len(crops) == STEPS * len(scan.cameras)
    assert all(set(e) == {"file", "origin", "level_dn", "noise_dn", "saturated_share", "reduced_level_dn"} for e in crops)
    size = lambda f: sum(p.stat().st_size for p in f.glob("cam*/0000[1-9].png"))  # noqa: E731 (steps after the first)
    render = scan.folder
    assert size(tmp_path / "crops") < 0.15 * size(render)   # the crops around the line seeds, not the bands
    cropped = open_scan(tmp_path / "crops")
    assert isinstance(cropped.frame_window(1, "cam0"), RecordedCrop)
    assert cropped.frame(1, "cam0").shape == scan.frame(1, "cam0").shape   # placed on a black frame on request
    for workers in (1, 2):
        _lines_equal(build_cloud(cropped, VisionParams(workers=workers, band_px=band_px)), live)
    _lines_equal(live, build_cloud(scan, VisionParams(workers=1)))


def test_crops_and_whole_frames_mixed_in_one_recording(scan, tmp_path):
    params = VisionParams(workers=1, band_px=BAND_PX)
    live = _record_live(scan, tmp_path / "mixed", params, whole_every=2)
    doc = json.loads((tmp_path / "mixed" / "scan.json").read_text())
    kinds = [isinstance(e, dict) for st in doc["steps"] for e in st["frames"].values()]
    assert any(kinds) and not all(kinds)
    _lines_equal(build_cloud(open_scan(tmp_path / "mixed"), params), live)
