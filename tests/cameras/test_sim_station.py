"""The simulated station takes cam0's frames through GenICam: the twin renders when the emulated head
fires, Aravis' fake GigE Vision camera sends them over GVSP on loopback, the controller's GenicamCamera
takes them. The NC twin drives it over Modbus TCP, as in tests/controller."""
import asyncio
import socket
from pathlib import Path

import pytest

from firmware_host.cameras import GenicamCamera, TwinCamera
from machine_interface.nc.sim_nc import SimulatedNc
from scanner.controller.service import running_service
from scanner.controller.sim_machine import SimulatedMachine
from scanner.controller.station_config import load_station
from scanner.paths import profiles_dir



def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def station(tmp_path: Path, request):
    family = (profiles_dir() / "families" / "demo-4f-d12.toml").read_text()
    (tmp_path / "short.toml").write_text(family.replace("step_deg = 2.0", "step_deg = 10.0"))
    cfg = load_station(profiles_dir() / "stations" / "sim.toml")
    cfg.raw["scan"]["data_dir"] = str(tmp_path / "data")
    cfg.raw["families"] = {"1": str(tmp_path / "short.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = f"cam-{request.node.name}"
    return cfg


def test_camera_vanishing_mid_scan_is_a_camera_fault_with_laser_off_and_axis_stopped(station):
    # Far shorter than any rendering: the GigE twin's frames come after it, as they did on a loaded PC (load
    # 21 on 2 cores), where a 5 s timeout lost cam0's frames that the in-process twin waited for. The twin's
    # rendering allowance covers them now, as it does the in-process twin's.
    station.raw["scan"]["frame_timeout_s"] = 0.01

    async def run():
        with SimulatedMachine(station, render_workers=1) as world:
            async with running_service(station, world, nc_port=free_port()) as service:
                cams = service.station.cameras
                assert isinstance(cams["cam0"], GenicamCamera) and isinstance(cams["cam1"], TwinCamera)
                feed = world.gige_feeds["cam0"]
                async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                    await nc.command("start", profile_number=1)
                    await nc.wait_state("scanning", timeout_s=30)
                    while feed.camera.served < 3:  # the background and two steps came over GVSP
                        await asyncio.sleep(0.02)
                    await asyncio.to_thread(feed.close)  # the camera is gone: no GVCP, no GVSP
                    st = await nc.wait_state("fault", "analysing", "done", timeout_s=120)
                    assert st.state == "fault", service.controller.error_message
                    assert st.error_code == service.map.code("fault", "camera")
                    assert "camera cam0 (127.0.0.1) stopped answering" in service.controller.error_message
                    assert not world.head.laser_on
                    angle = world.drive.true_position_deg
                    await asyncio.sleep(0.3)
                    assert abs(world.drive.true_position_deg - angle) < 1e-3, "axis still moving"
                    stats = cams["cam0"].stats()
                    assert stats["frames"] >= 3 and stats["timeouts"] == 0, stats
    asyncio.run(run())


def test_without_aravis_the_sim_falls_back_to_the_in_process_twin_saying_why(station, monkeypatch, caplog):
    from firmware_host.cameras import genicam_camera

    def missing():
        raise genicam_camera.AravisUnavailable("the Aravis 0.8 typelib is not installed")

    monkeypatch.setattr(genicam_camera, "aravis", missing)
    monkeypatch.setattr("firmware_host.cameras.gige_twin.aravis", missing)
    with SimulatedMachine(station, render_workers=1) as world:
        cam = world.camera("cam0", 0, station.genicam_settings("cam0"))
        assert isinstance(cam, TwinCamera) and not world.gige_feeds
    assert "camera cam0: GenICam twin transport unavailable (the Aravis 0.8 typelib is not installed)" in caplog.text
