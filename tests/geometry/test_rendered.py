"""The whole chain on a rendered twin scan, through ``scanhead analyze``.

To stay quick the scan covers 60 degrees only (30 steps of the 1280x960 head,
2 cameras; its sheet offset of -2.5 mm sees tool angles 25 degrees behind the
axis angle): one tooth of the 12 mm 4-flute end mill passes through it, so the
test also exercises a scan of less than a full turn. The full-turn suite is
``bench/bench_geometry.py``.
"""
from __future__ import annotations

import json

import pytest

from scanner.result_format import load_result
from scanner.tool_model import load_tool, truth
from scanner.twin import load_rig
from scanner.twin.scan import render_scan

HEIGHTS = [35.0, 36.6, 38.0]


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin") / "scan"
    tool = load_tool("endmill_4f_12")
    render_scan(tool, load_rig("head_1280"), out, step_deg=2.0, seed=3, turns=60.0 / 360.0, workers=2)
    return tool, out


def test_analyze_a_rendered_scan(scan, tmp_path, capsys, scanhead_analyze):
    tool, folder = scan
    out, plots, ply = tmp_path / "result.json", tmp_path / "plots", tmp_path / "cloud.ply"
    code = scanhead_analyze([str(folder), "--sections", ",".join(map(str, HEIGHTS)), "--out", str(out),
                 "--plots", str(plots), "--ply", str(ply)])
    assert code == 0
    doc = load_result(out)
    assert capsys.readouterr().out == ""  # the result went to the file, progress to stderr
    assert any("less than a full turn" in w for w in doc["warnings"])
    assert any(w.startswith("section z=35 mm, tooth 0: faces gathered mostly from one side") for w in doc["warnings"])
    want = truth(tool, HEIGHTS)
    for s, u in zip(doc["sections"], want["sections"]):
        assert s["z_mm"] == u["z_mm"]
        assert len(s["teeth"]) == 1  # the one edge inside the 60 degrees seen
        t = s["teeth"][0]
        v = min(u["teeth"], key=lambda v: abs((v["edge_angle_deg"] - t["edge_angle_deg"] + 180) % 360 - 180))
        # 0.1 deg (13 um of arc): one tooth in 60 degrees gives its helix rate from few edges, some one-face
        assert abs(t["edge_angle_deg"] - v["edge_angle_deg"]) < 0.1
        assert t["edge_distance_mm"] == pytest.approx(v["edge_distance_mm"], abs=0.01)
        # a partial turn's rough helix rate costs the rake ~0.35 deg here; the wedge adds both faces' errors
        for k, tol in (("rake_deg", 0.5), ("clearance_deg", 0.5), ("wedge_deg", 0.7)):
            if s["z_mm"] == 35.0:  # 0.6 mm inside the heights where the tooth is seen: gathered from one side
                assert t[k] is None, k
            elif t[k] is None:  # a face smeared by the rough rate beyond its points' noise: too scattered
                assert any(f"z={s['z_mm']:g} mm, tooth 0: " in w and "too short or scattered" in w
                           for w in doc["warnings"]), k
            else:
                assert t[k] == pytest.approx(v[k], abs=min(tol, 2 * t[f"{k}_u"] + 0.1)), k
        assert t["n_rake_points"] > 20 and t["n_clearance_points"] > 20
    assert doc["teeth"][0]["helix_deg"] == pytest.approx(tool.helix_deg, abs=0.5)
    assert sorted(p.name for p in plots.iterdir()) == ["cloud.png", "edges_unrolled.png", "section_0035.000.png",
                                                        "section_0036.600.png", "section_0038.000.png"]
    assert ply.stat().st_size > 1000
    assert doc["analysis"]["timing_s"]["total"] > 0


def test_result_on_stdout_and_a_height_outside_the_scan(scan, capsys, scanhead_analyze):
    _, folder = scan
    assert scanhead_analyze([str(folder), "--sections", "36.6,500"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "regrind-result/1"
    assert doc["sections"][1]["teeth"] == [] and any("z=500 mm is outside" in w for w in doc["warnings"])


def test_bad_input_is_one_line_and_no_result(scan, tmp_path, capsys, scanhead_analyze):
    _, folder = scan
    out = tmp_path / "r.json"
    assert scanhead_analyze([str(tmp_path / "nope"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scan.json not found" in err[0] and not out.exists()
    assert scanhead_analyze([str(folder), "--sections", "1,abc", "--out", str(out)]) == 2
    assert "--sections" in capsys.readouterr().err and not out.exists()
    # a reference of another tool (4 teeth measured as 4, this scan sees 1, on 60 deg: no contradiction) whose
    # helix this scan's one tooth contradicts: the trust gate refuses (exit 3), one line, nothing written
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps(truth(load_tool("endmill_4f_12"), [36.6])))
    code = scanhead_analyze([str(folder), "--sections", "36.6", "--reference", str(ref), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1 and not out.exists()
    assert "cannot back a result" in err[0] and "helix" in err[0] and "flutes" not in err[0]
