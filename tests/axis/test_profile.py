"""Drive profiles are validated data: the shipped ones load, bad ones fail with one clear line."""
from __future__ import annotations

import pytest

from machine_interface.axis import default_profile_path, load_drive_profile
from scanner.toml_schema import SchemaError

from .conftest import FAST_PROFILE


def test_shipped_profile_loads_with_units_converted():
    p = load_drive_profile(default_profile_path())
    assert p.node_id == 5 and p.eds_path.is_file()
    assert p.counts_per_deg == pytest.approx(1048576 / 360)
    assert p.to_counts(360.0) == 1048576
    assert p.to_deg(p.to_counts(12.345)) == pytest.approx(12.345, abs=1 / p.counts_per_deg)
    assert p.velocity_deg_s == 360.0 and p.acceleration_deg_s2 == 3600.0


def test_test_profile_loads():
    assert load_drive_profile(FAST_PROFILE).heartbeat_timeout_ms == 150


def _write(tmp_path, old, new):
    text = FAST_PROFILE.read_text().replace("../../profiles/drives/", str(default_profile_path().parent) + "/")
    assert old in text
    path = tmp_path / "drive.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize("old, new, message", [
    ("velocity_deg_s = 360.0", "velocity_deg_s = -1.0", "motion.velocity_deg_s: must be > 0, got -1.0"),
    ("method = 34", "method = 1", "homing.method: must be one of [33, 34, 35, 37], got 1"),
    ("node_id = 5", "node_id = 200", "drive.node_id: must be <= 127, got 200"),
    ("heartbeat_timeout_ms = 150", "heartbeat_timeout_ms = 20", "supervision.heartbeat_timeout_ms: must be >"),
    ("cia402_rotary.eds", "missing.eds", "drive.eds: file not found"),
    ("master_heartbeat_timeout_ms = 150", "master_heartbeat_timeout_ms = 20",
     "supervision.master_heartbeat_timeout_ms: must be >"),
    ("master_node_id = 127", "master_node_id = 5", "supervision.master_node_id: must differ"),
    ("settle_timeout_s = 0.25", "settle_timeout_s = 0.25\nsettle_timout_s = 0.3",
     "motion.settle_timout_s: unknown key"),
    ("velocity_deg_s = 1440.0", "velocity_deg_s = 1e9", "homing.velocity_deg_s: too large for a 32-bit"),
    ("sdo_timeout_s = 0.3", 'sdo_timeout_s = 0.3\nstatus_transmission = "rtr"',
     "supervision.status_transmission: must be one of"),
    ("sdo_timeout_s = 0.3", "sdo_timeout_s = 0.3\nsdo_retries = -1", "supervision.sdo_retries: must be >= 0"),
    ("sdo_timeout_s = 0.3", "sdo_timeout_s = 60.0", "supervision.sdo_timeout_s: must be <= 10"),
    ("in_position_window_deg = 0.005", "in_position_window_deg = 2.0",
     "motion.in_position_window_deg: must be smaller than following_error_window_deg"),
])
def test_bad_profiles_are_refused_with_one_line(tmp_path, old, new, message):
    path = _write(tmp_path, old, new)
    with pytest.raises(SchemaError) as info:
        load_drive_profile(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(str(path))
    assert message in text
