"""The head's calibrated reading of worn corners: fitted, inverted, stored, and applied to
the stock removal only where it was calibrated for (step, blur, tooth form)."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scanner.toml_schema import SchemaError
from scanner.wear import WearParams, WornSection, stock_removal
from scanner.wear.corner_response import (CornerResponse, CornerSample, corner_response_toml,
                                          fit_corner_response, load_corner_response)

from tests.wear.test_blur import NOISE_MM, _chain

BLUR_MM = 0.025
LEGS_MM = (0.035, 0.055, 0.075, 0.105, 0.145, 0.21)


def _bias_mm(a, b):
    """A made-up head: a short rake leg where the clearance leg is short, a long clearance leg."""
    u, v = BLUR_MM / a, BLUR_MM / b
    return -0.002 - 0.012 * u * v - 0.004 * v, 0.004 + 0.006 * u - 0.003 * v * v


def _response(bias_a=(0.0,) * 6, bias_b=(0.0,) * 6, **kw) -> CornerResponse:
    fields = dict(description="test", step_deg=2.0, edge_blur_mm=BLUR_MM, rake_deg=5.0, clearance_deg=12.0,
                  legs_mm=(0.035, 0.21), bias_a=tuple(bias_a), bias_b=tuple(bias_b), rms_mm=(0.0, 0.0))
    return CornerResponse(**(fields | kw))


def _samples(noise_mm: float, seed: int = 0) -> list[CornerSample]:
    rng = np.random.default_rng(seed)
    out = []
    for a in LEGS_MM:
        for b in LEGS_MM:
            da, db = _bias_mm(a, b)
            out.append(CornerSample((a, b), (a + da + rng.normal(0, noise_mm), b + db + rng.normal(0, noise_mm)),
                                    (max(noise_mm, 1e-4),) * 2))
    return out


def test_the_fit_recovers_a_head_s_bias_and_the_analysis_inverts_it():
    r = fit_corner_response(_samples(0.0), BLUR_MM, 2.0, 5.0, 12.0)
    assert max(r.rms_mm) < 1e-9   # the bias is in the model's span
    for a, b in ((0.08, 0.04), (0.05, 0.08), (0.19, 0.06)):
        da, db = _bias_mm(a, b)
        assert r.read_mm(a, b) == pytest.approx((a + da, b + db), abs=1e-9)
        got = r.true_legs_mm(a + da, b + db, (0.003, 0.002))
        assert got[:2] == pytest.approx((a, b), abs=1e-7)
        assert got[2] > 0.003 * 0.9 and got[3] > 0.002 * 0.9   # carried through, not lost
    # with 3 um of noise per sample (the rendered calibration's), within 2 um where it matters
    noisy = fit_corner_response(_samples(0.003, seed=1), BLUR_MM, 2.0, 5.0, 12.0)
    for a, b in ((0.08, 0.04), (0.05, 0.08), (0.1, 0.15)):
        da, db = _bias_mm(a, b)
        ra, rb = noisy.read_mm(a, b)
        assert abs(ra - a - da) < 0.002 and abs(rb - b - db) < 0.002
    assert 0.002 < noisy.rms_mm[0] < 0.004


def test_outside_the_calibrated_legs_the_bias_is_held_at_the_edge():
    r = fit_corner_response(_samples(0.0), BLUR_MM, 2.0, 5.0, 12.0)
    assert np.subtract(r.read_mm(0.5, 0.5), (0.5, 0.5)) == pytest.approx(np.subtract(r.read_mm(0.21, 0.21),
                                                                                     (0.21, 0.21)), abs=1e-12)
    assert np.subtract(r.read_mm(0.02, 0.1), (0.02, 0.1)) == pytest.approx(np.subtract(r.read_mm(0.035, 0.1),
                                                                                       (0.035, 0.1)), abs=1e-12)


def test_a_reading_no_calibrated_chamfer_gives_is_refused_not_bent(tooth):
    r = _response(bias_b=(0.0, 0.0, 0.0, 0.0, 0.3, 0.0))   # a clearance leg read far too long
    with pytest.raises(ValueError, match="no chamfer the response was calibrated on reads 50.0/60.0 um"):
        r.true_legs_mm(0.05, 0.06)
    assert r.true_legs_mm(0.15, 0.4)[:2] == pytest.approx((0.15, 0.4 - 0.3 * (BLUR_MM / 0.15) * (BLUR_MM / 0.21)))
    # in the stock removal: a warning, and the legs as fitted
    fits = [_chamfered_section(tooth, (0.09, 0.066), z, seed) for z, seed in ((10.0, 0), (12.0, 5))]
    params = WearParams(noise_mm=NOISE_MM, edge_blur_mm=BLUR_MM)
    block = stock_removal(fits, None, replace(params, corner_response=r))
    assert block["strategies"] == stock_removal(fits, None, params)["strategies"]
    assert any("no chamfer the response was calibrated on reads" in w for w in block["warnings"])


def test_too_few_or_too_alike_samples_are_refused():
    with pytest.raises(ValueError, match="at least 12"):
        fit_corner_response(_samples(0.0)[:11], BLUR_MM, 2.0, 5.0, 12.0)
    alike = [CornerSample((0.1, 0.1 + 0.001 * k), (0.1, 0.1), (0.002, 0.002)) for k in range(20)]
    with pytest.raises(ValueError, match="factor of 2"):
        fit_corner_response(alike, BLUR_MM, 2.0, 5.0, 12.0)


def test_toml_round_trip_and_validation(tmp_path: Path):
    r = fit_corner_response(_samples(0.002), BLUR_MM, 2.0, 5.0, 12.0, description='head "EMU-0001"')
    path = tmp_path / "response.toml"
    path.write_text(corner_response_toml(r), encoding="utf-8")
    back = load_corner_response(path)
    assert back == r
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("bias_a_mm = [", "bias_a_mm = [0.0, "), encoding="utf-8")
    with pytest.raises(SchemaError, match="bias_a_mm: must have 6 elements"):
        load_corner_response(path)
    path.write_text(text.replace("step_deg = 2.0", "step_deg = -1.0"), encoding="utf-8")
    with pytest.raises(SchemaError, match="step_deg: must be > 0"):
        load_corner_response(path)
    path.write_text(text.replace("legs_mm = [0.035, 0.21]", "legs_mm = [0.21, 0.035]"), encoding="utf-8")
    with pytest.raises(SchemaError, match="legs_mm: must be increasing"):
        load_corner_response(path)


def test_a_response_says_which_scans_and_teeth_it_is_not_for():
    r = _response()
    assert r.not_for_scan(2.0, BLUR_MM * 1.2) is None and r.not_for_scan(1.99) is None   # a measured step
    assert "1 deg" in r.not_for_scan(step_deg=1.0)
    assert "edge blur" in r.not_for_scan(edge_blur_mm=BLUR_MM * 1.3)
    assert r.not_for_tooth(6.0, 10.0) is None
    assert "rake -6.0 deg" in r.not_for_tooth(-6.0, 12.0)


def _chamfered_section(tooth, legs, z_mm, seed):
    sharp, worn = tooth(phi_deg=-60.0), tooth(chamfer=legs)
    sec = WornSection(z_mm, np.zeros((0, 2)), [])
    for k, t in enumerate((sharp, worn)):
        sec.teeth.append(t.worn_tooth(k, profile_xy_mm=_chain(t, sigma_mm=BLUR_MM, step_mm=0.01, seed=seed + k)))
    return sec


def test_the_stock_removal_reads_the_true_chamfer_through_the_response(tooth):
    """A head that reads a 100/60 um chamfer as 90/66 um: its profile is drawn as 90/66. With the
    response the depths are the true chamfer's; the result keeps what was read."""
    true, read = (0.100, 0.060), (0.090, 0.066)
    bias = _response(bias_a=(read[0] - true[0],) + (0.0,) * 5, bias_b=(read[1] - true[1],) + (0.0,) * 5)
    fits = [_chamfered_section(tooth, read, z, seed) for z, seed in ((10.0, 0), (12.0, 5))]
    sin_b = math.sin(tooth().beta_rad)
    depths = {}
    for name, response in (("as read", None), ("corrected", bias)):
        block = stock_removal(fits, None, WearParams(noise_mm=NOISE_MM, edge_blur_mm=BLUR_MM, corner_response=response))
        kl, kd = (block["strategies"][s]["teeth"][1] for s in ("keep_length", "keep_diameter"))
        depths[name] = (kl["clearance_depth_mm"], kd["rake_depth_mm"])
        corners = kl["corners"]
    assert depths["as read"] == pytest.approx((read[0] * sin_b, read[1] * sin_b), abs=0.004)
    assert depths["corrected"] == pytest.approx((true[0] * sin_b, true[1] * sin_b), abs=0.004)
    assert np.subtract(depths["corrected"], depths["as read"]) == pytest.approx(
        np.subtract(true, read) * sin_b, abs=0.001)   # the correction, nothing else
    assert [c["a_read_mm"] - c["a_mm"] for c in corners] == pytest.approx([read[0] - true[0]] * 2, abs=1e-6)
    assert "a_read_mm" not in block["strategies"]["keep_length"]["teeth"][0]["corners"][0]   # sharp: untouched


def test_the_response_is_not_applied_off_its_tooth_form_or_blur(tooth):
    read = (0.090, 0.066)
    fits = [_chamfered_section(tooth, read, z, seed) for z, seed in ((10.0, 0), (12.0, 5))]
    plain = stock_removal(fits, None, WearParams(noise_mm=NOISE_MM, edge_blur_mm=BLUR_MM))
    for response, says in ((_response(bias_a=(-0.01,) + (0.0,) * 5, rake_deg=12.0), "its rake 5.0 deg"),
                           (_response(bias_a=(-0.01,) + (0.0,) * 5, edge_blur_mm=0.045), "edge blur")):
        block = stock_removal(fits, None, WearParams(noise_mm=NOISE_MM, edge_blur_mm=BLUR_MM, corner_response=response))
        assert block["strategies"] == plain["strategies"]
        assert any("corner response is not applied" in w and says in w for w in block["warnings"])


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[2] / "profiles" / "corner_response").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_a_shipped_response_is_what_its_calibration_samples_give(path):
    r = load_corner_response(path)
    assert len(r.samples) >= 36 and len({s.true_mm for s in r.samples}) >= 36   # every pair of the artefacts
    again = fit_corner_response(r.samples, r.edge_blur_mm, r.step_deg, r.rake_deg, r.clearance_deg, r.description)
    assert again.bias_a == pytest.approx(r.bias_a, abs=1e-12) and again.bias_b == pytest.approx(r.bias_b, abs=1e-12)
    assert max(r.rms_mm) < 0.005   # the samples' own noise (3-8 um per leg on short chamfers)


def test_calibrate_corners_refuses_artefacts_it_cannot_use(tmp_path: Path, capsys):
    from scanner.cli import main

    out = tmp_path / "r.toml"
    common = ["--sharp", str(tmp_path), "--out", str(out)]
    assert main(["calibrate-corners", "--scan", "endmill_4f_12", str(tmp_path)] + common) == 2
    assert "endmill_4f_12: the artefact has no chamfer in its [[wear]] tables" in capsys.readouterr().err
    assert main(["calibrate-corners", "--scan", "artefact_4f_12_chamfers_a", str(tmp_path),
                 "--scan", "paper_table1_worn", str(tmp_path)] + common) == 2
    assert "different tooth forms" in capsys.readouterr().err
    assert not out.exists()
    assert main(["calibrate-corners", "--scan", "artefact_4f_12_chamfers_a", str(tmp_path), "--sharp", str(tmp_path),
                 "--out", str(tmp_path / "no" / "r.toml")]) == 2
    assert "the folder for --out does not exist" in capsys.readouterr().err
