"""The optics' blur at the edge: a sharp tooth must read as sharp, a chamfered one its depth.

Fast tests blur exact tooth chains with the model ``scanner.wear.blur`` fits (a
Gaussian along the arc length: on rendered twin scans it fits a sharp tooth's
points to their noise, ``docs/wear.md``), sampled as sparsely as geometry's chains
(one point per ~20 um) with 1.3 um noise. The rendered-scan test runs the whole
chain on twin scans (minutes: ``SCANHEAD_SLOW=1``).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from scanner.wear import WearParams, WornSection, stock_removal
from scanner.wear.blur import blur_chain, fit_corner, fit_sigma, smallest_chamfer_mm

SIGMA_MM = 0.045   # head_1280's blur at an edge, as measured on its rendered scans
NOISE_MM = 0.0013


def _chain(t, sigma_mm=SIGMA_MM, step_mm=0.02, seed=0):
    """The tooth's open chain (flute -> rake -> edge -> land -> secondary) as the optics see it."""
    poly = t.polygon()
    exact = np.roll(poly, -5, axis=0)[:-2]
    blurred = blur_chain(exact, sigma_mm) if sigma_mm > 0 else exact
    seg = np.linalg.norm(np.diff(blurred, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.arange(0.0, s[-1], step_mm) + np.random.default_rng(seed).uniform(0, step_mm)
    u = u[u < s[-1]]
    pts = np.stack([np.interp(u, s, blurred[:, 0]), np.interp(u, s, blurred[:, 1])], axis=1)
    return pts + np.random.default_rng(seed + 1).normal(0.0, NOISE_MM, pts.shape)


def _section(teeth, z_mm, seed):
    sec = WornSection(z_mm, np.zeros((0, 2)), [])
    for k, t in enumerate(teeth):
        wt = t.worn_tooth(k, profile_xy_mm=_chain(t, seed=seed + 10 * k))
        sec.teeth.append(wt)
    sec.profile_xy_mm = np.vstack([wt.profile_xy_mm for wt in sec.teeth])
    return sec


def test_sigma_of_a_sharp_corner_is_the_blur(tooth):
    t = tooth()
    got = fit_sigma(_chain(t), t.edge, t.r_f, t.c_f)
    assert got == pytest.approx(SIGMA_MM, abs=0.004)
    assert fit_sigma(_chain(t, sigma_mm=0.03), t.edge, t.r_f, t.c_f) == pytest.approx(0.03, abs=0.004)


def test_corner_fit(tooth):
    sharp = tooth()
    c = fit_corner(_chain(sharp), sharp.edge, sharp.r_f, sharp.c_f, SIGMA_MM, noise_mm=NOISE_MM,
                   min_leg_mm=smallest_chamfer_mm(sharp.r_f, sharp.c_f, SIGMA_MM, NOISE_MM))
    assert (c.a_mm, c.b_mm, c.sag_mm) == (0.0, 0.0, 0.0) and c.rms_mm < 2.5 * NOISE_MM
    assert c.a_se_mm is None and c.b_se_mm is None
    worn = tooth(chamfer=(0.10, 0.15))
    for seed in range(3):
        c = fit_corner(_chain(worn, seed=seed), worn.edge, worn.r_f, worn.c_f, SIGMA_MM, noise_mm=NOISE_MM)
        assert c.a_mm == pytest.approx(0.10, abs=0.01) and c.b_mm == pytest.approx(0.15, abs=0.01)
        assert c.sag_mm == 0.0   # a straight chamfer is not taken for a notch
        # the legs' uncertainty: the noise's share of the fit (here the model is exact)
        assert 0.0003 < c.a_se_mm < 0.005 and 0.0003 < c.b_se_mm < 0.005
        assert abs(c.a_mm - 0.10) < 4 * c.a_se_mm and abs(c.b_mm - 0.15) < 4 * c.b_se_mm


def test_a_chip_is_fitted_as_a_notch_not_a_chamfer(tooth):
    """A chip (a notch about E) is spanned by a chamfer's chord cut deeper than the notch's
    ends: its legs come out long. Fitted as a notch, the legs and the depths are the chip's."""
    sigma, step = 0.025, 0.01          # the default head's blur; its dense profiles' spacing
    chip, d = tooth(chip_mm=0.12), 0.12
    assert np.linalg.norm(chip.polygon() - chip.edge, axis=1).min() > d - 1e-9   # the chip cuts E out
    for seed in range(3):
        pts = _chain(chip, sigma_mm=sigma, step_mm=step, seed=seed)
        c = fit_corner(pts, chip.edge, chip.r_f, chip.c_f, sigma, noise_mm=NOISE_MM)
        assert c.sag_mm < -0.01
        assert c.a_mm == pytest.approx(d, abs=0.004) and c.b_mm == pytest.approx(d, abs=0.004)
        chord = fit_corner(pts, chip.edge, chip.r_f, chip.c_f, sigma, noise_mm=NOISE_MM, notch_ratio=0.0)
        assert chord.sag_mm == 0.0 and min(chord.a_mm, chord.b_mm) > d + 0.008   # what it replaces
        assert chord.rms_mm > 1.5 * c.rms_mm
    sharp = tooth()
    sec = lambda z, t, seed: WornSection(z, np.zeros((0, 2)), [t.worn_tooth(0, profile_xy_mm=_chain(
        t, sigma_mm=sigma, step_mm=step, seed=seed))])
    block = stock_removal([sec(10.0, sharp, 0), sec(12.0, chip, 1)], None, WearParams(noise_mm=NOISE_MM))
    assert block["resolution"]["edge_blur_mm"] == pytest.approx(sigma, abs=0.003)
    sin_b = math.sin(chip.beta_rad)
    (kl,), (kd,) = (block["strategies"][s]["teeth"] for s in ("keep_length", "keep_diameter"))
    assert kl["clearance_depth_mm"] == pytest.approx(d * sin_b, abs=0.005) and kl["rake_depth_mm"] == 0.0
    assert kd["rake_depth_mm"] == pytest.approx(d * sin_b, abs=0.005) and kd["clearance_depth_mm"] == 0.0
    assert [c["sag_mm"] < -0.01 for c in kl["corners"]] == [False, True]   # the result says it is a notch


def test_smallest_chamfer_grows_with_noise(tooth):
    t = tooth()
    small = smallest_chamfer_mm(t.r_f, t.c_f, SIGMA_MM, 0.001)
    assert 0.003 < small < smallest_chamfer_mm(t.r_f, t.c_f, SIGMA_MM, 0.003) < 0.06


def test_blurred_sharp_teeth_read_zero_and_a_chamfer_its_depth(tooth):
    """Section 10: both teeth sharp (the scan's blur is measured there); section 12: tooth 0
    chamfered. Without undoing the blur the sharp tooth reads tens of um of wear."""
    sharp = tooth()
    worn = tooth(chamfer=(0.10, 0.15))
    fits = [_section([sharp, tooth(phi_deg=120.0)], 10.0, 0), _section([worn, tooth(phi_deg=120.0)], 12.0, 1)]
    params = WearParams(noise_mm=NOISE_MM)   # geometry hands its face fits' sigma; these teeth have none
    block = stock_removal(fits, None, params)
    sin_b = math.sin(sharp.beta_rad)
    res = block["resolution"]
    assert res["edge_blur_mm"] == pytest.approx(SIGMA_MM, abs=0.004)
    # a chamfer leg shorter than 0.8 blur sigmas is not told from the blur model's own
    # misfit at a sharp corner (WearParams.min_leg_blurs; here above what the noise resolves)
    assert res["smallest_chamfer_mm"] == pytest.approx(0.8 * res["edge_blur_mm"], rel=1e-6)
    for name, d_r, d_c in (("keep_length", 0.0, 0.10 * sin_b), ("keep_diameter", 0.15 * sin_b, 0.0)):
        t0, t1 = block["strategies"][name]["teeth"]
        assert t0["rake_depth_mm"] == pytest.approx(d_r, abs=0.01), name
        assert t0["clearance_depth_mm"] == pytest.approx(d_c, abs=0.01), name
        assert max(t1["rake_depth_mm"], t1["clearance_depth_mm"]) < 0.002, name  # the solver's tolerance
        assert [c["sharp"] for c in t1["corners"]] == [True, True]
        # the depth's 1-sigma from the deciding corner's fit; none where that corner is sharp
        face = "clearance" if name == "keep_length" else "rake"
        assert 0.0 < t0[f"{face}_depth_se_mm"] < 0.005 and t1[f"{face}_depth_se_mm"] is None
    t0, t1 = block["strategies"]["min_removal"]["teeth"]
    assert max(t1["rake_depth_mm"], t1["clearance_depth_mm"]) < 0.002
    assert 0 < t0["area_mm2"] <= min(block["strategies"][s]["teeth"][0]["area_mm2"]
                                     for s in ("keep_length", "keep_diameter")) + 1e-9
    raw = stock_removal(fits, None, WearParams(noise_mm=NOISE_MM, edge_blur_mm=0.0))
    assert raw["strategies"]["keep_length"]["teeth"][1]["clearance_depth_mm"] > 0.03  # the false wear


def test_a_corner_the_scan_does_not_show_is_left_out_not_read_as_wear(tooth):
    """A rake face not lit near the edge (6f25 on head_1280: 0-4 points) or glare there
    (5f16: the corner fit 40-180 um rms) read 0.1-2.7 mm of wear on sharp tools. Such a
    section is left out with a warning; a tooth left out everywhere has no depths and says why."""
    sharp, other = tooth(), tooth(phi_deg=120.0)
    params = WearParams(noise_mm=NOISE_MM)

    def unlit(wt):  # no point on the rake side within 0.45 mm of the edge
        v = wt.profile_xy_mm - sharp.edge
        rake_side = v @ sharp.r_f > v @ sharp.c_f
        wt.profile_xy_mm = wt.profile_xy_mm[~(rake_side & (np.linalg.norm(v, axis=1) < 0.45))]

    def glare(wt):  # a blob of reflections 0.1 mm off the corner
        rng = np.random.default_rng(5)
        blob = sharp.edge + 0.1 * (sharp.r_f + sharp.c_f) + rng.normal(0.0, 0.01, (12, 2))
        wt.profile_xy_mm = np.vstack([wt.profile_xy_mm, blob])
        wt.profile_xy_mm = wt.profile_xy_mm[np.argsort(np.linalg.norm(wt.profile_xy_mm - blob[0], axis=1) > 0.2,
                                                       kind="stable")]

    for spoil, why in ((unlit, "not observed"), (glare, "rms off any blurred worn corner")):
        fits = [_section([sharp, other], z, k) for k, z in enumerate((10.0, 12.0, 14.0))]
        spoil(fits[1].teeth[0])
        block = stock_removal(fits, None, params)
        assert any("z = 12 mm left out" in w and why in w for w in block["warnings"]), why
        for name in ("keep_length", "keep_diameter", "min_removal"):
            t0 = block["strategies"][name]["teeth"][0]
            assert max(t0["rake_depth_mm"], t0["clearance_depth_mm"]) < 0.002, (why, name)
            assert [s["z_mm"] for s in t0["sections"]] == [10.0, 14.0]
    fits = [_section([sharp, other], z, k) for k, z in enumerate((10.0, 12.0))]
    for f in fits:
        unlit(f.teeth[0])
    t0 = stock_removal(fits, None, params)["strategies"]["keep_length"]["teeth"][0]
    assert t0["rake_depth_mm"] is None and "observed in no analysed section" in t0["reason"]
    assert "z = 10 mm left out" in t0["reason"] and "not observed" in t0["reason"]  # the cause, not a pointer


def test_worn_corner_on_a_few_points_between_sharp_sections_is_sharp(tooth):
    """WearParams.min_wear_points: a worn corner that fewer than 3 points show, in a section
    whose neighbours along z are sharp, is taken as sharp (the paper head's sharp teeth:
    66/32 and 40/24 um chamfers fitted on one point, 3f10's 38/45 um). The price, pinned
    here: a 60 um chamfer in one section alone, its corner sampled every 60 um, is missed
    (with a warning); sampled every 20 um, or worn in its neighbours too, it is measured."""
    sharp, other, worn = tooth(), tooth(phi_deg=120.0), tooth(chamfer=(0.06, 0.06))
    sin_b = math.sin(sharp.beta_rad)

    def sec(t, z, seed, step_mm):
        s = WornSection(z, np.zeros((0, 2)), [t.worn_tooth(0, profile_xy_mm=_chain(t, seed=seed, step_mm=step_mm)),
                                              other.worn_tooth(1, profile_xy_mm=_chain(other, seed=seed + 10))])
        s.profile_xy_mm = np.vstack([w.profile_xy_mm for w in s.teeth])
        return s

    def keep_length(fits, **kw):
        block = stock_removal(fits, None, WearParams(noise_mm=NOISE_MM, **kw))
        return block["strategies"]["keep_length"]["teeth"][0]["clearance_depth_mm"], block["warnings"]

    sparse = [sec(sharp, 10.0, 0, 0.02), sec(worn, 12.0, 5, 0.06), sec(sharp, 14.0, 2, 0.02)]
    assert keep_length(sparse, min_wear_points=0)[0] == pytest.approx(0.06 * sin_b, abs=0.015)  # the fit alone
    depth, warnings = keep_length(sparse)
    assert depth == 0.0 and any("z = 12 mm" in w and "taken as sharp" in w for w in warnings)
    dense = [sec(sharp, 10.0, 0, 0.02), sec(worn, 12.0, 5, 0.02), sec(sharp, 14.0, 2, 0.02)]
    assert keep_length(dense)[0] == pytest.approx(0.06 * sin_b, abs=0.015)
    along = [sec(worn, z, k, 0.06) for k, z in enumerate((10.0, 12.0, 14.0))]
    assert keep_length(along)[0] == pytest.approx(0.06 * sin_b, abs=0.015)


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders three twin scans (minutes); SCANHEAD_SLOW=1")
def test_rendered_twin_scans(tmp_path):
    """The whole chain on head_1280 at 2 deg: the sharp tool reads 0 on every tooth (at 1 deg too); on the
    chamfered one, every tooth whose faces geometry recovered (angles within 1 deg of the
    truth) has its depths within the 20 um floor (the worn preset: test_rendered_worn.py)."""
    from scanner.geometry import analyse_geometry
    from scanner.scan_format import open_scan
    from scanner.tool_model import load_tool, truth, truth_stock_removal
    from scanner.twin import load_rig
    from scanner.twin.scan import render_scan
    from scanner.vision import build_cloud

    def analysed(name, z_list, step_deg=2.0):
        tool = load_tool(name)
        folder = render_scan(tool, load_rig("head_1280"), tmp_path / f"{name}_{step_deg:g}", step_deg=step_deg, seed=0)
        _, fits = analyse_geometry(build_cloud(open_scan(folder), None), z_list)
        return tool, fits

    # sharp at 2 and at 1 deg: twice the points fit the blur model's misfit at a sharp corner
    # better, and without WearParams.min_leg_blurs two teeth read 21-50 um of wear
    for step in (2.0, 1.0):
        _, fits = analysed("endmill_4f_12", [40.0, 46.0, 52.0], step)
        for entry in stock_removal(fits, None)["strategies"].values():
            assert all(t["rake_depth_mm"] == 0.0 and t["clearance_depth_mm"] == 0.0 for t in entry["teeth"]), step

    z_list = [40.0, 50.0, 54.0]
    tool, fits = analysed("endmill_4f_12_chamfered", z_list)
    block, true = stock_removal(fits, None), truth_stock_removal(tool, z_list)
    want = truth(tool, z_list)
    good = set()
    for f, sec in zip(fits, want["sections"]):
        for t in f.teeth:
            v = next(v for v in sec["teeth"] if v["index"] == t.index)
            if t.values.get("clearance_deg") is not None and abs(t.values["clearance_deg"] - v["clearance_deg"]) < 1.0 \
                    and abs(t.values["rake_deg"] - v["rake_deg"]) < 1.0:
                good.add((f.z_mm, t.index))
    checked = 0
    for name in ("keep_length", "keep_diameter"):
        for got, exp in zip(block["strategies"][name]["teeth"], true["strategies"][name]["teeth"]):
            if all((z, got["index"]) in good for z in z_list):
                checked += 1
                assert got["rake_depth_mm"] == pytest.approx(exp["rake_depth_mm"], abs=0.02)
                assert got["clearance_depth_mm"] == pytest.approx(exp["clearance_depth_mm"], abs=0.02)
    assert checked >= 2



def test_a_corner_fit_keeps_its_legs_in_the_fitted_zone():
    """A corner the chamfer model cannot explain (6f25's unlit rake face: 7 points near E)
    must not send a leg off along its face: unbounded, such fits built 400 mm model chains
    (a 32 GB distance matrix, or minutes of fitting)."""
    import json
    from pathlib import Path

    d = json.loads((Path(__file__).parent / "data" / "corner_without_its_rake_face.json").read_text())
    c = fit_corner(np.array(d["profile"]), np.array(d["edge"]), np.array(d["r_f"]), np.array(d["c_f"]),
                   d["sigma"], radius_mm=d["radius"], noise_mm=d["noise"])
    assert c.a_mm <= d["radius"] and c.b_mm <= d["radius"]


def test_a_blur_too_small_for_the_model_is_warned(tooth):
    """A scan whose sharpest corners look blur-free to the model (bench: 2f6's short lands,
    4f20's unlit rake faces) is warned: its wear may be sharp corners read as worn."""
    def fits(sigma_mm):
        teeth = [tooth(), tooth(phi_deg=120.0)]
        sec = WornSection(10.0, np.zeros((0, 2)), [])
        for k, t in enumerate(teeth):
            sec.teeth.append(t.worn_tooth(k, profile_xy_mm=_chain(t, sigma_mm=sigma_mm, seed=10 * k)))
        return [sec]

    warned = stock_removal(fits(0.003), None, WearParams(noise_mm=NOISE_MM))["warnings"]
    assert any("blur at the edges measures" in w for w in warned), warned
    assert not any("blur at the edges" in w for w in stock_removal(fits(SIGMA_MM), None,
                                                                   WearParams(noise_mm=NOISE_MM))["warnings"])


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders two twin scans (minutes); SCANHEAD_SLOW=1")
def test_rendered_sharp_tools_of_other_families_read_no_wear(tmp_path):
    """``scanhead analyze --reference`` of sharp 2f6 and 3f10 twins (head_1280, 2 deg) against
    their own earlier result: every depth 0. Before stop 12, 2f6's profile folded back along
    its rake face (42-98 um) and one 3f10 section fitted a 38/45 um chamfer on one point."""
    import json

    from scanner.analysis import analyse_scan
    from scanner.tool_model import load_tool
    from scanner.twin import load_rig
    from scanner.twin.scan import render_scan

    for name in ("endmill_2f_6", "endmill_3f_10_runout"):
        folder = render_scan(load_tool(name), load_rig("head_1280"), tmp_path / name, step_deg=2.0, seed=1)
        heights = [s["z_mm"] for s in json.loads((folder / "truth.json").read_text())["sections"]]
        block = analyse_scan(folder, heights, reference=folder / "truth.json")["stock_removal"]
        for strategy, entry in block["strategies"].items():
            for t in entry["teeth"]:
                assert (t["rake_depth_mm"], t["clearance_depth_mm"]) == (0.0, 0.0), (name, strategy, t)
