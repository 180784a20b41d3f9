"""A complete scan end to end through the real stacks, as the grinder runs it.

The NC twin (pymodbus client on loopback) presses start; the controller homes
and steps the simulated CiA 402 drive over a python-can virtual bus, fires the
emulated head over a pseudo-terminal, takes the twin cameras' frames, records
the scan, analyses it and publishes the result; the NC reads it with the
handshake and acknowledges it. The twin's ground truth is used only here, to
judge the numbers.
"""
import asyncio
import json
import math
import socket
from pathlib import Path

from machine_interface.nc.sim_nc import SimulatedNc
from scanner.controller.service import running_service
from scanner.controller.sim_machine import SimulatedMachine
from scanner.controller.station_config import load_station
from scanner.paths import profiles_dir
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool, truth


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_complete_scan_from_start_to_acknowledged_result(tmp_path: Path):
    family = (profiles_dir() / "families" / "demo-4f-d12.toml").read_text()
    family = family.replace("step_deg = 2.0", "step_deg = 4.0")
    (tmp_path / "family.toml").write_text(family)
    cfg = load_station(profiles_dir() / "stations" / "sim.toml")
    cfg.raw["scan"]["data_dir"] = str(tmp_path / "data")
    cfg.raw["families"] = {"5": str(tmp_path / "family.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = "e2e-full-scan"

    async def run():
        with SimulatedMachine(cfg) as world:
            async with running_service(cfg, world, nc_port=free_port()) as service:
                async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                    states = []
                    await nc.command("start", profile_number=5)
                    st = await nc.wait_state("done", "fault", timeout_s=600,
                                             on_status=lambda s: states.append(s.state))
                    assert st.state == "done", service.controller.error_message
                    read = await nc.result()
                    await nc.command("ack", ack_seq=read.seq)
                    assert (await nc.wait_state("idle", timeout_s=10)).state == "idle"
                    assert not world.head.laser_on
                    return states, read, service.station.last_record

    states, read, record = asyncio.run(run())
    for s in ("homing", "scanning", "analysing", "done"):
        assert s in states

    # the recorded scan is a complete contract scan with its background frames
    scan = open_scan(record.folder)
    assert len(scan.steps) == 90 and set(scan.background) == {"cam0", "cam1"}
    assert all(set(st.frames) == {"cam0", "cam1"} for st in scan.steps)
    # recorded as crops around the lines' seeds (whole where a frame had none), the backgrounds whole
    cropped = sum(len(st.origins) for st in scan.steps)
    assert cropped >= 2 * len(scan.steps) - 10

    # what the NC read is what the result file says (float32 registers)
    result = json.loads(next((tmp_path / "data" / "results").glob("*.json")).read_text())
    v = read.values
    assert v["result.flutes"] == result["tool"]["flutes"] == 4
    assert math.isclose(v["tool.diameter_mm"], result["tool"]["diameter_mm"], rel_tol=1e-6)
    for t in result["teeth"]:
        assert math.isclose(v[f"tooth{t['index']}.rake_deg"], t["rake_deg"], rel_tol=1e-6, abs_tol=1e-6)
    assert result["stock_removal"] is not None  # the family's nominal geometry is the reference

    # the live analysis (lines extracted while the axis moved) is the offline one of the recording
    from scanner.analysis import analyse_scan
    offline = analyse_scan(record.folder, sections=[s["z_mm"] for s in result["sections"]],
                           reference=tmp_path / "family.toml", vision_params=record.vision)
    assert offline["tool"] == result["tool"] and offline["teeth"] == result["teeth"]
    assert offline["stock_removal"]["strategies"] == result["stock_removal"]["strategies"]

    # and it measures the tool: the twin's ground truth at the family's heights
    true = truth(load_tool(cfg.raw["sim"]["tool"]), [s["z_mm"] for s in result["sections"]])
    assert abs(result["tool"]["diameter_mm"] - true["tool"]["diameter_mm"]) < 0.02
    for got, want in zip(result["teeth"], true["teeth"]):
        assert abs(got["edge_distance_mm"] - want["edge_distance_mm"]) < 0.02
        assert abs(got["rake_deg"] - want["rake_deg"]) < 1.0
        assert abs(got["clearance_deg"] - want["clearance_deg"]) < 1.0
        assert abs(got["helix_deg"] - want["helix_deg"]) < 1.0
