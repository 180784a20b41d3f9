"""regrind-scan/1: round trip, laziness, and one refusal test per contract breach."""
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from scanner.calibration import HeadCalibration
from scanner.scan_format import ScanFormatError, ScanWriter, open_scan

W, H = 64, 48
CAL = HeadCalibration.from_dict(
    {"plane": [0.0, 1.0, 0.0, 0.0]},
    {name: {"size": [W, H], "K": [[100, 0, 31.5], [0, 100, 23.5], [0, 0, 1]], "dist": [0, 0, 0, 0, 0],
            "R": np.eye(3).tolist(), "t": [0, 0, 100]} for name in ("cam0", "cam1")})


def frame(value: int, dtype=np.uint8) -> np.ndarray:
    img = np.zeros((H, W), dtype)
    img[:, 10 + value] = 200
    return img


@pytest.fixture
def scan_dir(tmp_path: Path) -> Path:
    with ScanWriter(tmp_path / "scan", CAL, tool_id="T-1") as w:
        w.add_step(0.0, {"cam0": frame(0), "cam1": frame(1, np.uint16)})
        w.add_step(1.0, {"cam0": frame(2)})  # cam1 missed a trigger
        w.set_background({"cam0": np.zeros((H, W), np.uint8)})
    return tmp_path / "scan"


def edit(scan_dir: Path, change) -> None:
    p = scan_dir / "scan.json"
    doc = json.loads(p.read_text())
    change(doc)
    p.write_text(json.dumps(doc))


def refused(scan_dir: Path, *fragments: str) -> str:
    with pytest.raises(ScanFormatError) as info:
        open_scan(scan_dir)
    msg = str(info.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, msg
    return msg


def test_round_trip(scan_dir: Path) -> None:
    scan = open_scan(scan_dir)
    assert scan.tool_id == "T-1"
    assert [s.theta_deg for s in scan.steps] == [0.0, 1.0]
    assert np.array_equal(scan.frame(0, "cam0"), frame(0))
    img16 = scan.frame(0, "cam1")
    assert img16.dtype == np.uint16 and np.array_equal(img16, frame(1, np.uint16))
    assert scan.frame(1, "cam1") is None
    assert scan.background_frame("cam0").max() == 0
    assert np.allclose(scan.cameras["cam1"].K, CAL.cameras["cam1"].K)
    assert [(st.index, cam) for st, cam, _ in scan.iter_frames()] == [(0, "cam0"), (0, "cam1"), (1, "cam0")]


def test_minimal_foreign_scan_is_accepted(tmp_path: Path) -> None:
    """Only the contract's keys, written by 'another tool' (no background, no tool_id)."""
    (tmp_path / "a").mkdir()
    cv2.imwrite(str(tmp_path / "a" / "f.png"), frame(3))
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0, 1, 0, 0]},
           "cameras": {"c": CAL.cameras["cam0"].to_dict()},
           "steps": [{"theta_deg": -5, "frames": {"c": "a/f.png"}}]}
    (tmp_path / "scan.json").write_text(json.dumps(doc))
    scan = open_scan(tmp_path / "scan.json")
    assert scan.tool_id is None and scan.steps[0].theta_deg == -5.0
    assert scan.frame(0, "c").shape == (H, W)


def test_frames_are_read_lazily(scan_dir: Path) -> None:
    scan = open_scan(scan_dir)
    # corrupt pixel data after opening: only the read that asks for it fails
    (scan_dir / "cam0" / "00001.png").write_bytes((scan_dir / "cam0" / "00001.png").read_bytes()[:40])
    assert scan.frame(0, "cam0") is not None
    with pytest.raises(ScanFormatError, match="steps\\[1\\].frames.cam0"):
        scan.frame(1, "cam0")


def test_malformed_json(scan_dir: Path) -> None:
    (scan_dir / "scan.json").write_text('{"format": "regrind-scan/1",')
    refused(scan_dir, "scan.json", "malformed JSON", "line 1")


def test_not_a_scan_folder(tmp_path: Path) -> None:
    refused(tmp_path, "scan.json not found")


@pytest.mark.parametrize("key", ["format", "laser", "cameras", "steps"])
def test_missing_top_level_key(scan_dir: Path, key: str) -> None:
    edit(scan_dir, lambda d: d.pop(key))
    refused(scan_dir, f": {key}: missing")


@pytest.mark.parametrize("key", ["K", "dist", "R", "t", "size"])
def test_missing_camera_key(scan_dir: Path, key: str) -> None:
    edit(scan_dir, lambda d: d["cameras"]["cam1"].pop(key))
    refused(scan_dir, f"cameras.cam1.{key}: missing")


def test_missing_theta(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["steps"][1].pop("theta_deg"))
    refused(scan_dir, "steps[1].theta_deg: missing")


def test_wrong_format_version(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d.update(format="regrind-scan/2"))
    refused(scan_dir, "format: must be 'regrind-scan/1'")


def test_missing_frame(scan_dir: Path) -> None:
    (scan_dir / "cam0" / "00001.png").unlink()
    refused(scan_dir, "00001.png", "steps[1].frames.cam0", "missing")


def test_unreadable_frame(scan_dir: Path) -> None:
    (scan_dir / "cam1" / "00000.png").write_bytes(b"this is not an image at all, not even close")
    refused(scan_dir, "steps[0].frames.cam1", "not a PNG")


def test_frame_path_escaping_the_folder(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["steps"][0]["frames"].update(cam0="../x.png"))
    refused(scan_dir, "steps[0].frames.cam0", "relative")


def test_frame_of_unknown_camera(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["steps"][0]["frames"].update(cam9="cam0/00000.png"))
    refused(scan_dir, "steps[0].frames.cam9", "not in 'cameras'")


def test_wrong_image_size(scan_dir: Path) -> None:
    cv2.imwrite(str(scan_dir / "cam0" / "00000.png"), np.zeros((H, W + 2), np.uint8))
    refused(scan_dir, "steps[0].frames.cam0", f"{W + 2}x{H}", f"{W}x{H}")


def test_colour_frame(scan_dir: Path) -> None:
    cv2.imwrite(str(scan_dir / "cam0" / "00000.png"), np.zeros((H, W, 3), np.uint8))
    refused(scan_dir, "steps[0].frames.cam0", "single-channel")


def test_wrong_bit_depth(scan_dir: Path) -> None:
    # a 1-bit greyscale PNG, written by hand (OpenCV does not write them)
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(b"\x00" + bytes((W + 7) // 8) for _ in range(H))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", W, H, 1, 0, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    (scan_dir / "cam0" / "00000.png").write_bytes(png)
    refused(scan_dir, "steps[0].frames.cam0", "8 or 16 bit", "1 bit")


def test_non_unit_plane_normal(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["laser"].update(plane=[0.0, 1.1, 0.0, 0.0]))
    refused(scan_dir, "laser.plane", "unit vector")


def test_non_orthonormal_rotation(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["cameras"]["cam0"].update(R=[[1, 0, 0], [0, 1, 0.01], [0, 0, 1]]))
    refused(scan_dir, "cameras.cam0.R", "rotation")


def test_reflection_is_not_a_rotation(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["cameras"]["cam0"].update(R=[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]))
    refused(scan_dir, "cameras.cam0.R", "det +1")


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_number(scan_dir: Path, value: str) -> None:
    p = scan_dir / "scan.json"
    doc = json.loads(p.read_text())
    doc["cameras"]["cam0"]["t"][2] = "__X__"
    p.write_text(json.dumps(doc).replace('"__X__"', value))
    refused(scan_dir, "cameras.cam0.t[2]", "finite")


def test_bad_shapes_and_types(scan_dir: Path) -> None:
    edit(scan_dir, lambda d: d["cameras"]["cam0"].update(dist=[0, 0, 0, 0]))
    refused(scan_dir, "cameras.cam0.dist", "shape [5]")
    edit(scan_dir, lambda d: d["cameras"]["cam0"].update(dist=[0] * 5, size=[64.5, 48]))
    refused(scan_dir, "cameras.cam0.size")
    edit(scan_dir, lambda d: (d["cameras"]["cam0"].update(size=[W, H]), d["steps"][0].update(theta_deg="0")))
    refused(scan_dir, "steps[0].theta_deg", "number")


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("filtered", [False, True])
def test_fast_and_libpng_decoding_agree(tmp_path: Path, dtype, filtered: bool) -> None:
    """Our unfiltered frames take the fast path; filtered ones (other tools) go to libpng."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, np.iinfo(dtype).max, size=(H, W), dtype=dtype)
    with ScanWriter(tmp_path / "s", CAL) as w:
        w.add_step(0.0, {"cam0": img})
    if filtered:  # rewrite as libpng's default (adaptive filters) would
        cv2.imwrite(str(tmp_path / "s" / "cam0" / "00000.png"), img)
    from scanner.scan_format import _decode_unfiltered_png
    data = (tmp_path / "s" / "cam0" / "00000.png").read_bytes()
    assert (_decode_unfiltered_png(data) is None) == filtered
    got = open_scan(tmp_path / "s").frame(0, "cam0")
    assert got.dtype == dtype and np.array_equal(got, img)
    got[0, 0] = 1  # frames are writable arrays, like any decoded image


def test_a_flipped_bit_in_the_pixel_data_is_refused_not_decoded_wrong(tmp_path: Path) -> None:
    img = np.random.default_rng(4).integers(0, 255, size=(H, W), dtype=np.uint8)
    with ScanWriter(tmp_path / "s", CAL) as w:
        w.add_step(0.0, {"cam0": img})
    path = tmp_path / "s" / "cam0" / "00000.png"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x10  # inside the compressed rows (IDAT), PNG structure intact
    path.write_bytes(bytes(data))
    from scanner.scan_format import _decode_unfiltered_png
    assert _decode_unfiltered_png(bytes(data)) is None
    with pytest.raises(ScanFormatError, match="cannot be decoded"):
        open_scan(tmp_path / "s").frame(0, "cam0")


def test_cropped_frames_are_read_full_size(tmp_path: Path) -> None:
    """The contract's crop form beside plain paths in one scan (refused as 'not a path' before)."""
    (tmp_path / "a").mkdir()
    crop = (np.arange(6 * 4).reshape(4, 6) + 1).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "a" / "crop.png"), crop)
    cv2.imwrite(str(tmp_path / "a" / "full.png"), frame(3))
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0, 1, 0, 0]},
           "cameras": {"c": CAL.cameras["cam0"].to_dict()},
           "steps": [{"theta_deg": 0, "frames": {"c": {"file": "a/crop.png", "origin": [W - 6, 10]}}},
                     {"theta_deg": 1, "frames": {"c": "a/full.png"}}]}
    (tmp_path / "scan.json").write_text(json.dumps(doc))
    scan = open_scan(tmp_path)
    img = scan.frame(0, "c")
    assert img.shape == (H, W) and np.array_equal(img[10:14, W - 6:], crop)
    assert img.sum() == crop.sum()  # nothing outside the crop
    assert np.array_equal(scan.frame(1, "c"), frame(3))


@pytest.mark.parametrize("entry, fragments", [
    ({"file": "a/crop.png", "origin": [W - 5, 0]}, ("steps[0].frames.c", "reaches outside", f"{W}x{H}")),
    ({"file": "a/crop.png", "origin": [0, H - 3]}, ("steps[0].frames.c", "reaches outside")),
    ({"file": "a/crop.png", "origin": [-1, 0]}, ("steps[0].frames.c.origin", "integers >= 0")),
    ({"file": "a/crop.png"}, ("steps[0].frames.c.origin",)),
    ({"origin": [0, 0]}, ("steps[0].frames.c.file", "missing")),
    ({"file": "../crop.png", "origin": [0, 0]}, ("steps[0].frames.c.file", "relative")),
    ({"file": "a/crop.png", "origin": [0, 0], "level_dn": 3.0}, ("steps[0].frames.c.noise_dn", "all of")),
    ({"file": "a/crop.png", "origin": [0, 0], "level_dn": 3.0, "noise_dn": -1, "saturated_share": 0,
      "reduced_level_dn": 3.0},
     ("steps[0].frames.c.noise_dn", ">= 0")),
])
def test_bad_crops_are_refused(tmp_path: Path, entry: dict, fragments: tuple) -> None:
    (tmp_path / "a").mkdir()
    cv2.imwrite(str(tmp_path / "a" / "crop.png"), np.ones((4, 6), np.uint8))
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0, 1, 0, 0]},
           "cameras": {"c": CAL.cameras["cam0"].to_dict()}, "steps": [{"theta_deg": 0, "frames": {"c": entry}}]}
    (tmp_path / "scan.json").write_text(json.dumps(doc))
    refused(tmp_path, *fragments)


def test_a_crop_too_small_to_hold_a_line_is_an_empty_line_not_an_error(tmp_path: Path) -> None:
    """Another tool's 6x4 crop: the analysis reads it and reports why it has no line."""
    from scanner.vision import VisionParams, build_cloud
    (tmp_path / "a").mkdir()
    cv2.imwrite(str(tmp_path / "a" / "crop.png"), np.full((4, 6), 200, np.uint8))
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0, 1, 0, 0]},
           "cameras": {"c": CAL.cameras["cam0"].to_dict()},
           "steps": [{"theta_deg": 0, "frames": {"c": {"file": "a/crop.png", "origin": [10, 10]}}}]}
    (tmp_path / "scan.json").write_text(json.dumps(doc))
    cloud = build_cloud(open_scan(tmp_path), VisionParams(workers=1))
    assert [ln.reason for ln in cloud.per_camera] == ["no line: the crop (6x4 px) is too small to hold one"]
