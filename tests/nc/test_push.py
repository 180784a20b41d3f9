"""Push mode: our block written into the NC's own Modbus server (a pymodbus server twin on loopback)."""
from __future__ import annotations

import asyncio
import dataclasses

import pytest
from pymodbus.client import AsyncModbusTcpClient
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from machine_interface.nc import NcPushClient, NcRejected, NcUnreachable, load_push_config, read_result, read_words


async def nc_twin(port: int, size: int, writes: list):
    """The NC's server: ``size`` plain holding registers; records every write (address, count)."""

    async def record(fc, start, address, count, regs, values):
        if values is not None and fc in (6, 16):
            writes.append((address, count))
        return None

    server = ModbusTcpServer(SimDevice(id=1, simdata=[SimData(address=0, count=size, values=0,
                                                              datatype=DataType.REGISTERS)], action=record),
                             address=("127.0.0.1", port))
    await server.serve_forever(background=True)
    return server


def push_config(port, **kw):
    return dataclasses.replace(load_push_config(), host="127.0.0.1", port=port, **kw)


def test_push_writes_block_with_handshake(free_port, register_map, sample_result):
    m = register_map
    port, base = free_port(), 1000

    async def body():
        writes = []
        nc = await nc_twin(port, base + m.end, writes)
        reader = AsyncModbusTcpClient("127.0.0.1", port=port, timeout=1, retries=0)
        try:
            assert await reader.connect()
            async with NcPushClient(push_config(port, base_address=base), m) as push:
                await push.set_status("analysing", progress_pct=80.0, scan_seq=3)
                st = await read_words(reader, base + m.by_name["status.state"].address, 5)
                assert st[:3] == [m.code("state", "analysing"), 0, 800] and st[4] == 3
                writes.clear()
                seq = await push.publish_result(sample_result)
                got = await read_result(reader, m, base_address=base)
                assert got.seq == seq == 1 and got.values["tool.diameter_mm.int"] == pytest.approx(19.29)
                assert got.values["tooth1.rake_deg"] is None
                valid, seq_addr = base + m.by_name["result.valid"].address, base + m.by_name["result.seq"].address
                lo, hi = m.span(m.result_registers())
                assert writes[0] == (valid, 1) and writes[-2:] == [(seq_addr, 1), (valid, 1)]
                assert sum(n for a, n in writes[1:-2]) == hi - lo and all(n <= 123 for _, n in writes)
                await push.invalidate_result()
                assert await read_result(reader, m, base_address=base) is None
        finally:
            reader.close()
            await nc.shutdown()

    asyncio.run(asyncio.wait_for(body(), 30))


def test_push_unreachable_nc_is_clear_fault(free_port, register_map):
    port = free_port()  # nothing listens there

    async def body():
        async with NcPushClient(push_config(port, retries=2, retry_delay_s=0.05, timeout_s=0.3), register_map) as p:
            with pytest.raises(NcUnreachable, match=f"127.0.0.1:{port}: no answer after 3 attempts"):
                await p.set_status("idle")

    asyncio.run(asyncio.wait_for(body(), 20))


def test_push_retries_until_nc_comes_up(free_port, register_map):
    port = free_port()

    async def body():
        writes = []
        async with NcPushClient(push_config(port, retries=5, retry_delay_s=0.1, timeout_s=0.3), register_map) as p:
            async def nc_later():
                await asyncio.sleep(0.15)
                return await nc_twin(port, register_map.end, writes)

            later = asyncio.create_task(nc_later())
            await p.set_status("homing")
            nc = await later
            await nc.shutdown()
        assert writes

    asyncio.run(asyncio.wait_for(body(), 20))


def test_push_rejected_by_nc(free_port, register_map, sample_result):
    port = free_port()

    async def body():
        nc = await nc_twin(port, 100, [])  # too small for our block
        try:
            async with NcPushClient(push_config(port), register_map) as p:
                with pytest.raises(NcRejected, match="exception 2"):
                    await p.publish_result(sample_result)
        finally:
            await nc.shutdown()

    asyncio.run(asyncio.wait_for(body(), 20))
