"""Long runs (SCANHEAD_SLOW=1): a whole sim-station capture calibrated; a ChArUco twin capture calibrated."""
import json
import os

import numpy as np
import pytest

from scanner.calibrate.compare import compare_calibrations
from scanner.calibration import HeadCalibration, load_calibration

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="long run: set SCANHEAD_SLOW=1")


def _truth(folder):
    t = json.loads((folder / "truth.json").read_text())["calibration"]
    return HeadCalibration.from_dict(t["laser"], t["cameras"])


def test_a_sim_station_capture_calibrates_to_the_rigs_truth(scanhead, tmp_path):
    cap = tmp_path / "capture"
    assert scanhead(["capture-calibration", "--station", "sim", "--rig", "head_1280_tilted", "--free-views", "10",
                     "--steps-deg=-45:45:7.5", "--out", str(cap)]) == 0
    cal = tmp_path / "cal.json"
    assert scanhead(["calibrate", str(cap), "--out", str(cal)]) == 0
    got = compare_calibrations(load_calibration(cal), _truth(cap), z_mm=(32.0, 62.0), across_mm=(-2.0, 10.0))
    assert got["sheet_um"] < 10 and got["axis_um"] < 5 and got["plane_um"] < 5 and got["axis_deg"] < 0.01


def test_a_charuco_capture_calibrates(scanhead, tmp_path):
    from scanner.calibrate.target import target_from_doc
    from scanner.twin.calib_render import render_capture
    from scanner.twin.rig import load_rig

    doc = {"type": "charuco", "squares": [12, 9], "square_mm": 2.0, "marker_mm": 1.4, "dictionary": "DICT_4X4_100"}
    cap = render_capture(load_rig("head_1280"), target_from_doc(doc, None), doc, tmp_path / "capture", n_free=10,
                         thetas_deg=np.arange(-45.0, 45.1, 7.5), ss=2, seed=4)
    cal = tmp_path / "cal.json"
    assert scanhead(["calibrate", str(cap), "--out", str(cal)]) == 0
    res = json.loads(cal.read_text())["residuals"]
    assert res["cam0"]["reprojection_px"] < 0.15 and res["cam1"]["reprojection_px"] < 0.15
    got = compare_calibrations(load_calibration(cal), _truth(cap), z_mm=(32.0, 62.0), across_mm=(-2.0, 10.0))
    assert got["sheet_um"] < 10 and got["axis_um"] < 5
