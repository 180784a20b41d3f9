"""A disk that fills during a scan (SCANHEAD_SLOW=1; root: the data folder is a small tmpfs the test mounts).

The guard lets the scan start (the disk had room), then another writer takes the space: the scan ends in
fault with the NC's ``disk`` code, and the earlier result and recording are byte for byte what they were."""
from __future__ import annotations

import asyncio
import os
import shutil
import subprocess

import pytest

from tests.controller.test_service_e2e import FAMILY

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="renders a scan: set SCANHEAD_SLOW=1")


@pytest.fixture
def small_disk(tmp_path):
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96m", "tmpfs", str(disk)]).returncode != 0:
        pytest.skip("tmpfs cannot be mounted here")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def test_a_disk_full_mid_scan_faults_and_loses_no_earlier_data(tmp_path, small_disk):
    from machine_interface.nc.sim_nc import SimulatedNc
    from scanner.controller.service import running_service
    from scanner.controller.sim_machine import SimulatedMachine
    from scanner.controller.station_config import load_station
    from scanner.web.background import free_port

    (tmp_path / "fam.toml").write_text(FAMILY.format(step=10.0, sweep=80.0))
    cfg = load_station("sim")
    data = small_disk / "data"
    cfg.raw["scan"]["data_dir"] = str(data)
    cfg.raw["families"] = {"1": str(tmp_path / "fam.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = "disk-full"
    cfg.raw["retention"]["reserve_gb"] = 0.0
    cfg.raw["history"]["url"] = f"sqlite:///{tmp_path / 'history.sqlite'}"  # the history is on another disk
    earlier = {data / "results" / "earlier.json": b'{"format": "regrind-result/1"}',
               data / "scans" / "earlier" / "scan.json": b"{}", data / "scans" / "earlier" / "cam0" / "00000.png": b"x" * 4096}
    for path, content in earlier.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)

    async def run():
        with SimulatedMachine(cfg, render_workers=1) as world:
            async with running_service(cfg, world, nc_port=free_port()) as service:
                async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                    await nc.command("start", profile_number=1)
                    await nc.wait_state("scanning", timeout_s=60)
                    # another writer takes all but a few kB
                    free = shutil.disk_usage(small_disk).free
                    with open(small_disk / "filler", "wb") as f:
                        try:
                            f.write(b"\0" * (free - 8192))
                        except OSError:
                            pass
                    st = await nc.wait_state("fault", "done", timeout_s=300)
                    return st, service.controller.error_message

    st, message = asyncio.run(run())
    assert st.state == "fault" and st.error_code == 11 and "the data disk is full" in message, message
    for path, content in earlier.items():
        assert path.read_bytes() == content, path
    assert not list((data / "results").glob("*-1.json")), "no result from the broken scan"
