"""``scanhead calibrate`` on a twin capture: the contract's file, the truth through the pixels, the refusals."""
import json

import pytest

from scanner.calibrate.compare import compare_calibrations
from scanner.calibration import HeadCalibration, load_calibration


@pytest.fixture(scope="module")
def calibrated(capture_dir, tmp_path_factory):
    from scanner.cli import main
    out = tmp_path_factory.mktemp("cal") / "cal.json"
    assert main(["calibrate", str(capture_dir), "--out", str(out)]) == 0
    return out


def _truth(capture_dir) -> HeadCalibration:
    t = json.loads((capture_dir / "truth.json").read_text())["calibration"]
    return HeadCalibration.from_dict(t["laser"], t["cameras"])


def test_the_file_is_the_contracts(calibrated):
    doc = json.loads(calibrated.read_text())
    assert doc["format"] == "regrind-calibration/1"
    calib = load_calibration(calibrated)  # the analysis's own reader takes it
    n = calib.laser.normal
    assert n[0] == 0.0 and n[1] > 0
    assert all(c.centre_mm[0] > 0 for c in calib.cameras.values())
    res = doc["residuals"]
    for cam in ("cam0", "cam1"):
        assert 0 < res[cam]["reprojection_px"] < 0.2 and res[cam]["views"] >= 8
    assert 0 < res["laser_plane_mm"] < 0.02 and 0 < res["axis_mm"] < 0.05
    assert {"camera", "kind", "index", "reason"} <= set(res["left_out"][0])  # the edge-on views are listed


def test_recovered_against_the_truth_through_the_pixels(calibrated, capture_dir):
    """At 0.06 mm per pixel and 8 bit, the half-scale twin's floor: tens of um, hundredths of a degree."""
    got = compare_calibrations(load_calibration(calibrated), _truth(capture_dir), z_mm=(35.0, 58.0),
                               across_mm=(-2.0, 8.0))
    assert got["points"] > 300
    assert got["sheet_um"] < 60 and got["axis_um"] < 40 and got["plane_um"] < 60
    assert got["axis_deg"] < 0.1 and got["plane_deg"] < 0.3


def test_the_comparison_can_fail(capture_dir):
    true = _truth(capture_dir)
    cam = true.cameras["cam0"]
    K = cam.K.copy()
    K[0, 0] *= 1.001  # a 0.1 % focal length error
    import dataclasses
    bad = HeadCalibration({**true.cameras, "cam0": dataclasses.replace(cam, K=K)}, true.laser)
    assert compare_calibrations(bad, true, z_mm=(35.0, 58.0))["sheet_um"] > 5


def _refused(scanhead, capsys, folder, tmp_path, needle):
    out = tmp_path / "cal.json"
    assert scanhead(["calibrate", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_target_not_found_in_enough_views(scanhead, capsys, edited, tmp_path):
    def wrong_board(d):  # a board of other size than the capture says: found nowhere (a few frames: it is slow)
        d["target"]["inner_corners"] = [7, 6]
        d["free"] = d["free"][:2]
        d["axis"]["steps"] = d["axis"]["steps"][3:6]
    folder = edited(wrong_board)
    _refused(scanhead, capsys, folder, tmp_path, "target not found in enough views")


def test_views_all_parallel_to_one_line_are_degenerate(scanhead, capsys, edited, tmp_path):
    # without the free views only the axis views are left, and every one of them is parallel to the axis
    folder = edited(lambda d: d.update(free=[]))
    _refused(scanhead, capsys, folder, tmp_path, "views too alike for the intrinsics")


def test_axis_turning_the_wrong_way(scanhead, capsys, edited, tmp_path):
    def flip(d):
        for st in d["axis"]["steps"]:
            st["theta_deg"] = -st["theta_deg"]
    _refused(scanhead, capsys, edited(flip), tmp_path, "turning sense is reversed")


def test_no_laser_line(scanhead, capsys, edited, tmp_path):
    def dark(d):
        for st in d["axis"]["steps"]:
            st["laser_frames"] = {}
    _refused(scanhead, capsys, edited(dark), tmp_path, "no laser line")


def test_cameras_that_disagree_on_the_target(scanhead, capsys, edited, tmp_path):
    def shift(d):  # cam1's frames one reading late: what a camera triggered late sees
        steps = d["axis"]["steps"]
        for a, b in zip(steps, steps[1:]):
            if "cam1" in b["frames"]:
                a["frames"]["cam1"] = b["frames"]["cam1"]
            else:
                a["frames"].pop("cam1", None)
        steps[-1]["frames"].pop("cam1", None)
    _refused(scanhead, capsys, edited(shift), tmp_path, "cameras disagree")


def test_cameras_that_disagree_on_the_laser_plane(scanhead, capsys, edited, tmp_path):
    def shift(d):  # cam1's laser frames one reading late
        steps = d["axis"]["steps"]
        for a, b in zip(steps, steps[1:]):
            a["laser_frames"]["cam1"] = b["laser_frames"].get("cam1", a["laser_frames"].get("cam1"))
    _refused(scanhead, capsys, edited(shift), tmp_path, "cameras disagree on the laser plane")


def test_free_views_all_tilted_about_one_line_are_degenerate(scanhead, capsys, edited, tmp_path):
    """Hand-held views turned only about the machine z: with the axis views every plane is parallel to z."""
    from scanner.calibrate.target import target_from_doc
    from scanner.twin.calib_render import WHITE, free_poses, render_target_frame, scaled_rig
    from scanner.twin.rig import load_rig

    import cv2

    from tests.calibrate.conftest import CHESS, _fail

    rig = scaled_rig(load_rig("head_1280_tilted"), 0.5)
    target = target_from_doc(CHESS, _fail)
    poses = free_poses(rig, target, 4, seed=2, about_one_line=True)

    def one_line(d):
        d["free"] = [{"frames": {c: f"{c}/line_{k}.png" for c in ("cam0", "cam1")}} for k in range(len(poses))]

    folder = edited(one_line)
    for k, pose in enumerate(poses):
        for c in ("cam0", "cam1"):
            img = render_target_frame(rig, c, target, pose, k, 0.6 * rig.optics.full_well_e / WHITE, ss=2)
            cv2.imwrite(str(folder / c / f"line_{k}.png"), img)
    _refused(scanhead, capsys, folder, tmp_path, "views too alike for the intrinsics")


def test_a_free_view_whose_frames_show_two_poses_is_left_out(scanhead, edited, tmp_path, capture_dir, calibrated):
    doc = json.loads((capture_dir / "capture.json").read_text())
    lost = {(e["camera"], e["index"]) for e in json.loads(calibrated.read_text())["residuals"]["left_out"]
            if e["kind"] == "free"}
    both = [k for k, v in enumerate(doc["free"])
            if all(c in v["frames"] and (c, k) not in lost for c in ("cam0", "cam1"))]

    assert len(both) >= 3

    def swap(d):  # cam1's frame of one free view taken of another pose: both see a target, not the same one
        d["free"][both[0]]["frames"]["cam1"] = d["axis"]["steps"][4]["frames"]["cam1"]
    out = tmp_path / "cal.json"
    assert scanhead(["calibrate", str(edited(swap)), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    outliers = [e for e in doc["residuals"]["left_out"] if e["reason"].startswith("outlier in the joint fit")]
    assert outliers and all(e["kind"] == "free" and e["index"] == both[0] for e in outliers)
    assert doc["residuals"]["cam1"]["reprojection_px"] < 0.2  # the rest fits as before


def test_intrinsics_from_an_earlier_calibration_need_no_free_views(scanhead, edited, tmp_path, capture_dir):
    true = json.loads((capture_dir / "truth.json").read_text())["calibration"]["cameras"]

    def known(d):  # no free views at all: refused as degenerate without the known intrinsics (test above)
        d["free"] = []
        d["intrinsics"] = {"from": "truth.json", "cameras": {c: {"K": true[c]["K"], "dist": true[c]["dist"]}
                                                             for c in true}}
    out = tmp_path / "cal.json"
    assert scanhead(["calibrate", str(edited(known)), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    for c in true:
        assert doc["cameras"][c]["K"] == true[c]["K"] and doc["cameras"][c]["dist"] == true[c]["dist"]
    got = compare_calibrations(load_calibration(out), _truth(capture_dir), z_mm=(35.0, 58.0), across_mm=(-2.0, 8.0))
    assert got["sheet_um"] < 60 and got["axis_um"] < 40


def test_known_intrinsics_are_checked(edited):
    from scanner.calibrate.capture import CaptureFormatError, open_capture

    folder = edited(lambda d: d.update(intrinsics={"cameras": {"cam0": {"K": [[1, 0, 0], [0, 1, 0], [0, 0, 2]],
                                                                          "dist": [0] * 5}}}))
    with pytest.raises(CaptureFormatError, match="intrinsics.cameras.cam0.K"):
        open_capture(folder)
