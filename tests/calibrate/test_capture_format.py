"""A capture that breaks regrind-calib/1 is refused with one line naming the file and the key."""
import pytest

from scanner.calibrate.capture import CaptureFormatError, open_capture


@pytest.mark.parametrize("change, key", [
    (lambda d: d.update(format="regrind-calib/2"), "format"),
    (lambda d: d.pop("axis"), "axis"),
    (lambda d: d["axis"].pop("target_origin_z_mm"), "axis.target_origin_z_mm"),
    (lambda d: d["axis"]["steps"][0].update(theta_deg="ten"), "axis.steps[0].theta_deg"),
    (lambda d: d["axis"]["steps"][0]["frames"].update(cam9="cam0/axis_000.png"), "axis.steps[0].frames.cam9"),
    (lambda d: d["free"][0]["frames"].update(cam0="../x.png"), "free[0].frames.cam0"),
    (lambda d: d["free"][0]["frames"].update(cam0="cam0/missing.png"), "free[0].frames.cam0"),
    (lambda d: d["cameras"]["cam0"].update(size=[0, 10]), "cameras.cam0.size"),
    (lambda d: d["target"].update(type="dots"), "target.type"),
])
def test_refusals_name_the_key(edited, change, key):
    folder = edited(change)
    with pytest.raises(CaptureFormatError) as exc:
        open_capture(folder)
    assert exc.value.key == key and str(exc.value).startswith(str(folder / "capture.json"))


def test_a_frame_of_the_wrong_size_names_the_frame(edited, tmp_path):
    import cv2
    import numpy as np
    folder = edited(lambda d: None)
    cv2.imwrite(str(folder / "cam0" / "free_000.png"), np.zeros((10, 10), np.uint8))
    cap = open_capture(folder)
    with pytest.raises(CaptureFormatError, match="free_000.png: free.0..frames.cam0: frame is 10x10"):
        cap.read(cap.free[0]["cam0"], "cam0", "free[0].frames.cam0")
