"""Shiny carbide on the twin: a saturated stripe and stray streaks and glints at random places.

The 1280x960 head renders the 12 mm 4-flute end mill with the stripe about
5.5x full scale and secondary reflections anywhere in the frame (rig
``head_1280_shiny``); before the stray light was rejected this class published
a 145 mm tool. Now it must measure correctly, and a scan whose stray light is
too dense to reject must be refused with its reason and nothing written.
"""
from __future__ import annotations

import json

import pytest

from scanner.paths import profiles_dir
from scanner.tool_model import load_tool
from scanner.twin import load_rig
from scanner.twin.scan import render_scan, with_missed_triggers

FAMILY = str(profiles_dir() / "families" / "endmill-4f-d12.toml")


@pytest.fixture(scope="module")
def shiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("shiny") / "scan"
    render_scan(load_tool("endmill_4f_12"), load_rig("head_1280_shiny"), out, step_deg=4.0, seed=11, workers=2)
    return out


# The paper's floor, on every value (the targets, 10 um and 0.25 deg, are bench_classes.py's to report)
EDGE_MM, ANGLE_DEG, HELIX_DEG = 0.050, 1.0, 0.15


def test_a_shiny_tool_with_stray_light_measures_correctly(shiny, tmp_path, scanhead_analyze):
    truth = json.loads((shiny / "truth.json").read_text())
    z = [s["z_mm"] for s in truth["sections"]]
    out = tmp_path / "r.json"
    assert scanhead_analyze([str(shiny), "--sections", ",".join(map(str, z)), "--reference", FAMILY,
                 "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    cloud = doc["analysis"]["cloud"]
    assert doc["tool"]["flutes"] == 4
    assert doc["tool"]["diameter_mm"] == pytest.approx(truth["tool"]["diameter_mm"], abs=EDGE_MM)
    assert doc["tool"]["helix_deg"] == pytest.approx(truth["tool"]["helix_deg"], abs=HELIX_DEG)
    reported = total = 0
    for sec, tsec in zip(doc["sections"], truth["sections"]):
        for t, tt in zip(sec["teeth"], tsec["teeth"]):
            assert t["edge_distance_mm"] == pytest.approx(tt["edge_distance_mm"], abs=EDGE_MM)
            for k in ("rake_deg", "clearance_deg", "wedge_deg"):
                total += 1
                if t[k] is not None:
                    reported += 1
                    assert t[k] == pytest.approx(tt[k], abs=ANGLE_DEG), (sec["z_mm"], t["index"], k)
    assert reported >= 0.9 * total
    # the class is really there: much of what the extractor found was stray light, and it is gone
    assert cloud["stray"]["unconfirmed"] > 0.2 * cloud["stray"]["points"]
    assert cloud["stray"]["envelope_radius_mm"] == pytest.approx(6.0, abs=0.05)
    assert cloud["fusion"]["disagreed"] < 0.02 * cloud["fusion"]["averaged"]


def test_missed_triggers_do_not_make_the_neighbours_stray_light(shiny, tmp_path, scanhead_analyze):
    # the same frames with every 7th step lacking cam1's frame and every 11th cam0's (missed triggers)
    gappy = with_missed_triggers(shiny, tmp_path / "gappy", {"cam1": 7, "cam0": 11})
    truth = json.loads((shiny / "truth.json").read_text())
    out = tmp_path / "r.json"
    assert scanhead_analyze([str(gappy), "--sections", ",".join(str(s["z_mm"]) for s in truth["sections"]),
                             "--reference", FAMILY, "--out", str(out)]) == 0
    got = json.loads(out.read_text())
    assert any("frame(s) missing" in w for w in got["warnings"])
    assert got["tool"]["flutes"] == 4
    assert got["tool"]["diameter_mm"] == pytest.approx(truth["tool"]["diameter_mm"], abs=EDGE_MM)
    stray = got["analysis"]["cloud"]["stray"]
    for sec, tsec in zip(got["sections"], truth["sections"]):
        for t, tt in zip(sec["teeth"], tsec["teeth"]):
            assert t["edge_distance_mm"] == pytest.approx(tt["edge_distance_mm"], abs=EDGE_MM)
    assert stray["unconfirmed"] < 0.6 * stray["points"]


def test_stray_light_too_dense_to_reject_is_refused_and_nothing_is_written(tmp_path, capsys, scanhead_analyze):
    rig = load_rig("head_1280_shiny").with_optics(stray_streaks_per_frame=40.0, stray_glints_per_frame=40.0)
    scan = render_scan(load_tool("endmill_4f_12"), rig, tmp_path / "dense", step_deg=4.0, seed=12,
                       turns=60.0 / 360.0, workers=2)
    out = tmp_path / "r.json"
    assert scanhead_analyze([str(scan), "--reference", FAMILY, "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the scan cannot back a result" in err[0] and "contradict each other" in err[0]
    assert not out.exists() and not out.with_name("r.json.tmp").exists()
