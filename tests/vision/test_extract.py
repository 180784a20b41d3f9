"""Line extraction on analytic stripes with exactly known centres (both methods, bad frames)."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanner.vision import VisionError, VisionParams, extract_line
from scanner.vision.synthetic import curve_px, distance_to_polyline_px, stripe_image

SIZE = (800, 600)
KINDS = ["steep", "slant30", "slant45", "flat", "corner"]


def run(kind, method="gaussian", params=None, seed=3, **render):
    curve = curve_px(kind, SIZE)
    img = stripe_image(curve, SIZE, seed=seed, **render)
    lc = extract_line(img, method, params)
    d = distance_to_polyline_px(lc.uv_px, curve)
    # coverage: share of the true curve with an extracted centre within 1.5 px
    near = cKDTree(lc.uv_px).query(curve[::10])[0] <= 1.5 if len(lc) else np.zeros(1, bool)
    return lc, d, near.mean()


def rms(d):
    return float(np.sqrt(np.mean(d ** 2)))


@pytest.mark.parametrize("kind", KINDS)
def test_gaussian_clean_is_subpixel_in_every_direction(kind):
    lc, d, cov = run(kind)
    assert lc.reason == ""
    assert rms(d) <= 0.03 and d.max() <= 0.15
    assert cov >= 0.95
    assert np.all((lc.weight > 0.5) & (lc.weight <= 1.0))
    spacing = cKDTree(lc.uv_px).query(lc.uv_px, k=2)[0][:, 1]
    assert np.mean(spacing < 0.5) <= 0.01                     # one centre per row/column, not two


@pytest.mark.parametrize("kind", ["steep", "flat", "slant30"])
def test_gaussian_unbiased_on_saturated_flat_tops(kind):
    lc, d, cov = run(kind, amplitude_dn=1000.0)          # 4x over full scale: 4-6 px plateau
    signed = np.median(d)
    assert rms(d) <= 0.05 and signed <= 0.03
    assert cov >= 0.95


def test_gaussian_low_snr_stays_on_the_line():
    lc, d, cov = run("steep", amplitude_dn=30.0, noise_dn=5.0)
    assert rms(d) <= 0.4 and d.max() <= 2.0
    assert cov >= 0.8
    clean, _, _ = run("steep")
    assert np.median(lc.weight) < 0.5 * np.median(clean.weight)  # weight follows SNR


@pytest.mark.parametrize("kind", ["steep", "flat", "corner", "slant30"])
def test_gaussian_rejects_a_parallel_reflection(kind):
    lc, d, cov = run(kind, ghosts=((14.0, 0.5, 0.2, 0.6),))
    assert d.max() <= 0.2, "a point of the reflection survived"
    assert cov >= 0.95


@pytest.mark.parametrize("kind", ["steep", "flat", "slant45"])
def test_gaussian_double_peak_does_not_pull_the_centre(kind):
    lc, d, cov = run(kind, ghosts=((5.0, 0.45, 0.3, 0.7),))    # a second peak 3.3 sigma beside
    assert rms(d) <= 0.04 and np.percentile(d, 99) <= 0.1 and cov >= 0.95


def test_gaussian_speckle():
    lc, d, cov = run("steep", speckle=0.3)
    assert rms(d) <= 0.45 and cov >= 0.8


def test_gaussian_16_bit_frames():
    lc, d, cov = run("corner", amplitude_dn=40000.0, background_dn=2000.0, noise_dn=300.0, dtype=np.uint16)
    assert rms(d) <= 0.03 and cov >= 0.95


def test_12_bit_camera_in_16_bit_frames_clips_at_its_own_full_scale():
    curve = curve_px("steep", SIZE)
    img = np.minimum(stripe_image(curve, SIZE, amplitude_dn=12000.0, background_dn=100.0, noise_dn=20.0,
                                  dtype=np.uint16, seed=4), 4095)            # 3x over the 12-bit clip
    naive = distance_to_polyline_px(extract_line(img).uv_px, curve)   # plateau fitted as if it were light
    lc = extract_line(img, params=VisionParams(saturation=4095.0))
    d = distance_to_polyline_px(lc.uv_px, curve)
    assert rms(d) <= 0.02 and len(d) >= 0.95 * len(naive)
    assert rms(naive) > 2 * rms(d)


def test_background_frame_removes_a_bright_static_structure():
    curve = curve_px("steep", SIZE)
    img = stripe_image(curve, SIZE, seed=1).astype(np.int32)
    bg = np.zeros_like(img)
    bg[100:400, 150:153] = [80, 150, 80]           # a glinting fixture edge, also there with laser off
    bg[:, :] += np.linspace(0, 40, SIZE[0]).astype(np.int32)[None, :]
    frame = np.clip(img + bg, 0, 255).astype(np.uint8)
    background = np.clip(bg + 10, 0, 255).astype(np.uint8)
    lc = extract_line(frame, background=background)
    assert distance_to_polyline_px(lc.uv_px, curve).max() <= 0.2
    without = extract_line(frame)
    assert distance_to_polyline_px(without.uv_px, curve).max() > 5   # the fixture edge is taken for a line


def test_normal_resampling_and_row_profiles_agree_on_a_slanted_line():
    curve = curve_px("slant30", SIZE)
    img = stripe_image(curve, SIZE, seed=2)
    along_normal = extract_line(img, params=VisionParams(resample_above_deg=0.0))
    along_axis = extract_line(img, params=VisionParams(resample_above_deg=90.0))
    for lc in (along_normal, along_axis):
        assert rms(distance_to_polyline_px(lc.uv_px, curve)) <= 0.03


@pytest.mark.parametrize("kind", ["steep", "corner"])
def test_thinning_is_pixel_accurate(kind):
    lc, d, cov = run(kind, method="thinning")
    assert lc.reason == "" and cov >= 0.95
    assert rms(d) <= 0.6 and d.max() <= 1.5
    assert np.all(lc.uv_px == np.round(lc.uv_px))          # skeleton pixels: integer centres


def test_points_are_ordered_along_the_line():
    lc, _, _ = run("steep")
    assert np.all(np.diff(lc.uv_px[:, 1]) >= 0)


@pytest.mark.parametrize("method", ["gaussian", "thinning"])
@pytest.mark.parametrize("frame, word", [
    (np.zeros((600, 800), np.uint8), "dark"),
    (np.full((600, 800), 255, np.uint8), "washed out"),
    (np.full((600, 800), 90, np.uint8), "no contrast"),
])
def test_frames_without_a_line_give_an_empty_line_with_the_reason(method, frame, word):
    lc = extract_line(frame, method)
    assert len(lc) == 0 and lc.weight.shape == (0,) and lc.uv_px.shape == (0, 2)
    assert word in lc.reason


@pytest.mark.parametrize("method", ["gaussian", "thinning"])
def test_noise_only_frame_gives_no_points(method):
    rng = np.random.default_rng(0)
    frame = np.clip(20 + 4 * rng.standard_normal((600, 800)), 0, 255).astype(np.uint8)
    frame[300, 400] = 200                                   # a hot pixel is no line
    lc = extract_line(frame, method)
    assert len(lc) == 0 and lc.reason.startswith("no line")


@pytest.mark.parametrize("bad, msg", [
    (np.zeros((600, 800, 3), np.uint8), "2-D uint8 or uint16"),
    (np.zeros((600, 800), np.float32), "2-D uint8 or uint16"),
    (np.zeros((8, 8), np.uint8), "too small"),
])
def test_not_a_frame_is_a_one_line_error(bad, msg):
    with pytest.raises(VisionError, match=msg) as exc:
        extract_line(bad)
    assert "\n" not in str(exc.value)


def test_wrong_size_and_mismatched_background_are_errors():
    img = np.zeros((600, 800), np.uint8)
    with pytest.raises(VisionError, match="frame is 800x600, camera size is 1280x960"):
        extract_line(img, size_px=(1280, 960))
    with pytest.raises(VisionError, match="background frame"):
        extract_line(img, background=np.zeros((600, 801), np.uint8))
    with pytest.raises(VisionError, match="unknown line method"):
        extract_line(img, "steger")
