"""Small versions of the benchmark's fault campaigns (full ones: bench/bench_head.py)."""
import os

import pytest

from firmware_host.faults import corruption_campaign, power_cut_campaign
from scanner.paths import profiles_dir

FAMILIES = profiles_dir() / "families"
PROFILES = ((FAMILIES / "endmill-2f-d20.toml").read_bytes(), (FAMILIES / "endmill-4f-d12.toml").read_bytes())


def test_every_byte_flipped_once_no_wrong_command(tmp_path):
    c = corruption_campaign(tmp_path / "flash.bin")
    assert c.trials > 600 and c.by_direction["rx"] > 300 and c.by_direction["tx"] > 300
    assert c.recovered == c.trials and c.failed == 0
    assert c.wrong_executed == 0 and c.missing == 0 and c.duplicated == 0


def test_power_cuts_profile_and_firmware(tmp_path, test_key, trusted):
    c = power_cut_campaign(tmp_path, 100, test_key, trusted, PROFILES, seed=11)
    assert c.cuts == 100 and c.kept_previous + c.took_new == 100
    assert c.no_valid_profile == 0 and c.no_valid_firmware == 0 and c.laser_left_on == 0 and c.unexpected == 0
    assert {k.split(":")[0] for k in c.by_phase} == {"profile", "firmware"}


def test_campaign_catches_an_in_place_boot_record(tmp_path, test_key, trusted, monkeypatch):
    # both record copies at one address: activation rewrites the live record in place
    monkeypatch.setattr("firmware_host.flash.store._RECORDS", (0x00000, 0x00000))
    c = power_cut_campaign(tmp_path, 20, test_key, trusted, PROFILES, what=("profile",), activation_share=1.0)
    assert c.no_valid_profile > 0


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="long campaign; set SCANHEAD_SLOW=1")
def test_power_cuts_long(tmp_path, test_key, trusted):
    c = power_cut_campaign(tmp_path, 400, test_key, trusted, PROFILES, seed=5)
    assert c.no_valid_profile == 0 and c.no_valid_firmware == 0 and c.laser_left_on == 0
