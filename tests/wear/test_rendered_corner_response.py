"""The product head's corner response on a rendered chamfered twin: frames -> vision ->
geometry -> wear with ``profiles/corner_response/default_endmill_4f_12_2deg.toml``, on the
default rig at 2 deg (about 2.5 min, most of it rendering).

``endmill_4f_12_chamfered`` has four straight chamfers (100/150, 50/80, 80/40 and 140/200
um). Its noise seed is neither the calibration artefacts' nor ``bench_wear.py``'s. As
fitted, the 80/40 one reads its rake leg about 10 um short in every section, which puts
its min_removal pair beyond the 20 um floor; through the response every depth is within
the floor (``docs/wear.md``, "Calibrating the corner response").

The 2560x1920 render makes it the default run's longest test: SCANHEAD_SLOW=1 only (the response itself is
checked on analytic corners in test_corner_response.py; the rendered worn twin in test_rendered_worn.py).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pytest

from scanner import analyze_cli
from scanner.result_format import load_result
from scanner.tool_model import load_tool, result_index, truth, truth_stock_removal
from scanner.wear import WearParams, stock_removal
from scanner.wear.corner_response import load_corner_response

from tests.wear.conftest import rendered_fits

Z_MM = [40.0, 50.0, 54.0]
FLOOR_MM = 0.02
RESPONSES = Path(__file__).parents[2] / "profiles" / "corner_response"

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders a 2560x1920 scan (minutes): "
                                                                           "SCANHEAD_SLOW=1")


@pytest.fixture(scope="module")
def chamfered(tmp_path_factory):
    tool = load_tool("endmill_4f_12_chamfered")
    folder, fits = rendered_fits(tool, "default", tmp_path_factory.mktemp("chamfered") / "scan", Z_MM, seed=5)
    response = load_corner_response(RESPONSES / "default_endmill_4f_12_2deg.toml")
    blocks = {"as fitted": stock_removal(fits, None),
              "response": stock_removal(fits, None, WearParams(corner_response=response))}
    short = result_index(tool, Z_MM[0])[next(w.tooth for w in tool.wear if (w.a_mm, w.b_mm) == (0.08, 0.04))]
    return blocks, truth_stock_removal(tool, Z_MM), short, folder


def _errors_mm(block, true):
    out = {}
    for name, entry in block["strategies"].items():
        for got, exp in zip(entry["teeth"], true["strategies"][name]["teeth"]):
            for key in ("rake_depth_mm", "clearance_depth_mm"):
                out[name, got["index"], key] = got[key] - exp[key]
    return out


def test_every_depth_within_the_floor_through_the_response(chamfered):
    blocks, true, _, _ = chamfered
    errors = _errors_mm(blocks["response"], true)
    assert len(errors) == 24
    worst = max(errors, key=lambda k: abs(errors[k]))
    assert abs(errors[worst]) < FLOOR_MM, worst
    for name, entry in blocks["response"]["strategies"].items():
        for got, exp in zip(entry["teeth"], true["strategies"][name]["teeth"]):
            assert got["area_mm2"] == pytest.approx(exp["area_mm2"], rel=0.15), (name, got["index"])


def test_the_response_corrects_the_short_chamfer_s_legs(chamfered):
    """The 80/40 um chamfer: as fitted its rake leg is short in every worn section; through the
    response both legs are nearer the truth, and the result keeps what the fit read."""
    blocks, _, short, _ = chamfered
    corners = {name: [c for c in next(t for t in b["strategies"]["keep_length"]["teeth"] if t["index"] == short)
                      ["corners"] if not c["sharp"]] for name, b in blocks.items()}
    assert len(corners["as fitted"]) == 2 and len(corners["response"]) == 2
    for fitted, corrected in zip(corners["as fitted"], corners["response"]):
        assert fitted["a_mm"] < 0.078 and "a_read_mm" not in fitted
        assert corrected["a_read_mm"] == fitted["a_mm"] and corrected["b_read_mm"] == fitted["b_mm"]
        assert corrected["a_mm"] - fitted["a_mm"] > 0.005 and corrected["b_mm"] < fitted["b_mm"]
    mean = lambda cs, k: sum(c[k] for c in cs) / len(cs)
    assert abs(mean(corners["response"], "a_mm") - 0.08) < abs(mean(corners["as fitted"], "a_mm") - 0.08) - 0.004
    assert abs(mean(corners["response"], "b_mm") - 0.04) < abs(mean(corners["as fitted"], "b_mm") - 0.04)


def test_scanhead_analyze_applies_a_response_of_its_step_only(chamfered, tmp_path):
    blocks, _, _, folder = chamfered
    ref = tmp_path / "sharp.json"
    ref.write_text(json.dumps(truth(load_tool("endmill_4f_12"), Z_MM)))
    parser = argparse.ArgumentParser(prog="scanhead")
    analyze_cli.add_commands(parser.add_subparsers(dest="command"))
    docs = {}
    for step in (2, 1):
        out = tmp_path / f"{step}deg.json"
        args = parser.parse_args(["analyze", str(folder), "--sections", ",".join(map(str, Z_MM)), "--reference",
                                  str(ref), "--out", str(out), "--corner-response",
                                  str(RESPONSES / f"default_endmill_4f_12_{step}deg.toml")])
        assert args.func(args) == 0
        docs[step] = load_result(out)
    assert docs[2]["stock_removal"]["strategies"] == blocks["response"]["strategies"]
    assert docs[1]["stock_removal"]["strategies"] == blocks["as fitted"]["strategies"]
    assert any("is not applied: it was calibrated at a 1 deg step, the scan has 2 deg" in w
               for w in docs[1]["warnings"])
    assert not any("corner response" in w for w in docs[2]["warnings"])
