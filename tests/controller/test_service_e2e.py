"""The service end to end through the real stacks: NC twin over Modbus TCP on
loopback, CanopenAxis on a python-can virtual bus against the simulated drive,
HeadLink on a pseudo-terminal against the emulated head, twin cameras.

These tests stop, abort or fault scans while they run; the full scan with its
analysis is in test_scan_e2e.py.
"""
import asyncio
import json
import socket
import threading
from pathlib import Path

import pytest

from machine_interface.nc.sim_nc import SimulatedNc
from scanner.controller.service import running_service
from scanner.controller.sim_machine import SimulatedMachine
from scanner.controller.station_config import load_station
from scanner.paths import profiles_dir

FAMILY = """
[family]
name = "e2e"
[scan]
step_deg = {step}
sweep_deg = {sweep}
exposure_us = 1000
laser_power_pct = 50.0
[sections]
z_mm = [45.0]
[vision]
method = "gaussian"
min_contrast = 0.03
min_snr = 5.0

[strategy]
default = "min_removal"
[nominal]
flutes = 4
diameter_mm = 12.0
rake_deg = 8.0
clearance_deg = 8.0
wedge_deg = 74.0
helix_deg = 30.0
[tolerance]
diameter_mm = 0.05
angle_deg = 1.0
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def station(tmp_path: Path, request):
    (tmp_path / "slow.toml").write_text(FAMILY.format(step=10.0, sweep=360.0))
    cfg = load_station(profiles_dir() / "stations" / "sim.toml")
    cfg.raw["scan"]["data_dir"] = str(tmp_path / "data")
    cfg.raw["families"] = {"1": str(tmp_path / "slow.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = f"e2e-{request.node.name}"
    return cfg


async def _run(cfg, scenario):
    with SimulatedMachine(cfg, render_workers=1) as world:
        async with running_service(cfg, world, nc_port=free_port()) as service:
            async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                return await scenario(world, service, nc)


def test_abort_from_the_nc_mid_scan_stops_everything(station):
    async def scenario(world, service, nc):
        await nc.command("start", profile_number=1)
        await nc.wait_state("scanning", timeout_s=20)
        await asyncio.sleep(0.5)
        await nc.command("abort")
        st = await nc.wait_state("aborted", timeout_s=10)
        assert st.error_code == 0
        assert not world.head.laser_on
        angle = world.drive.true_position_deg
        await asyncio.sleep(0.5)
        assert abs(world.drive.true_position_deg - angle) < 1e-3, "axis still moving after abort"
        assert (await nc.result()) is None  # no result is published for an aborted scan
        await nc.command("reset")
        assert (await nc.wait_state("idle", timeout_s=5)).state == "idle"
    asyncio.run(_run(station, scenario))


def test_start_while_scanning_is_refused_and_the_scan_goes_on(station):
    async def scenario(world, service, nc):
        await nc.command("start", profile_number=1)
        await nc.wait_state("scanning", timeout_s=20)
        await nc.command("start", profile_number=1)
        st = await nc.status()
        assert st.command_error == "not_allowed_in_state" and st.state == "scanning"
        await nc.command("abort")
        await nc.wait_state("aborted", timeout_s=10)
    asyncio.run(_run(station, scenario))


def test_unknown_profile_number_is_refused(station):
    async def scenario(world, service, nc):
        await nc.command("start", profile_number=77)
        st = await nc.status()
        assert st.command_error == "unknown_profile" and st.state == "idle"
    asyncio.run(_run(station, scenario))


def test_drive_fault_mid_scan_is_a_fault_with_the_axis_code(station):
    async def scenario(world, service, nc):
        await nc.command("start", profile_number=1)
        await nc.wait_state("scanning", timeout_s=20)
        world.drive.inject("fault_mid_move", code=0x2310)
        # the fault fires during the next move, which waits for this step's frames (rendered: slow on a
        # loaded PC): what counts is how the scan ends, not how soon -- the long timeout only stops a hang
        st = await nc.wait_state("fault", "analysing", "publishing", "done", "aborted", timeout_s=180)
        assert st.state == "fault", st
        assert st.error_code == service.map.code("fault", "axis")
        assert "0x2310" in service.controller.error_message.lower() or "2310" in service.controller.error_message
        assert not world.head.laser_on
        assert not world.drive.power_on
    asyncio.run(_run(station, scenario))


def test_interlock_opening_mid_scan_is_a_fault_and_the_laser_stays_off(station):
    async def scenario(world, service, nc):
        await nc.command("start", profile_number=1)
        await nc.wait_state("scanning", timeout_s=20)
        world.head.interlock_open = True
        st = await nc.wait_state("fault", timeout_s=20)
        assert st.error_code == service.map.code("fault", "interlock"), service.controller.error_message
        assert not world.head.laser_on
        angle = world.drive.true_position_deg
        await asyncio.sleep(0.3)
        assert abs(world.drive.true_position_deg - angle) < 1e-3
    asyncio.run(_run(station, scenario))


def test_a_scan_the_family_rules_out_is_a_fault_and_reaches_no_nc(station, tmp_path):
    # the twin's tool has 4 flutes; this family says 3: the trust gate refuses the result
    (tmp_path / "three.toml").write_text(FAMILY.format(step=10.0, sweep=360.0).replace("flutes = 4", "flutes = 3"))
    station.raw["families"]["2"] = str(tmp_path / "three.toml")

    async def scenario(world, service, nc):
        await nc.command("start", profile_number=2)
        st = await nc.wait_state("fault", timeout_s=300)
        assert st.error_code == service.map.code("fault", "untrusted"), service.controller.error_message
        assert "4 flutes measured" in service.controller.error_message
        assert (await nc.result()) is None          # nothing was published
        assert not world.head.laser_on
    asyncio.run(_run(station, scenario))
    data = Path(station.raw["scan"]["data_dir"])
    (refusal,) = (data / "results").glob("*.refused.json")
    doc = json.loads(refusal.read_text())
    assert doc["format"] == "scanhead-refusal/1" and any("4 flutes measured" in r for r in doc["reasons"])
    assert (Path(doc["scan"]) / "scan.json").exists()  # the recording is kept for the service engineer
    assert not [p for p in (data / "results").glob("*.json") if not p.name.endswith(".refused.json")]


def test_the_state_has_moved_on_when_the_nc_write_is_answered(station):
    # docs/nc_link.md, MEASURE: after the write of start the NC waits for done/fault/aborted; the state
    # must already be the new scan's then, or the previous scan's done ends the wait at once
    async def scenario(world, service, nc):
        before = await nc.status()
        await nc.command("start", profile_number=1)
        st = await nc.status()                      # the very next read on the same connection
        assert st.command_error == "ok"
        assert st.state == "homing" and st.scan_seq == before.scan_seq + 1
        assert (await nc.result()) is None          # nothing valid while the new scan runs
        world.drive.inject("fault_now", code=0x2310)
        await nc.wait_state("fault", timeout_s=30)
        await nc.command("reset")
        assert (await nc.status()).state == "idle"  # reset, too, has taken effect when answered
    asyncio.run(_run(station, scenario))


def test_drive_fault_while_the_station_waits_for_frames_is_reported_at_once(station):
    # The axis latches a drive fault on its CAN thread whenever it comes. Outside an axis call
    # (exposing, waiting for frames, recording) the station must see it then, not at its next move:
    # here the frames of the faulted step never come, so before, the NC saw "scanning" for ever.
    async def scenario(world, service, nc):
        frames_come = threading.Event()
        frames_come.set()
        for cam in service.station.cameras.values():
            cam.grab = lambda timeout_s, grab=cam.grab: (frames_come.wait(60), grab(timeout_s))[1]
        fires = []

        def on_fire(event):
            fires.append(event)
            if len(fires) == 3:            # background, step 0, step 1: the drive faults in this exposure
                frames_come.clear()
                world.drive.inject("fault_now", code=0x2310)

        world.head.add_trigger_listener(on_fire)
        try:
            await nc.command("start", profile_number=1)
            st = await nc.wait_state("fault", timeout_s=20)
            assert st.error_code == service.map.code("fault", "axis")
            assert "2310" in service.controller.error_message
            assert not world.head.laser_on and not world.drive.power_on
            assert len(fires) == 3 and len(world.drive.moves) == 2   # nothing moved or fired after the fault
        finally:
            frames_come.set()
    asyncio.run(_run(station, scenario))
