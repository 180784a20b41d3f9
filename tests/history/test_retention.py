"""Disk: recordings deleted by age and by size (results never), and a scan refused before anything moves
when the disk cannot hold its recording (the NC sees fault code 11, ``disk``)."""
from __future__ import annotations

import asyncio
import os
import shutil
import time

import pytest

from scanner.history.retention import DiskTooFull, RetentionPolicy, apply_retention, check_free_space

DAY_S = 86400.0


def recording(data, name: str, age_days: float, mb: float, now_s: float):
    folder = data / "scans" / name
    (folder / "cam0").mkdir(parents=True)
    (folder / "cam0" / "00000.png").write_bytes(b"\0" * int(mb * 1e6))
    (folder / "scan.json").write_text("{}")
    t = now_s - age_days * DAY_S
    os.utime(folder, (t, t))
    result = data / "results" / f"{name}.json"
    result.parent.mkdir(parents=True, exist_ok=True)
    result.write_text("{}")
    return folder


def test_recordings_older_than_the_limit_go_results_stay(tmp_path):
    now = time.time()
    old = recording(tmp_path, "old", 40, 1, now)
    new = recording(tmp_path, "new", 2, 1, now)
    assert apply_retention(tmp_path, RetentionPolicy(recordings_days=30), now) == [old]
    assert not old.exists() and new.exists()
    assert (tmp_path / "results" / "old.json").exists()


def test_the_oldest_go_while_all_recordings_exceed_the_size_and_never_the_newest(tmp_path):
    now = time.time()
    a, b, c = (recording(tmp_path, n, age, 2, now) for n, age in (("a", 3), ("b", 2), ("c", 1)))
    assert apply_retention(tmp_path, RetentionPolicy(recordings_max_gb=0.005), now) == [a]  # 6 MB -> 4 MB
    assert [p.exists() for p in (a, b, c)] == [False, True, True]
    assert apply_retention(tmp_path, RetentionPolicy(recordings_max_gb=0.000001), now) == [b]
    assert c.exists(), "the newest recording is the scan just made"


def test_no_limit_keeps_everything(tmp_path):
    now = time.time()
    recording(tmp_path, "a", 400, 1, now)
    assert apply_retention(tmp_path, RetentionPolicy(), now) == []
    assert apply_retention(tmp_path / "nothing-yet", RetentionPolicy(recordings_days=1), now) == []


def test_free_space_check_counts_the_recording_and_the_reserve(tmp_path):
    free = shutil.disk_usage(tmp_path).free
    assert check_free_space(tmp_path / "not" / "made", 1000, RetentionPolicy(reserve_gb=0)) > 0
    with pytest.raises(DiskTooFull, match="GB free"):
        check_free_space(tmp_path, free + 10**9, RetentionPolicy(reserve_gb=0))
    with pytest.raises(DiskTooFull):
        check_free_space(tmp_path, 0, RetentionPolicy(reserve_gb=(free + 10**9) / 1e9))


def test_a_scan_the_disk_cannot_hold_faults_with_the_disk_code_before_the_axis_moves(tmp_path, request):
    from machine_interface.nc.sim_nc import SimulatedNc
    from scanner.controller.service import running_service
    from scanner.controller.sim_machine import SimulatedMachine
    from scanner.controller.station_config import load_station
    from scanner.history import History
    from scanner.web.background import free_port

    cfg = load_station("sim")
    cfg.raw["scan"]["data_dir"] = str(tmp_path / "data")
    cfg.raw["axis"]["channel"] = f"disk-{request.node.name}"
    earlier = recording(tmp_path / "data", "earlier", 1, 1, time.time())
    cfg.raw["retention"]["reserve_gb"] = (shutil.disk_usage(tmp_path).free + 10**10) / 1e9  # more than there is

    async def run():
        with SimulatedMachine(cfg, render_workers=1) as world:
            async with running_service(cfg, world, nc_port=free_port()) as service:
                async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                    before_deg = world.drive.true_position_deg
                    await nc.command("start", profile_number=1)
                    st = await nc.wait_state("fault", "done", timeout_s=20)
                    assert st.state == "fault" and st.error_code == service.map.enums["fault"]["disk"] == 11
                    assert world.drive.true_position_deg == before_deg, "the axis moved"
                    assert "disk" in service.controller.error_message
                    await nc.command("reset")
                    await nc.wait_state("idle", timeout_s=5)

    asyncio.run(run())
    assert earlier.exists() and (tmp_path / "data" / "results" / "earlier.json").exists()
    h = History(cfg.history_url)
    (row,), _ = h.search()
    h.close()
    assert row.outcome == "fault" and row.fault_code == 11 and row.recording is None
