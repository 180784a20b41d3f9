"""The NC link read and commanded by an independent client: Debian's mbpoll (libmodbus)."""
from __future__ import annotations

import asyncio
import dataclasses
import re

import pytest

from machine_interface.nc import NcServer


async def mbpoll(path, target: list[str], *args: str, values: tuple[str, ...] = ()):
    """Run mbpoll once (PDU addresses, -0); returns (exit code, {address: text value}, stderr)."""
    proc = await asyncio.create_subprocess_exec(
        path, *target[:-1], "-1", "-0", "-o", "1", *args, target[-1], *values,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 15)
    found = {int(a): v for a, v in re.findall(r"^\[(\d+)\]:\s+(\S+)", out.decode(), re.M)}
    return proc.returncode, found, err.decode().strip()


def check_link(path, target, server, register_map, sample_result, seen):
    """Reads of status, float and int copies; commands; protection; all through mbpoll."""
    m = register_map
    a = {n: r.address for n, r in m.by_name.items()}

    async def body():
        await server.start()
        try:
            await server.set_status("idle", scan_seq=4)
            await server.publish_result(sample_result)
            rc, got, _ = await mbpoll(path, target, "-t", "4", "-r", str(a["status.state"]), "-c", "10")
            assert rc == 0 and got[a["status.scan_seq"]] == "4" and got[a["status.map_version"]] == "2"

            rc, got, _ = await mbpoll(path, target, "-t", "4:float", "-B", "-r", str(a["tool.diameter_mm"]), "-c", "3")
            assert rc == 0 and float(got[a["tool.diameter_mm"]]) == pytest.approx(19.29)
            assert float(got[a["tool.helix_deg"]]) == pytest.approx(30.1)
            rc, got, _ = await mbpoll(path, target, "-t", "4:float", "-B", "-r", str(a["tooth1.rake_deg"]))
            assert rc == 0 and got[a["tooth1.rake_deg"]].lower() == "nan"
            rc, got, _ = await mbpoll(path, target, "-t", "4:int", "-B", "-r", str(a["tooth0.edge_distance_mm.int"]))
            assert rc == 0 and got[a["tooth0.edge_distance_mm.int"]] == "9650"

            # start profile 12: command and parameter in one write
            rc, _, err = await mbpoll(path, target, "-t", "4", "-r", str(a["cmd.command"]),
                                      values=(str(m.code("command", "start")), "12"))
            assert rc == 0, err
            assert [(c.kind, c.profile_number) for c in seen] == [("start", 12)]
            rc, _, err = await mbpoll(path, target, "-t", "4", "-r", str(a["status.state"]), values=("1",))
            assert rc != 0 and "Illegal data address" in err
            rc, _, err = await mbpoll(path, target, "-t", "4", "-r", str(a["cmd.profile_number"]), values=("10000",))
            assert rc != 0 and "Illegal data value" in err
            rc, got, _ = await mbpoll(path, target, "-t", "4", "-r", "0", "-c", "2")
            assert got == {0: "0", 1: "12"} and len(seen) == 1
        finally:
            await server.stop()

    asyncio.run(asyncio.wait_for(body(), 60))


def test_mbpoll_tcp(mbpoll, nc_config, register_map, sample_result):
    seen = []
    server = NcServer(nc_config, register_map, seen.append)
    target = ["-m", "tcp", "-p", str(nc_config.port), "-a", str(nc_config.unit_id), "127.0.0.1"]
    check_link(mbpoll, target, server, register_map, sample_result, seen)


def test_mbpoll_rtu_over_pty(mbpoll, nc_config, register_map, sample_result, pty_pair):
    server_end, client_end = pty_pair
    cfg = dataclasses.replace(nc_config, transport="rtu", serial_port=server_end, parity="N",
                              baudrate=19200, unit_id=7)
    seen = []
    server = NcServer(cfg, register_map, seen.append)
    target = ["-m", "rtu", "-b", "19200", "-P", "none", "-a", "7", client_end]
    check_link(mbpoll, target, server, register_map, sample_result, seen)
