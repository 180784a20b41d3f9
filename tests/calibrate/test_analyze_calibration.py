"""``scanhead analyze --calibration CAL.json``: the calibration's cameras and plane replace the scan's own."""
import json

import cv2
import numpy as np
import pytest

from scanner.calibration import CalibrationFileError, load_calibration

CAM = {"size": [16, 12], "K": [[20.0, 0, 7.5], [0, 20.0, 5.5], [0, 0, 1]], "dist": [0.0] * 5,
       "R": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], "t": [0.0, 0.0, 100.0]}


def _scan(folder):
    (folder / "cam0").mkdir(parents=True)
    cv2.imwrite(str(folder / "cam0" / "00000.png"), np.zeros((12, 16), np.uint8))
    (folder / "scan.json").write_text(json.dumps({
        "format": "regrind-scan/1", "laser": {"plane": [0.0, 1.0, 0.0, 0.0]}, "cameras": {"cam0": CAM},
        "steps": [{"theta_deg": 0.0, "frames": {"cam0": "cam0/00000.png"}}]}))
    return folder


def _cal(path, cameras, plane=(0.0, 1.0, 0.0, -0.25), **extra):
    path.write_text(json.dumps({"format": "regrind-calibration/1", "laser": {"plane": list(plane)},
                                "cameras": cameras, "residuals": {}, **extra}))
    return path


@pytest.mark.parametrize("doc, key", [
    ({"format": "regrind-scan/1", "laser": {"plane": [0, 1, 0, 0]}, "cameras": {"cam0": CAM}}, "format"),
    ({"format": "regrind-calibration/1", "cameras": {"cam0": CAM}}, "laser"),
    ({"format": "regrind-calibration/1", "laser": {"plane": [0, 1, 0, 0]}, "cameras": {"cam0": {**CAM, "K": 1}}},
     "cameras.cam0.K"),
    ({"format": "regrind-calibration/1", "laser": {"plane": [0, 2, 0, 0]}, "cameras": {"cam0": CAM}}, "laser.plane"),
])
def test_a_bad_calibration_file_names_the_file_and_key(tmp_path, doc, key):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationFileError) as exc:
        load_calibration(path)
    assert exc.value.key == key and str(exc.value).startswith(f"{path}: {key}:")


def test_a_calibration_without_the_scans_camera_is_refused(tmp_path, scanhead_analyze, capsys):
    scan = _scan(tmp_path / "scan")
    cal = _cal(tmp_path / "cal.json", {"cam1": CAM})
    out = tmp_path / "result.json"
    assert scanhead_analyze([str(scan), "--calibration", str(cal), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no camera 'cam0'" in err[0]
    assert not out.exists()


def test_a_camera_of_another_size_is_refused(tmp_path, scanhead_analyze, capsys):
    scan = _scan(tmp_path / "scan")
    cal = _cal(tmp_path / "cal.json", {"cam0": {**CAM, "size": [32, 24]}})
    assert scanhead_analyze([str(scan), "--calibration", str(cal)]) == 2
    assert "32x24 px, the scan's 16x12 px" in capsys.readouterr().err


def test_the_analysis_sees_the_calibrations_cameras_and_plane(tmp_path, monkeypatch):
    import scanner.analysis as analysis

    scan = _scan(tmp_path / "scan")
    moved = {**CAM, "t": [0.5, 0.0, 100.0]}
    calib = load_calibration(_cal(tmp_path / "cal.json", {"cam0": moved, "cam9": CAM}))
    seen = {}

    class Stop(Exception):
        pass

    def build_cloud(scan_, *a, **k):  # where the analysis hands the scan to vision
        seen["calibration"] = scan_.calibration
        raise Stop

    monkeypatch.setattr(analysis, "build_cloud", build_cloud)
    with pytest.raises(Stop):
        analysis.analyse_scan(scan, calibration=calib)
    got = seen["calibration"]
    assert list(got.cameras) == ["cam0"] and got.cameras["cam0"].t.tolist() == [0.5, 0.0, 100.0]
    assert got.laser.d_mm == -0.25
    with pytest.raises(Stop):  # without --calibration the scan's own
        analysis.analyse_scan(scan)
    assert seen["calibration"].cameras["cam0"].t.tolist() == [0.0, 0.0, 100.0]
