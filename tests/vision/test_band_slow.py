"""Whole twin scans (SCANHEAD_SLOW=1, ~4 min each to render): what the geometry receives from the band search
is what it receives from the whole-frame search.

Clean (``head_1280``, 90 steps of 4 deg): every line bit for bit, and the same result. Shiny
(``head_1280_shiny``: streaks and glints anywhere): the band leaves out stray light far from the line,
which the stray filter would drop anyway, so the lines after stray rejection are bit for bit the same,
and no streak comes back through the band.
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

from scanner.analysis import analyse_scan
from scanner.paths import profiles_dir
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.scan import render_scan
from scanner.vision import VisionParams, build_cloud

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders whole scans: set SCANHEAD_SLOW=1")


def _clouds(tmp_path, rig: str, seed: int):
    folder = render_scan(load_tool("endmill_4f_12"), load_rig(rig), tmp_path / rig, step_deg=4.0, seed=seed, workers=2)
    scan = open_scan(folder)
    return folder, build_cloud(scan, VisionParams(workers=2, band_px=96)), build_cloud(scan, VisionParams(workers=2))


def _same_lines(a, b) -> None:
    assert len(a.per_camera) == len(b.per_camera)
    for x, y in zip(a.per_camera, b.per_camera):
        assert np.array_equal(x.uv_px, y.uv_px) and np.array_equal(x.xyz_mm, y.xyz_mm)
        assert np.array_equal(x.weight, y.weight)
    for x, y in zip(a.fused, b.fused):
        assert np.array_equal(x.xyz_mm, y.xyz_mm)


def test_a_clean_scan_gives_the_same_lines_and_result(tmp_path):
    folder, band, whole = _clouds(tmp_path, "head_1280", 2)
    # each pool task (4 consecutive steps) starts with the whole frame: about 3 of 4 frames in a band
    assert band.stats["searched"]["band"] > 0.7 * band.stats["frames"]
    _same_lines(band, whole)
    z = [s["z_mm"] for s in json.loads((folder / "truth.json").read_text())["sections"]]
    family = profiles_dir() / "families" / "demo-4f-d12.toml"
    a = analyse_scan(None, sections=z, reference=family, cloud=band)
    b = analyse_scan(None, sections=z, reference=family, cloud=whole)
    assert (a["tool"], a["teeth"], a["sections"]) == (b["tool"], b["teeth"], b["sections"])


def test_stray_light_far_from_the_line_stays_out_of_the_band(tmp_path):
    _, band, whole = _clouds(tmp_path, "head_1280_shiny", 11)
    assert band.stats["searched"]["band"] > 0
    left_out = whole.stats["stray"]["points"] - band.stats["stray"]["points"]
    assert left_out > 0   # the whole-frame search found stray light the band never saw ...
    # ... all of it light the stray filter drops: the same points survive, bit for bit
    assert whole.stats["stray"]["unconfirmed"] - band.stats["stray"]["unconfirmed"] == left_out
    _same_lines(band, whole)
