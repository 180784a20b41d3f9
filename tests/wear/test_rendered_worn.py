"""Stock removal through the whole chain on a rendered worn twin: frames -> vision ->
geometry -> wear, on ``head_1280`` at 2 deg over a full turn (about 1.5 min, most of it
rendering).

``endmill_4f_12_worn`` has two chamfers, a 40 um round and a 2 mm chip, each on its own
tooth; it is analysed at one height below the wear (where the scan's blur at an edge is
measured) and two across it. The round is smaller than this head's 45 um blur and is
not seen (``docs/wear.md``, "Limits"). The sharp tool at 2 and 1 deg and the
chamfered preset are in ``test_blur.py``'s slow test.
"""
from __future__ import annotations

import argparse
import json

import pytest

from scanner import analyze_cli
from scanner.result_format import load_result
from scanner.tool_model import load_tool, result_index, truth, truth_stock_removal
from scanner.wear import stock_removal

from tests.wear.conftest import rendered_fits

Z_MM = [38.0, 53.0, 56.0]
FLOOR_MM = 0.02


@pytest.fixture(scope="module")
def worn(tmp_path_factory):
    tool = load_tool("endmill_4f_12_worn")
    folder, fits = rendered_fits(tool, "head_1280", tmp_path_factory.mktemp("worn") / "scan", Z_MM, seed=0)
    order = result_index(tool, Z_MM[0])
    kind = {order[w.tooth]: w.kind for w in tool.wear}
    return stock_removal(fits, None), truth_stock_removal(tool, Z_MM), kind, folder


def _pairs(block, true, name):
    return zip(block["strategies"][name]["teeth"], true["strategies"][name]["teeth"])


@pytest.mark.parametrize("name", ["keep_length", "keep_diameter"])
def test_chamfers_and_the_chip_within_the_floor(worn, name):
    block, true, kind, _ = worn
    checked = 0
    for got, exp in _pairs(block, true, name):
        if kind[got["index"]] in ("chamfer", "chip"):
            checked += 1
            assert exp["rake_depth_mm"] + exp["clearance_depth_mm"] > 0.04
            assert got["rake_depth_mm"] == pytest.approx(exp["rake_depth_mm"], abs=FLOOR_MM), got["index"]
            assert got["clearance_depth_mm"] == pytest.approx(exp["clearance_depth_mm"], abs=FLOOR_MM), got["index"]
    assert checked == 3


def test_min_removal_takes_the_least_area_and_nothing_is_overread(worn):
    block, true, kind, _ = worn
    kl, kd, mr = (block["strategies"][s]["teeth"] for s in ("keep_length", "keep_diameter", "min_removal"))
    for a, b, m in zip(kl, kd, mr):
        assert m["area_mm2"] <= min(a["area_mm2"], b["area_mm2"]) + 1e-9
    # the round under the blur reads sharp, never more than it is
    for name in ("keep_length", "keep_diameter", "min_removal"):
        for got, exp in _pairs(block, true, name):
            if kind[got["index"]] == "round":
                assert got["rake_depth_mm"] <= exp["rake_depth_mm"] + 0.005
                assert got["clearance_depth_mm"] <= exp["clearance_depth_mm"] + 0.005
    # what the scan cannot tell from a sharp edge is in the result
    assert block["resolution"]["smallest_chamfer_mm"] > 0.03


def test_keep_diameter_keeps_the_diameter(worn):
    block, true, _, _ = worn
    got, exp = block["strategies"]["keep_diameter"], true["strategies"]["keep_diameter"]
    assert got["new_diameter_mm"] == pytest.approx(exp["new_diameter_mm"], abs=FLOOR_MM)
    assert got["equalised_diameter_mm"] == pytest.approx(exp["equalised_diameter_mm"], abs=FLOOR_MM)


def test_scanhead_analyze_writes_wear_stock_removal_and_its_plot(worn, tmp_path):
    """Against an earlier result of the tool unworn: the result's ``wear`` block (per tooth
    and section) and ``stock_removal``, and ``--plots`` draws the paper's Fig. 10."""
    block, _, kind, folder = worn
    ref, out, plots = tmp_path / "sharp.json", tmp_path / "worn.json", tmp_path / "plots"
    ref.write_text(json.dumps(truth(load_tool("endmill_4f_12"), Z_MM)))
    parser = argparse.ArgumentParser(prog="scanhead")
    analyze_cli.add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["analyze", str(folder), "--sections", ",".join(map(str, Z_MM)), "--reference", str(ref),
                              "--out", str(out), "--plots", str(plots)])
    assert args.func(args) == 0
    doc = load_result(out)
    assert doc["stock_removal"]["strategies"] == block["strategies"]  # every face seen: the reference changes nothing
    wear = {t["index"]: t for t in doc["wear"]["teeth"]}
    assert len(wear) == 4 and [s["z_mm"] for s in doc["wear"]["sections"]] == Z_MM
    for i, k in kind.items():
        t = wear[i]
        if k == "round":  # under the blur: sharp
            assert t["edge_recession_mm"] == 0.0 and t["chipped_zones_mm"] == []
        else:
            assert t["flank_wear_mm"] > 0.04 and t["edge_recession_mm"] > 0.04
            assert abs(t["edge_distance_vs_reference_mm"]) < 0.01  # the sharp edge is where it was
        # the chip is a zone along z: the one section across it
        assert (t["chipped_zones_mm"] == [[53.0, 53.0]]) == (k == "chip")
    assert (plots / "stock_removal.png").stat().st_size > 10000
