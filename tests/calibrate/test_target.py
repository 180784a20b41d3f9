"""Targets: OpenCV's object points and the printed pattern; detection against the twin's truth."""
import numpy as np
import pytest

from scanner.calibrate.target import target_from_doc
from scanner.twin.calib_render import clamped_mount, free_poses, render_target_frame, scaled_rig
from scanner.twin.rig import load_rig

from tests.calibrate.conftest import CHESS, _fail

CHARUCO = {"type": "charuco", "squares": [10, 7], "square_mm": 2.5, "marker_mm": 1.8, "dictionary": "DICT_4X4_50"}
# at half scale a marker cell of the board above is 2.5 px, too few for ArUco: larger squares there
CHARUCO_HALF = {"type": "charuco", "squares": [7, 5], "square_mm": 3.5, "marker_mm": 2.6, "dictionary": "DICT_4X4_50"}


def test_chessboard_convention():
    t = target_from_doc(CHESS, _fail)
    assert np.allclose(t.corners_mm[1], [2.5, 0, 0]) and np.allclose(t.corners_mm[9], [0, 2.5, 0])
    got = t.reflectance(np.array([[1.25, 1.25], [3.75, 1.25], [-1.0, -1.0], [-1.0, 1.0], [-3.0, 1.0]]))
    assert got[:4].tolist() == [0.0, 1.0, 0.0, 1.0] and np.isnan(got[4])  # outside the pattern: no print


def test_charuco_convention_is_opencvs():
    t = target_from_doc(CHARUCO, _fail)
    assert np.allclose(t.corners_mm[0], [2.5, 2.5, 0])  # corner id 0 at (square, square)
    assert t.reflectance(np.array([[1.25, 1.25]]))[0] == 0.0  # the first square is black


@pytest.mark.parametrize("doc, key", [
    ({**CHESS, "inner_corners": [8, 6]}, "target.inner_corners"),
    ({**CHESS, "square_mm": -1}, "target.square_mm"),
    ({**CHARUCO, "marker_mm": 2.5}, "target.marker_mm"),
    ({**CHARUCO, "dictionary": "DICT_NOPE"}, "target.dictionary"),
    ({**CHARUCO, "squares": [20, 20]}, "target.dictionary"),
    ({"type": "circles"}, "target.type"),
])
def test_bad_targets_are_refused_naming_the_key(doc, key):
    with pytest.raises(ValueError, match=f"^{key}:"):
        target_from_doc(doc, _fail)


@pytest.mark.parametrize("doc, least, rms_px", [(CHESS, 54, 0.1), (CHARUCO_HALF, 12, 0.2)],
                         ids=["chessboard", "charuco"])
def test_corners_on_a_rendered_frame_match_the_truth(doc, least, rms_px):
    """In object order and sub-pixel (ChArUco's window stays off the markers: 3 px here, noisier)."""
    rig = scaled_rig(load_rig("head_1280_tilted"), 0.5)
    target = target_from_doc(doc, _fail)
    R, t = free_poses(rig, target, 1, seed=0)[0]
    img = render_target_frame(rig, "cam0", target, (R, t), seed=1, illumination_e=6000.0, ss=2)
    det = target.detect(img)
    assert det is not None and len(det.ids) >= least
    true = rig.calibration.cameras["cam0"].project(det.object_mm @ R.T + t)
    err = np.linalg.norm(det.image_px - true, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < rms_px and err.max() < 3 * rms_px


def test_the_back_of_the_plate_is_no_target():
    rig = scaled_rig(load_rig("head_1280_tilted"), 0.5)
    target = target_from_doc(CHESS, _fail)
    mount = clamped_mount(target)
    from scanner.twin.calib_render import axis_pose
    img = render_target_frame(rig, "cam0", target, axis_pose(mount, 180.0), seed=1, illumination_e=6000.0, ss=2)
    assert img.max() > 30  # the plate is there, seen from behind
    assert target.detect(img) is None
