"""build_cloud end to end on a recorded scan of analytic stripes (a cylinder with runout), and PLY export."""
import os
import subprocess
import sys

import numpy as np
import pytest
from plyfile import PlyData

from scanner.calibration import HeadCalibration, LaserPlane
from scanner.scan_format import ScanWriter, open_scan
from scanner.vision import VisionParams, build_cloud, write_ply
from scanner.vision.synthetic import look_at_camera, stripe_image

SIZE = (640, 480)
RADIUS, RUNOUT = 5.0, 0.2           # cylinder axis 0.2 mm off the rotary axis, along tool-frame x
THETAS = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
HIDDEN = {"cam0": (12.0, 14.0), "cam1": (5.0, 7.0)}   # where each camera does not see the line


def calibration():
    cams = {}
    for name, sign in (("cam0", 1.0), ("cam1", -1.0)):
        a = np.radians(45.0)
        centre = np.array([5.0 + 100 * np.cos(a), sign * 100 * np.sin(a), 10.0])
        cams[name] = look_at_camera(name, centre, [5.0, 0.0, 10.0], [0.0, 0.0, 1.0], 1600.0, SIZE,
                                    dist=(-0.05, 0.01, 0.0, 0.0, 0.0))
    return HeadCalibration(cams, LaserPlane(np.array([0.0, 1.0, 0.0]), 0.0))


def lit_points_mm(theta_deg, z):
    """Where the sheet y = 0 meets the cylinder on the projector side, machine frame."""
    t = np.radians(theta_deg)
    cx, cy = RUNOUT * np.cos(t), -RUNOUT * np.sin(t)           # Rz(-theta) of the tool-frame centre
    return np.column_stack([cx + np.sqrt(RADIUS ** 2 - cy ** 2) * np.ones_like(z), np.zeros_like(z), z])


def fixture_glint():
    g = np.zeros(SIZE[::-1], np.uint8)
    g[50:400, 40:43] = [60, 120, 60]
    return g


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scan")
    calib = calibration()
    z = np.arange(3.0, 17.0, 0.002)
    with ScanWriter(folder, calib, tool_id="T-CYL") as w:
        w.set_background({c: fixture_glint() + 10 for c in calib.cameras})
        for i, theta in enumerate(THETAS):
            frames = {}
            for name, cam in calib.cameras.items():
                if i == 2 and name == "cam1":
                    continue                                      # a missed trigger
                lo, hi = HIDDEN[name]
                zc = z[(z < lo) | (z > hi)]
                img = stripe_image(cam.project(lit_points_mm(theta, zc)), SIZE, seed=i, noise_dn=1.5)
                frames[name] = np.maximum(img, fixture_glint() + 10)
            w.add_step(theta, frames)
    return open_scan(folder)


def radial_error_mm(xyz):
    return np.hypot(xyz[:, 0] - RUNOUT, xyz[:, 1]) - RADIUS


def test_cloud_points_lie_on_the_true_surface(scan):
    cloud = build_cloud(scan, VisionParams(workers=1))
    assert len(cloud.fused) == len(THETAS) and len(cloud.per_camera) == 2 * len(THETAS)
    err = radial_error_mm(cloud.points_mm())
    assert np.median(np.abs(err)) <= 0.002 and np.abs(err).max() <= 0.012
    for ln in cloud.fused:
        assert np.all(np.diff(ln.xyz_mm[:, 2]) >= 0)              # ordered along the sheet
        z = ln.xyz_mm[:, 2]
        assert z.min() < 3.2 and z.max() > 16.8                    # the whole line (ends trimmed by ~2 px)
        hidden = (z > 12.2) & (z < 13.8) if ln.step != 2 else (z > 5.2) & (z < 6.8)
        assert hidden.sum() > 0 or ln.step == 2
    s = cloud.stats
    assert s["frames"] == 11 and s["missing_frames"] == 1
    assert s["fusion"]["averaged"] > 0 and s["fusion"]["single"] > 0 and s["fusion"]["disagreed"] <= 10
    assert set(s["timing_s"]) == {"read", "extract", "triangulate", "stray", "fuse", "wall"}
    assert s["stray"]["unconfirmed"] + s["stray"]["outside_envelope"] <= 0.002 * s["stray"]["points"]  # clean: kept
    missing = [ln for ln in cloud.per_camera if ln.step == 2 and ln.camera == "cam1"][0]
    assert len(missing) == 0 and missing.reason == "frame missing"
    # the sheet samples the tool along phi = theta (geometry.md)
    phi = np.degrees(np.arctan2(cloud.fused[1].xyz_mm[:, 1], cloud.fused[1].xyz_mm[:, 0]))
    np.testing.assert_allclose(phi, 60.0, atol=0.01)


def test_process_pool_gives_the_same_cloud(scan):
    one = build_cloud(scan, VisionParams(workers=1))
    two = build_cloud(scan, VisionParams(workers=2))
    for a, b in zip(one.fused, two.fused):
        np.testing.assert_array_equal(a.xyz_mm, b.xyz_mm)
    assert one.stats["fusion"] == two.stats["fusion"]


def test_thinning_route_builds_a_coarser_cloud(scan):
    cloud = build_cloud(scan, VisionParams(method="thinning", workers=1))
    err = radial_error_mm(cloud.points_mm())
    assert cloud.stats["method"] == "thinning"
    assert 0.002 < np.median(np.abs(err)) <= 0.06                # pixel-quantised: worse, still sane


def read_ply(path):
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode().splitlines()
    n = int([h for h in header if h.startswith("element vertex")][0].split()[-1])
    props = [h.split()[1:] for h in header if h.startswith("property")]
    types = {"double": "<f8", "float": "<f4", "int": "<i4", "uchar": "u1"}
    dtype = np.dtype([(name, types[t]) for t, name in props])
    return header, n, raw[end:], dtype


def test_ply_binary_and_ascii(scan, tmp_path):
    cloud = build_cloud(scan, VisionParams(workers=1))
    path = write_ply(cloud, tmp_path / "cloud.ply")
    ply = PlyData.read(str(path))                     # an independent reader agrees
    v = ply["vertex"]
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), cloud.points_mm())
    assert v["x"].dtype == np.float64 and set(v.data.dtype.names) >= {"weight", "theta_deg", "step", "camera"}
    header, n, body, dtype = read_ply(path)
    assert header[1] == "format binary_little_endian 1.0" and n == len(cloud.points_mm())
    rec = np.frombuffer(body, dtype, count=n)
    assert len(body) == n * dtype.itemsize
    np.testing.assert_array_equal(np.column_stack([rec["x"], rec["y"], rec["z"]]), cloud.points_mm())
    assert set(np.unique(rec["step"])) == set(range(len(THETAS)))
    path = write_ply(cloud, tmp_path / "cams.ply", which="cameras", binary=False)
    assert PlyData.read(str(path)).text and len(PlyData.read(str(path))["vertex"]) == len(np.concatenate(
        [ln.xyz_mm for ln in cloud.per_camera]))
    header, n, body, _ = read_ply(path)
    assert "comment camera 0 cam0" in header and "comment camera 1 cam1" in header
    rows = np.loadtxt(body.decode().splitlines())
    assert rows.shape == (n, 7) and n == sum(len(ln) for ln in cloud.per_camera)
    with pytest.raises(ValueError, match="which"):
        write_ply(cloud, tmp_path / "x.ply", which="both")


FAULTS_PER_FRAME = """
import resource, sys, zlib
import numpy as np
from scanner.vision import keep_frame_memory
if sys.argv[1] == "keep":
    assert keep_frame_memory()
data = zlib.compress(np.random.default_rng(0).integers(0, 8, 1920 * 2560, np.uint8).tobytes(), 1)

def frame():  # a 2560x1920 frame's buffers, alive together: inflated bytes, writable copy, temporaries
    raw = zlib.decompress(data)
    a = np.frombuffer(raw, np.uint8).copy()
    b = a + 1
    return int((b // 2)[0])

frame()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    frame()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux") or "CS_GNU_LIBC_VERSION" not in os.confstr_names,
                    reason="glibc only")
def test_keep_frame_memory_stops_page_faults_on_every_frame():
    def faults(mode):
        out = subprocess.run([sys.executable, "-c", FAULTS_PER_FRAME, mode], capture_output=True, text=True, check=True)
        return float(out.stdout)
    # a 5 MB buffer is 1280 pages: faulted in again on every frame by default, reused once kept
    assert faults("default") > 1000
    assert faults("keep") < 100
