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


def test_the_gauge_pin_passes_with_the_true_calibration_and_fails_with_a_tilted_axis(scanhead, tmp_path):
    import dataclasses

    from scanner.calibrate.model import rotation
    from scanner.tool_model import load_tool
    from scanner.twin.rig import load_rig
    from scanner.twin.scan import render_scan

    rig = load_rig("head_1280_tilted")
    scan = render_scan(load_tool("cylinder_10"), rig, tmp_path / "pin", step_deg=4.0, seed=2)
    assert scanhead(["verify", str(scan), "--gauge-diameter", "10.0"]) == 0
    R = rotation(np.radians([0.0, 0.01, 0.0]))  # the axis tilted 0.01 deg in the sheet
    tilted = HeadCalibration({n: dataclasses.replace(c, R=c.R @ R.T) for n, c in rig.calibration.cameras.items()},
                             rig.calibration.laser)
    cal = tmp_path / "tilted.json"
    cal.write_text(json.dumps({"format": "regrind-calibration/1", **tilted.to_dict(), "residuals": {}}))
    report = tmp_path / "report.json"
    assert scanhead(["verify", str(scan), "--gauge-diameter", "10.0", "--calibration", str(cal),
                     "--out", str(report)]) == 4
    got = json.loads(report.read_text())
    assert not got["pass"]["taper"] and got["taper_um"] > 5
