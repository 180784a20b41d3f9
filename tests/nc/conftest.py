"""Fixtures for the NC link tests: loopback ports, a pty pair, a sample result, mbpoll."""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import random
import shutil
import socket

import pytest
from pymodbus.client import AsyncModbusTcpClient

from machine_interface.nc import NcServer, load_nc_config, load_register_map
from tests.nc.serving import linked_ptys

SAMPLE_RESULT = {
    "format": "regrind-result/1",
    "tool": {"flutes": 3, "diameter_mm": 19.29, "runout_mm": 0.012, "helix_deg": 30.1},
    "teeth": [
        {"index": 0, "edge_angle_deg": 12.4, "edge_distance_mm": 9.650, "rake_deg": 6.1,
         "clearance_deg": 8.2, "wedge_deg": 75.7, "helix_deg": 30.2},
        {"index": 1, "edge_angle_deg": 132.5, "edge_distance_mm": 9.641, "rake_deg": None,
         "clearance_deg": 8.0, "wedge_deg": None, "helix_deg": 30.0},
        {"index": 2, "edge_angle_deg": 252.3, "edge_distance_mm": 9.638, "rake_deg": 5.9,
         "clearance_deg": 8.4, "wedge_deg": 75.7, "helix_deg": 30.1},
    ],
    "sections": [],
    "stock_removal": {
        "reference": "family 12 nominal",
        "strategies": {
            "keep_length": {"new_diameter_mm": 19.10, "equalised_diameter_mm": 18.95, "teeth": [
                {"index": i, "rake_depth_mm": 0.01 * i, "clearance_depth_mm": 0.08, "area_mm2": 0.1}
                for i in range(3)]},
            "min_removal": {"new_diameter_mm": 19.20, "equalised_diameter_mm": 19.0, "teeth": [
                {"index": i, "rake_depth_mm": 0.05, "clearance_depth_mm": 0.04 + 0.001 * i, "area_mm2": 0.07}
                for i in range(3)]},
        },
    },
    "warnings": ["tooth 1: rake face not found in section 0"],
}


def _free_port() -> int:
    """A free TCP port >= 15020 on loopback (chosen at run time)."""
    for _ in range(200):
        port = random.randint(15020, 40000)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free loopback port")


@pytest.fixture
def free_port():
    return _free_port


@pytest.fixture
def register_map():
    return load_register_map()


@pytest.fixture
def sample_result():
    return copy.deepcopy(SAMPLE_RESULT)


@pytest.fixture
def nc_config():
    """Server config on loopback, a free port, fast alive counter."""
    return dataclasses.replace(load_nc_config(), host="127.0.0.1", port=_free_port(), alive_period_s=0.05)


@pytest.fixture
def tcp_link(nc_config, register_map):
    """``async with tcp_link(on_command) as (server, client)``: NcServer + pymodbus client on loopback."""

    @contextlib.asynccontextmanager
    async def link(on_command=lambda cmd: None, config=nc_config):
        server = NcServer(config, register_map, on_command)
        await server.start()
        client = AsyncModbusTcpClient("127.0.0.1", port=config.port, timeout=2, retries=0)
        try:
            assert await client.connect()
            yield server, client
        finally:
            client.close()
            await server.stop()

    return link


@pytest.fixture
def pty_pair():
    """Two device paths joined like a null-modem cable (two ptys, bytes copied between masters)."""
    with linked_ptys() as pair:
        yield pair


@pytest.fixture
def mbpoll():
    path = shutil.which("mbpoll")
    if path is None:
        pytest.skip("Debian's mbpoll is not installed (apt-get install mbpoll; .ci/run installs it)")
    return path
