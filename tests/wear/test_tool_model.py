"""The strategies on the tool model's exact worn sections, against its exact truth."""
import dataclasses
import json

import pytest

from scanner.tool_model import Wear, load_tool, result_index, truth, truth_stock_removal
from scanner.wear import WearParams, load_reference, stock_removal, wear_per_tooth
from scanner.wear.model_inputs import model_sections

Z = [38.0, 44.0, 46.5, 52.0]
WEAR = (Wear("chamfer", 0, (36.0, 58.0), a_mm=0.10, b_mm=0.15),
        Wear("chamfer", 1, (36.0, 58.0), a_mm=0.04, b_mm=0.12),
        Wear("round", 2, (36.0, 58.0), radius_mm=0.03),
        Wear("chip", 3, (45.0, 48.0), depth_mm=0.08))


@pytest.fixture(scope="module")
def tools():
    sharp = load_tool("endmill_4f_12")
    return sharp, dataclasses.replace(sharp, wear=WEAR)


def test_three_strategies_match_the_truth(tools, tmp_path):
    sharp, worn = tools
    ref_file = tmp_path / "unworn.json"
    ref_file.write_text(json.dumps(truth(sharp, Z)))    # the unworn twin as the earlier result
    block = stock_removal(model_sections(worn, Z), load_reference(ref_file), WearParams(tol_mm=1e-4))
    true = truth_stock_removal(worn, Z)
    assert block["warnings"] == []
    for name, entry in true["strategies"].items():
        got = block["strategies"][name]
        assert got["new_diameter_mm"] == pytest.approx(entry["new_diameter_mm"], abs=2e-3), name
        assert got["equalised_diameter_mm"] == pytest.approx(entry["equalised_diameter_mm"], abs=2e-3), name
        for g, t in zip(got["teeth"], entry["teeth"]):
            assert g["index"] == t["index"]
            assert g["rake_depth_mm"] == pytest.approx(t["rake_depth_mm"], abs=1e-3), (name, g["index"])
            assert g["clearance_depth_mm"] == pytest.approx(t["clearance_depth_mm"], abs=1e-3), (name, g["index"])
            assert g["area_mm2"] == pytest.approx(t["area_mm2"], rel=0.02, abs=1e-5), (name, g["index"])


def test_wear_and_the_chip_along_z(tools):
    _, worn = tools
    block = wear_per_tooth(model_sections(worn, Z), None, WearParams(tol_mm=1e-4))
    order = result_index(worn, Z[0])
    by_model = {j: next(t for t in block["teeth"] if t["index"] == order[j]) for j in range(4)}
    assert by_model[0]["rake_wear_mm"] == pytest.approx(0.10, abs=1e-3)
    assert by_model[0]["flank_wear_mm"] == pytest.approx(0.15, abs=1e-3)
    assert by_model[1]["flank_wear_mm"] == pytest.approx(0.12, abs=1e-3)
    assert by_model[3]["chipped_zones_mm"] == [[46.5, 46.5]]   # the only section inside 45..48
    assert all(not by_model[j]["chipped_zones_mm"] for j in (0, 1, 2))
