"""Edges whose rake face the sheet does not light, on a rendered scan: placed where the face ends.

The twin's ``head_1280_tilted`` (strong distortion, the sheet tilted and offset
away from the rake faces) renders the 3-flute 8 mm tool with a 35 deg helix:
only the clearance faces are lit, so every edge is a one-face edge. Before, each
was taken at the outermost measured point, which the line extraction's trimmed
line ends leave 85 um back along the land: edge angles 1.1-1.4 deg early, edge
distances 9-14 um short, clearances 0.6-1.4 deg small (docs/geometry.md,
"One-face edges").

Rendering the scan takes about 1.5 min on an idle 2-core PC: SCANHEAD_SLOW=1 only (the one-face rule itself is
checked on analytic clouds in test_analytic.py, the rendered classes by bench/bench_classes.py).
"""
from __future__ import annotations

import json
import os

import pytest

from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.scan import render_scan

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders a scan (minutes): SCANHEAD_SLOW=1")


@pytest.fixture(scope="module")
def one_face(tmp_path_factory):
    out = tmp_path_factory.mktemp("one_face") / "scan"
    render_scan(load_tool("endmill_3f_8_h35"), load_rig("head_1280_tilted"), out, step_deg=4.0, seed=21, workers=2)
    return out


def _wrap(a):
    return (a + 180.0) % 360.0 - 180.0


def test_one_face_edges_are_placed_where_the_face_ends(one_face, tmp_path, scanhead_analyze):
    truth = json.loads((one_face / "truth.json").read_text())
    out = tmp_path / "r.json"
    assert scanhead_analyze([str(one_face), "--sections", ",".join(str(s["z_mm"]) for s in truth["sections"]),
                             "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["tool"]["flutes"] == 3
    n = covered = 0
    for sec, tsec in zip(doc["sections"], truth["sections"]):
        for t, tt in zip(sec["teeth"], tsec["teeth"]):
            assert t["rake_deg"] is None                       # never lit: never invented
            assert abs(_wrap(t["edge_angle_deg"] - tt["edge_angle_deg"])) < 0.7, (sec["z_mm"], t["index"])
            assert t["edge_distance_mm"] == pytest.approx(tt["edge_distance_mm"], abs=0.010)  # the target
            n += 1
            covered += abs(t["edge_distance_mm"] - tt["edge_distance_mm"]) <= 2 * t["edge_distance_mm_u"]
            if t["clearance_deg"] is not None:
                assert t["clearance_deg"] == pytest.approx(tt["clearance_deg"], abs=1.0)  # the paper's floor
    assert covered >= 0.9 * n
    assert any("line ends' trim" in w for w in doc["warnings"])
