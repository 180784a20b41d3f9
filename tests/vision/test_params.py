"""Vision parameters are data: validated with one-line messages."""
import pytest

from scanner.toml_schema import SchemaError
from scanner.vision import VisionParams, load_vision_params, vision_params


def test_defaults_and_overrides():
    assert vision_params() == VisionParams()
    p = vision_params({"method": "thinning", "sigma_px_range": [0.5, 4], "workers": 1})
    assert p.method == "thinning" and p.sigma_px_range == (0.5, 4.0) and p.workers == 1


@pytest.mark.parametrize("table, msg", [
    ({"method": "steger"}, "method: must be one of"),
    ({"min_snr": -1}, "min_snr: must be > 0"),
    ({"sigma_px_range": [3.0, 1.0]}, "sigma_px_range: must be [low, high] with low < high"),
    ({"median_px": 4}, "median_px: must be one of"),
    ({"fuse_tol": 0.1}, "fuse_tol: unknown key"),
])
def test_bad_values_are_refused_in_one_line(table, msg):
    with pytest.raises(SchemaError, match=msg.replace("[", r"\[").replace("]", r"\]")) as exc:
        vision_params(table, "profile.toml")
    assert str(exc.value).startswith("profile.toml: ") and "\n" not in str(exc.value)


def test_vision_table_of_a_profile_file(tmp_path):
    path = tmp_path / "scan.toml"
    path.write_text('[other]\nx = 1\n\n[vision]\nmethod = "thinning"\nfuse_tol_mm = 0.05\n')
    p = load_vision_params(path)
    assert p.method == "thinning" and p.fuse_tol_mm == 0.05
    path.write_text("[vision]\nworkers = 0\n")
    with pytest.raises(SchemaError, match="scan.toml: vision.workers: must be >= 1|workers: must be >= 1"):
        load_vision_params(path)


def test_a_band_inside_its_own_guard_is_refused():
    """A band no wider than its guard would send every frame to the whole-frame search."""
    assert vision_params({"band_px": 0}).band_px == 0
    assert vision_params({"band_px": 49}).band_px == 49
    with pytest.raises(SchemaError, match=r"band_px.*conflict_px \+ half_window_px \+ 8 = 48"):
        vision_params({"band_px": 48})
