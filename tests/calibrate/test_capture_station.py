"""``scanhead capture-calibration`` on the sim station: the station's own devices record a capture."""
import json

import numpy as np

from scanner.calibrate.capture import open_capture
from scanner.vision.extract import extract_line


def _earlier_calibration(path, rig_name="head_1280"):
    from scanner.calibrate.frame import contract_frame
    from scanner.twin.rig import load_rig

    calib, _ = contract_frame(load_rig(rig_name).calibration)
    path.write_text(json.dumps({"format": "regrind-calibration/1", **calib.to_dict(), "residuals": {}}))
    return path, calib


def test_the_sim_station_records_a_capture_the_calibration_reads(scanhead, tmp_path):
    out = tmp_path / "capture"
    earlier, calib = _earlier_calibration(tmp_path / "earlier.json")
    assert scanhead(["capture-calibration", "--station", "sim", "--rig", "head_1280", "--free-views", "1",
                     "--steps-deg=0:0:1", "--intrinsics-from", str(earlier), "--out", str(out)]) == 0
    cap = open_capture(out)  # the contract's format
    assert set(cap.known_intrinsics) == {"cam0", "cam1"}
    assert np.array_equal(cap.known_intrinsics["cam1"][0], calib.cameras["cam1"].K)
    assert len(cap.free) == 1 and [st.theta_deg for st in cap.steps] == [cap.steps[0].theta_deg]
    assert abs(cap.steps[0].theta_deg) < 0.05  # the axis reading as measured, near the one asked for
    for cam in ("cam0", "cam1"):
        # the held target under the head's illumination, the clamped one too; laser frames: the line
        assert cap.target.detect(cap.read(cap.free[0][cam], cam, "free")) is not None
        assert cap.target.detect(cap.read(cap.steps[0].frames[cam], cam, "axis")) is not None
        laser = cap.read(cap.steps[0].laser_frames[cam], cam, "laser")
        assert len(extract_line(laser)) > 100 and cap.target.detect(laser) is None  # illumination off
    truth = json.loads((out / "truth.json").read_text())
    assert truth["rig"] == "head_1280" and np.isclose(cap.target_origin_z_mm, truth["mount"]["t"][2])


def test_a_real_station_needs_the_target_and_its_fixture(scanhead, tmp_path, capsys):
    assert scanhead(["capture-calibration", "--station", "grinder", "--out", str(tmp_path / "c")]) == 2
    assert "--target is needed on a real station" in capsys.readouterr().err


def test_intrinsics_from_a_calibration_without_a_station_camera_are_refused(scanhead, tmp_path, capsys):
    earlier, calib = _earlier_calibration(tmp_path / "earlier.json")
    doc = json.loads(earlier.read_text())
    del doc["cameras"]["cam1"]
    earlier.write_text(json.dumps(doc))
    assert scanhead(["capture-calibration", "--station", "sim", "--intrinsics-from", str(earlier),
                     "--out", str(tmp_path / "c")]) == 2
    assert "no camera cam1 of the station" in capsys.readouterr().err
