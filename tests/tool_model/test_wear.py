"""Worn tools: worn sections, truth of the recovered sharp edge, stock-removal closed forms."""
import math
from dataclasses import replace

import numpy as np
import pytest

from scanner.tool_model import load_tool, section_mm, truth, truth_stock_removal
from scanner.tool_model.truth import result_index

Z_ALL_WORN = [50.0, 54.0, 58.0]      # every tooth of endmill_4f_12_chamfered is chamfered here


def _by_index(block, strategy):
    return {t["index"]: t for t in block["strategies"][strategy]["teeth"]}


def test_worn_section_has_the_chamfer_as_an_edge():
    tool = load_tool("endmill_4f_12_chamfered")
    z = 52.0
    poly = section_mm(tool, z)
    k = tool.twist_rad_per_mm * z
    rot = np.array([[math.cos(k), -math.sin(k)], [math.sin(k), math.cos(k)]])
    for j, tf in enumerate(tool.frames):
        w = tool.wear_at(j, z)
        p_rake = rot @ (tf.edge_xy_mm + w.a_mm * tf.rake_dir)
        p_land = rot @ (tf.edge_xy_mm + w.b_mm * tf.clearance_dir)
        i_r = int(np.argmin(np.linalg.norm(poly - p_rake, axis=1)))
        i_l = int(np.argmin(np.linalg.norm(poly - p_land, axis=1)))
        assert np.linalg.norm(poly[i_r] - p_rake) < 1e-9 and np.linalg.norm(poly[i_l] - p_land) < 1e-9
        assert i_r == (i_l + 1) % len(poly), "the chamfer is one straight edge, land side first (CCW)"
        assert np.min(np.linalg.norm(poly - rot @ tf.edge_xy_mm, axis=1)) > 0.01, "the corner is gone"


def test_truth_of_worn_tool_is_the_recovered_sharp_edge():
    worn = load_tool("endmill_4f_12_worn")
    sharp = replace(worn, wear=())
    zs = [47.0, 53.0, 57.0]
    a, b = truth(worn, zs), truth(sharp, zs)
    for sa, sb in zip(a["sections"], b["sections"]):
        assert sa["teeth"] == sb["teeth"]
        assert sa["diameter_mm"] == sb["diameter_mm"]
        assert sa["envelope_diameter_mm"] <= sb["envelope_diameter_mm"] + 1e-12
    assert a["teeth"] == b["teeth"]


def test_chamfer_closed_forms():
    tool = load_tool("endmill_4f_12_chamfered")
    block = truth_stock_removal(tool, Z_ALL_WORN)
    index = result_index(tool, Z_ALL_WORN[0])
    kl, kd, mr = (_by_index(block, s) for s in ("keep_length", "keep_diameter", "min_removal"))
    edges = []
    for j, (spec, tf) in enumerate(zip(tool.teeth, tool.frames)):
        w = tool.wear_at(j, 55.0)
        beta = math.radians(90.0 - spec.rake_deg - spec.clearance_deg)
        i = index[j]
        t_c, t_r = w.a_mm * math.sin(beta), w.b_mm * math.sin(beta)
        assert kl[i]["clearance_depth_mm"] == pytest.approx(t_c, abs=1e-12)
        assert kl[i]["rake_depth_mm"] == 0.0
        assert kd[i]["rake_depth_mm"] == pytest.approx(t_r, abs=1e-12)
        assert kd[i]["clearance_depth_mm"] == 0.0
        chamfer = 0.5 * w.a_mm * w.b_mm * math.sin(beta)
        # keep_diameter: strip of width t_r along the rake face up to the flute start
        area_kd = t_r * (spec.rake_face_mm - 0.5 * w.b_mm * math.cos(beta)) - chamfer
        assert kd[i]["area_mm2"] == pytest.approx(area_kd, abs=1e-10)
        # keep_length: trapezoid between land and new land, closed where the new land meets the
        # secondary clearance (which falls away from the land at secondary - clearance)
        dal = math.radians(spec.secondary_clearance_deg - spec.clearance_deg)
        s = t_c / math.sin(dal)
        assert s < spec.secondary_mm
        area_kl = 0.5 * t_c * (2 * spec.land_mm + s * math.cos(dal) - w.a_mm * math.cos(beta)) - chamfer
        assert kl[i]["area_mm2"] == pytest.approx(area_kl, abs=1e-10)
        assert mr[i]["area_mm2"] <= min(area_kl, area_kd) + 1e-12
        edges.append(tf.edge_xy_mm + w.a_mm * tf.rake_dir)
    # the new edges of keep_length, placed in the first section (no runout: a rotation)
    r_new = [np.linalg.norm(e) for e in edges]
    assert block["strategies"]["keep_length"]["new_diameter_mm"] == pytest.approx(2 * max(r_new), abs=1e-12)
    assert block["strategies"]["keep_length"]["equalised_diameter_mm"] == pytest.approx(2 * min(r_new), abs=1e-12)


def test_round_and_chip_closed_forms():
    tool = load_tool("endmill_4f_12_worn")
    z = [53.0]   # tooth 2 rounded, tooth 3 chipped here
    block = truth_stock_removal(tool, z)
    index = result_index(tool, z[0])
    kl, kd = _by_index(block, "keep_length"), _by_index(block, "keep_diameter")
    for j, expected in ((2, lambda beta, w: w.radius_mm * (1 + math.cos(beta))),
                        (3, lambda beta, w: w.depth_mm * math.sin(beta))):
        spec, w = tool.teeth[j], tool.wear_at(j, z[0])
        beta = math.radians(90.0 - spec.rake_deg - spec.clearance_deg)
        assert kl[index[j]]["clearance_depth_mm"] == pytest.approx(expected(beta, w), abs=1e-9)
        assert kd[index[j]]["rake_depth_mm"] == pytest.approx(expected(beta, w), abs=1e-9)


def test_one_pair_of_offsets_for_all_sections_and_mean_area():
    """Tooth 3 of endmill_4f_12_chamfered is worn above z = 48 only: the offsets clear it,
    the area is the mean over the sections (the sharp section also loses the chamfer's triangle)."""
    tool = load_tool("endmill_4f_12_chamfered")
    zs = [40.0, 56.0]
    block = truth_stock_removal(tool, zs)
    alone = truth_stock_removal(tool, [56.0])
    j = 3
    i = result_index(tool, zs[0])[j]
    i_alone = result_index(tool, 56.0)[j]
    a = _by_index(block, "keep_length")[i]
    b = _by_index(alone, "keep_length")[i_alone]
    assert a["clearance_depth_mm"] == pytest.approx(b["clearance_depth_mm"], abs=1e-12)
    w, spec = tool.wear_at(j, 56.0), tool.teeth[j]
    triangle = 0.5 * w.a_mm * w.b_mm * math.sin(math.radians(90.0 - spec.rake_deg - spec.clearance_deg))
    assert a["area_mm2"] == pytest.approx(b["area_mm2"] + 0.5 * triangle, abs=1e-12)


def test_sharp_tool_removes_nothing():
    block = truth_stock_removal(load_tool("endmill_4f_12"), [40.0, 50.0])
    for s in block["strategies"].values():
        assert s["new_diameter_mm"] == pytest.approx(12.0, abs=1e-12)
        for t in s["teeth"]:
            assert t["rake_depth_mm"] == 0.0 and t["clearance_depth_mm"] == 0.0 and t["area_mm2"] == 0.0
    assert truth_stock_removal(load_tool("cylinder_10"), [30.0]) is None
