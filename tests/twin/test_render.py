"""Rigs, the sensor model, the cast region, true_stripe_px, observability, render_scan and the CLI."""
import argparse
import json

import numpy as np
import pytest

import scanner.twin.render as render
from scanner.result_format import load_result
from scanner.scan_format import open_scan
from scanner.toml_schema import SchemaError
from scanner.tool_model import load_tool
from scanner.twin import Surface, list_rigs, load_rig, offset_rig, render_frame, true_stripe_px
from scanner.twin.cli import add_commands
from scanner.twin.observe import observability
from scanner.twin.rig import rigs_dir
from scanner.twin.scan import render_scan

RIG = load_rig("head_1280")
R_CYL = 5.0


def cylinder(p):
    """Exact SDF of a capped cylinder r = 5 mm, z 0..50 (independent of the tool model)."""
    rad = np.hypot(p[:, 0], p[:, 1]) - R_CYL
    zz = np.maximum(-p[:, 2], p[:, 2] - 50.0)
    return np.where((rad > 0) & (zz > 0), np.hypot(rad, zz), np.maximum(rad, zz))


CYL = Surface(cylinder, 1.0, R_CYL, 0.0, 50.0)
ROWS = (400, 560)
ROI = (0, ROWS[0], 1280, ROWS[1])


def test_presets_include_the_paper_rig_and_the_offset_default():
    assert {"default", "paper_2560", "head_1280"} <= set(list_rigs())
    paper, default = load_rig("paper_2560"), load_rig()
    assert paper.calibration.laser.to_list() == [0.0, 1.0, 0.0, 0.0]
    assert default.calibration.laser.d_mm < 0  # offset to y = d < 0 lights positive rakes
    assert default.calibration.cameras["cam0"].size_px == (2560, 1920) and RIG.calibration.cameras["cam0"].size_px == (1280, 960)
    for rig in (paper, default):
        c0, c1 = (rig.calibration.cameras[c] for c in ("cam0", "cam1"))
        y = rig.calibration.laser.d_mm
        # symmetric about the sheet, optical axes at +-45 deg to it, ~100 mm away
        assert c0.centre_mm[1] - y == pytest.approx(-(c1.centre_mm[1] - y))
        assert np.degrees(np.arcsin(abs(c0.R[2, 1]))) == pytest.approx(45.0)
        assert 95 < np.linalg.norm(c0.centre_mm - [6, y, 47.5]) < 105


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace("bit_depth = 8", "bit_depth = 12"), "optics.bit_depth"),
    (lambda t: t.replace("projector_mm = [200.0, -2.5", "projector_mm = [200.0, 3.0"), "optics.projector_mm"),
    (lambda t: t.replace("[0.0, 0.0, -1.0], [-0.7", "[0.0, 0.1, -1.0], [-0.7", 1), "cameras.cam0.R"),
    (lambda t: t.replace("sheet_sigma_mm = 0.015\n", ""), "optics.sheet_sigma_mm"),
])
def test_bad_rig_files_are_refused_with_one_line_naming_the_key(tmp_path, edit, key):
    text = (rigs_dir() / "head_1280.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(text))
    with pytest.raises(SchemaError) as err:
        load_rig(bad)
    assert err.value.key == key and str(bad) in str(err.value) and "\n" not in str(err.value)


def test_frames_are_deterministic_per_seed():
    a = render_frame(CYL, RIG, "cam0", 0.0, seed=5, roi_px=ROI)
    assert np.array_equal(a, render_frame(CYL, RIG, "cam0", 0.0, seed=5, roi_px=ROI))
    assert not np.array_equal(a, render_frame(CYL, RIG, "cam0", 0.0, seed=6, roi_px=ROI))


def test_laser_off_frame_is_ambient_and_noise_only():
    opt = RIG.optics
    img = render_frame(CYL, RIG, "cam0", 0.0, seed=1, laser_on=False).astype(float)
    centre = img[430:530, 590:690]
    dn_per_e = opt.max_dn / opt.full_well_e
    assert centre.mean() == pytest.approx(opt.ambient_e * dn_per_e, rel=0.03)
    expect_std = np.sqrt(opt.ambient_e + opt.read_noise_e ** 2) * dn_per_e
    assert np.sqrt(centre.var() - 1 / 12) == pytest.approx(expect_std, rel=0.1)  # minus quantisation
    assert img[5:50, 5:50].mean() < centre.mean()  # vignetting
    assert img.max() < 20 * dn_per_e * opt.ambient_e  # no stripe


def test_saturation_flattens_the_top_and_a_false_reflection_adds_a_weak_ghost():
    bright = RIG.with_optics(laser_e=30 * RIG.optics.laser_e, speckle_contrast=0.0)
    img = render_frame(CYL, bright, "cam0", 0.0, seed=2, roi_px=ROI)
    row = img[480]
    assert np.sum(row == 255) >= 3  # flat top, several pixels wide
    ghost = RIG.with_optics(false_reflection_gain=0.3, false_reflection_offset_px=(25.0, 0.0), speckle_contrast=0.0)
    img = render_frame(CYL, ghost, "cam0", 0.0, seed=2, roi_px=ROI).astype(float)
    bg = render_frame(CYL, ghost, "cam0", 0.0, seed=3, laser_on=False).astype(float)
    row = (img - bg)[420:540].mean(axis=0)
    u = int(np.argmax(row))
    assert row[u + 25] == pytest.approx(0.3 * row[u], rel=0.15)
    assert row[u + 12] < 0.05 * row[u]


def test_the_cast_region_loses_no_light():
    """Casting only near the predicted stripe gives the frame that casting every pixel gives."""
    cam = RIG.calibration.cameras["cam1"]
    tool = load_tool("endmill_4f_12")
    surface = Surface.of_tool(tool)
    theta, rows = 25.0, (330, 470)
    curve = render.lit_curve(surface, RIG, theta)
    ss_u, ss_v = render._cast_map(*render._band_in_image(curve, RIG, cam, theta), cam.size_px, (0, rows[0], 1280, rows[1]))
    cast = ss_u > 0
    assert cast.any()
    gu, gv = ss_u.max(), ss_v.max()
    ss_u[cast], ss_v[cast] = gu, gv  # same sampling everywhere, to compare like with like
    part, (pu, pv) = render._laser_image(surface, RIG, cam, theta, ss_u, ss_v)
    cols = np.flatnonzero(cast.any(axis=0))
    full_u = np.zeros_like(ss_u)
    full_v = np.zeros_like(ss_v)
    full_u[rows[0]:rows[1], cols.min() - 40:cols.max() + 40] = gu  # a wide box around it, every pixel
    full_v[rows[0]:rows[1], cols.min() - 40:cols.max() + 40] = gv
    full, (fu, fv) = render._laser_image(surface, RIG, cam, theta, full_u, full_v)
    a = np.zeros(ss_u.shape, np.float32)
    b = np.zeros(ss_u.shape, np.float32)
    render._add(a, part, pu, pv)
    render._add(b, full, fu, fv)
    assert b.sum() > 0
    assert np.abs(a - b).max() < 1e-3 * b.max()


def test_true_stripe_px_is_the_projected_lit_curve():
    y = RIG.calibration.laser.d_mm
    for cam_name in ("cam0", "cam1"):
        cam = RIG.calibration.cameras[cam_name]
        uv = true_stripe_px(CYL, RIG, cam_name, 30.0)
        z = np.linspace(0, 50, 5001)
        exact = cam.project(np.column_stack([np.full_like(z, np.sqrt(R_CYL ** 2 - y ** 2)), np.full_like(z, y), z]))
        order = np.argsort(exact[:, 1])
        du = uv[:, 0] - np.interp(uv[:, 1], exact[order, 1], exact[order, 0])
        assert len(uv) > 500 and np.max(np.abs(du)) < 0.01


def test_an_on_axis_sheet_never_lights_a_positive_rake_and_the_default_rig_does():
    tool = load_tool("endmill_4f_12")
    assert all(t.rake_deg > 0 for t in tool.teeth)
    paper = load_rig("paper_2560")
    on_axis = observability(tool, paper, samples=8)
    assert all(v.lit == 0 for v in on_axis if v.face == "rake")
    assert all(v.best > 0.9 for v in on_axis if v.face == "clearance")
    offset = observability(tool, load_rig(), samples=8)
    assert all(v.best > 0.9 for v in offset if v.face in ("rake", "clearance"))
    # negative rakes (the paper's tool) are lit by the on-axis sheet
    assert all(v.lit > 0.9 for v in observability(load_tool("paper_table1"), paper, samples=8) if v.face == "rake")
    # and the sign matters: a sheet offset the other way shades the positive rakes
    assert all(v.lit == 0 for v in observability(tool, offset_rig(paper, 2.5), samples=8) if v.face == "rake")


def test_render_scan_writes_a_valid_scan_with_backgrounds_and_truth(tmp_path):
    tool = load_tool("endmill_4f_12")
    out = render_scan(tool, RIG, tmp_path / "scan", step_deg=180.0, seed=3, workers=2)
    scan = open_scan(out)
    assert [s.theta_deg for s in scan.steps] == [0.0, 180.0]
    assert scan.calibration.to_dict() == RIG.calibration.to_dict()
    for cam in ("cam0", "cam1"):
        assert scan.background_frame(cam).max() < 40
        assert scan.frame(1, cam).max() > 100
    truth = load_result(out / "truth.json")
    z = [s["z_mm"] for s in truth["sections"]]
    z0, z1 = tool.fluted_zone_mm
    assert len(z) == 5 and z0 < min(z) and max(z) < z1
    assert truth["tool"]["flutes"] == 4 and truth["tool"]["diameter_mm"] == pytest.approx(12.0)
    # the same frames whatever the pool: deterministic per seed
    again = render_scan(tool, RIG, tmp_path / "again", step_deg=180.0, seed=3, workers=1)
    assert np.array_equal(open_scan(again).frame(1, "cam0"), scan.frame(1, "cam0"))
    assert json.loads((again / "truth.json").read_text()) == json.loads((out / "truth.json").read_text())


def _cli(argv):
    parser = argparse.ArgumentParser(prog="scanhead")
    add_commands(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_lists_presets_and_refuses_bad_input_with_one_line(capsys, tmp_path):
    assert _cli(["sim", "render", "--list"]) == 0
    out = capsys.readouterr().out
    assert "cylinder_10" in out and "paper_2560" in out and "(default)" in out
    assert _cli(["sim", "render", "--tool", "no_such_tool", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no_such_tool" in err and "\n" not in err
    assert _cli(["sim", "render", "--tool", "cylinder_10", "--rig", "nope", "--out", str(tmp_path / "s")]) == 2
    assert "nope" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_a_plate_facing_the_laser_gets_the_band_s_energy_and_speckle_has_its_contrast():
    """Row sums: laser_e * cos(i) * sqrt(2 pi) sigma / |ds/du| (kernels conserve energy)."""
    def plate(p):
        return p[:, 0] - 5.0  # solid for x < 5; the face x = 5 faces the projector at +x

    surf = Surface(plate, 1.0, 20.0, 0.0, 80.0)
    rig = RIG.with_optics(speckle_contrast=0.0, ambient_e=0.0, read_noise_e=0.0, bit_depth=16,
                          full_well_e=1e7, laser_e=1e6)
    cam = rig.calibration.cameras["cam0"]
    v = 480
    img = render_frame(surf, rig, "cam0", 0.0, seed=1, roi_px=(0, v - 3, 1280, v + 4)).astype(float)
    got = img[v].sum() * rig.optics.full_well_e / rig.optics.max_dn
    u = float(np.argmax(img[v]))
    rays = cam.rays(np.array([[u - 0.5, v], [u, v], [u + 0.5, v]]))
    on_plate = cam.centre_mm + ((5.0 - cam.centre_mm[0]) / rays[:, 0])[:, None] * rays
    y_mm = on_plate[[0, 2], 1]
    to_p = rig.optics.projector_mm - on_plate[1]
    cos_i = to_p[0] / np.linalg.norm(to_p)
    expect = rig.optics.laser_e * cos_i * np.sqrt(2 * np.pi) * rig.optics.sheet_sigma_mm / abs(y_mm[1] - y_mm[0])
    assert got == pytest.approx(expect, rel=0.01)
    # speckle: frames of two seeds differ by the rig's contrast on the bright part of the line
    rig = rig.with_optics(speckle_contrast=0.1)
    a, b = (render_frame(surf, rig, "cam0", 0.0, seed=s, roi_px=(0, 300, 1280, 700)).astype(float) for s in (1, 2))
    bright = (a > 0.5 * a.max()) & (b > 0.5 * b.max())
    assert np.std(a[bright] / b[bright]) == pytest.approx(np.sqrt(2) * 0.1, rel=0.25)
