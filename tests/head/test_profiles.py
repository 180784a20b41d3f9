"""Profile schemas, signatures and the shipped profiles."""
from pathlib import Path

import pytest

from firmware_host.profiles.schemas import kind_of_path, load_family, load_head_calibration, parse_profile
from firmware_host.profiles.signing import (
    SignatureError, load_public_keys, sign_profile, split_signed, verify_profile,
)
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

FAMILY = profiles_dir() / "families" / "endmill-2f-d20.toml"
HEAD = profiles_dir() / "heads" / "EMU-0001.toml"


@pytest.mark.parametrize("path", sorted((profiles_dir() / "families").glob("*.toml"))
                         + sorted((profiles_dir() / "heads").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_profiles_are_valid_and_signed(path, trusted):
    parse_profile(kind_of_path(path), path.read_bytes(), str(path))
    verify_profile(path.read_bytes(), trusted)


def test_family_keys_for_the_nominal_reference():
    cfg = load_family(FAMILY)
    assert cfg["nominal"] == {"flutes": 2, "diameter_mm": 19.29, "rake_deg": -5.1, "clearance_deg": 45.7,
                              "wedge_deg": 49.4, "helix_deg": 20.0}
    assert cfg["tolerance"] == {"diameter_mm": 0.05, "angle_deg": 1.0}
    assert cfg["sections"]["z_mm"] == [10.0, 20.0, 30.0]
    assert cfg["vision"]["method"] == "gaussian" and cfg["strategy"]["default"] == "min_removal"


def test_head_calibration_in_scan_contract_terms():
    cfg = load_head_calibration(HEAD)
    assert cfg["laser"]["plane"] == [0.0, 1.0, 0.0, 0.0]
    assert set(cfg["cameras"]) == {"cam0", "cam1"}
    cam = cfg["cameras"]["cam0"]
    assert set(cam) == {"size", "K", "dist", "R", "t"} and cam["size"] == [2560, 1920]


def _edit(src: Path, old: str, new: str) -> bytes:
    text = split_signed(src.read_bytes())[0].decode()
    assert old in text
    return text.replace(old, new).encode()


@pytest.mark.parametrize("kind, src, old, new, message", [
    ("family", FAMILY, "flutes = 2", "flutes = 2.5", "nominal.flutes: must be an integer"),
    ("family", FAMILY, 'method = "gaussian"', 'method = "magic"', "vision.method: must be one of"),
    ("family", FAMILY, "step_deg = 1.0", "step_deg = -1.0", "scan.step_deg: must be > 0"),
    ("family", FAMILY, "wedge_deg = 49.4", "wedge_deg = 59.4", "rake + clearance + wedge must be 90"),
    ("family", FAMILY, "z_mm = [10.0, 20.0, 30.0]", "z_mm = []", "sections.z_mm: needs at least one"),
    ("family", FAMILY, "[tolerance]", "[tolerances]", "tolerance: missing"),
    ("family", FAMILY, "min_snr = 5.0", "min_snr_db = 5.0", "vision.min_snr_db: unknown key"),
    ("head", HEAD, "plane = [0.0, 1.0, 0.0, 0.0]", "plane = [0.0, 2.0, 0.0, 0.0]", "laser.plane: normal"),
    ("head", HEAD, "plane = [0.0, 1.0, 0.0, 0.0]", "plane = [0.0, 1.0, 0.0]", "laser.plane: must have 4"),
    ("head", HEAD, "dist = [0.0, 0.0, 0.0, 0.0, 0.0]", "dist = [0.0]", "cameras.cam0.dist: must have 5"),
    ("head", HEAD, "[[-0.707106781, 0.707106781", "[[0.707106781, 0.707106781", "cameras.cam0.R: must be a rotation"),
    ("head", HEAD, "K = [[8000.0, 0.0, 1279.5], [0.0, 8000.0, 959.5], [0.0, 0.0, 1.0]]",
     "K = [[8000.0, 0.0, 1279.5], [0.0, 8000.0, 959.5], [0.0, 0.0, 2.0]]", "cameras.cam0.K: must be"),
])
def test_schema_errors_name_file_key_and_problem(kind, src, old, new, message):
    with pytest.raises(SchemaError) as err:
        parse_profile(kind, _edit(src, old, new), "some/file.toml")
    text = str(err.value)
    assert text.startswith("some/file.toml: ") and message in text and "\n" not in text


def test_not_toml_is_one_line():
    with pytest.raises(SchemaError, match=r"^x.toml: <top>: not valid TOML"):
        parse_profile("family", b"[scan\nstep_deg = 1", "x.toml")


def test_mirrored_camera_is_refused():
    text = _edit(HEAD, "R = [[-0.707106781, 0.707106781, 0.000000000], [0.000000000, 0.000000000, -1.000000000]",
                 "R = [[0.707106781, -0.707106781, 0.000000000], [0.000000000, 0.000000000, -1.000000000]")
    with pytest.raises(SchemaError, match="reflection"):
        parse_profile("head", text, "h.toml")


def test_signature_round_trip_and_failures(test_key, trusted, tmp_path):
    body = split_signed(FAMILY.read_bytes())[0]
    signed = sign_profile(body, test_key)
    assert verify_profile(signed, trusted) == body
    assert sign_profile(signed, test_key) == signed  # re-signing replaces the line
    with pytest.raises(SignatureError, match="not signed"):
        verify_profile(body, trusted)
    with pytest.raises(SignatureError, match="does not match"):
        verify_profile(signed.replace(b"flutes = 2", b"flutes = 4"), trusted)
    with pytest.raises(SignatureError, match="unknown key"):
        verify_profile(signed, load_public_keys(tmp_path))  # a folder without our key
    sig_line = signed[len(body):]
    with pytest.raises(SignatureError):
        verify_profile(body + sig_line.replace(b"sig=", b"sig=A"), trusted)


def test_kind_from_folder(tmp_path):
    assert kind_of_path(FAMILY) == "family" and kind_of_path(HEAD) == "head"
    with pytest.raises(SchemaError, match="cannot tell the profile kind"):
        kind_of_path(tmp_path / "x.toml")


def test_drive_profile_is_checked_by_the_axis_loader(tmp_path, test_key, trusted):
    drives = tmp_path / "drives"
    drives.mkdir()
    src = profiles_dir() / "drives" / "rotary_axis.toml"
    for f in (src, profiles_dir() / "drives" / "cia402_rotary.eds"):
        (drives / f.name).write_bytes(f.read_bytes())
    path = drives / src.name
    path.write_bytes(sign_profile(path.read_bytes(), test_key))
    parse_profile(kind_of_path(path), path.read_bytes(), str(path))
    verify_profile(path.read_bytes(), trusted)
    (drives / "cia402_rotary.eds").unlink()  # the axis loader resolves the EDS beside the file
    with pytest.raises(SchemaError, match="drive.eds: file not found"):
        parse_profile("drive", path.read_bytes(), str(path))
    assert parse_profile("drive", b"[drive]\nnode_id = 3\n", "pulled") == {"drive": {"node_id": 3}}
