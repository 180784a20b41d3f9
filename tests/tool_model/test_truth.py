"""Ground truth: the paper's Table 1 tool, helix, indices and the document's shape."""
import math

import numpy as np
import pytest

from scanner.result_format import TOOTH_KEYS
from scanner.tool_model import list_tools, load_tool, truth


def test_paper_table1_reproduces_table_1():
    tool = load_tool("paper_table1")
    z0, z1 = tool.fluted_zone_mm
    doc = truth(tool, np.linspace(z0 + 2, z1 - 2, 5))
    assert doc["format"] == "regrind-result/1"
    assert doc["tool"]["flutes"] == 2
    assert doc["tool"]["diameter_mm"] == pytest.approx(19.29, abs=0.015)
    assert doc["tool"]["helix_deg"] == pytest.approx(20.1, abs=0.01)
    assert doc["tool"]["runout_mm"] == pytest.approx(0.50, abs=1e-9)
    t0, t1 = doc["teeth"]
    for tooth, (dist, rake, clear, wedge) in ((t0, (9.65, -5.1, 45.7, 49.4)), (t1, (9.15, -7.6, 46.1, 51.5))):
        assert tooth["edge_distance_mm"] == pytest.approx(dist, abs=1e-9)
        assert tooth["rake_deg"] == pytest.approx(rake, abs=1e-6)
        assert tooth["clearance_deg"] == pytest.approx(clear, abs=1e-6)
        assert tooth["wedge_deg"] == pytest.approx(wedge, abs=1e-6)
    # one lead for both teeth: tan(lambda) proportional to the edge distance
    ratio = math.tan(math.radians(t0["helix_deg"])) / math.tan(math.radians(t1["helix_deg"]))
    assert ratio == pytest.approx(9.65 / 9.15, rel=1e-6)


@pytest.mark.parametrize("name", list_tools())
def test_truth_document_is_complete_and_consistent(name):
    tool = load_tool(name)
    z0, z1 = tool.fluted_zone_mm
    zs = [z0 + 0.3 * (z1 - z0), z0 + 0.6 * (z1 - z0), z0 + 0.9 * (z1 - z0)]
    doc = truth(tool, zs)
    assert [s["z_mm"] for s in doc["sections"]] == pytest.approx(zs)
    assert doc["tool"]["flutes"] == tool.flutes
    first = doc["sections"][0]["teeth"]
    angles = [t["edge_angle_deg"] for t in sorted(first, key=lambda t: t["index"])]
    assert angles == sorted(angles), "indices count in increasing edge angle at the first section"
    for s in doc["sections"]:
        assert s["envelope_diameter_mm"] > 0
        for t in s["teeth"]:
            assert all(t[k] is not None for k in TOOTH_KEYS)
            assert t["rake_deg"] + t["clearance_deg"] + t["wedge_deg"] == pytest.approx(90.0, abs=1e-6)
        if s["teeth"] and not tool.wear:
            assert s["envelope_diameter_mm"] == pytest.approx(s["diameter_mm"], abs=1e-9)
        elif s["teeth"]:   # worn: the actual envelope is inside the recovered sharp edges
            assert s["envelope_diameter_mm"] <= s["diameter_mm"] + 1e-9
    if tool.flutes == 0:
        assert doc["teeth"] == [] and doc["tool"]["diameter_mm"] is None


def test_helix_sign_right_hand_edge_angle_grows_with_z():
    tool = load_tool("endmill_4f_12")
    doc = truth(tool, [40.0, 41.0])
    a0 = doc["sections"][0]["teeth"][0]["edge_angle_deg"]
    a1 = next(t for t in doc["sections"][1]["teeth"] if t["index"] == 0)["edge_angle_deg"]
    dphi = math.radians((a1 - a0) % 360.0)
    assert math.degrees(math.atan(6.0 * dphi / 1.0)) == pytest.approx(30.0, abs=1e-3)
    assert doc["teeth"][0]["helix_deg"] == pytest.approx(30.0, abs=1e-6)
