"""NcServer over Modbus RTU through a pseudo-terminal pair, with pymodbus' serial client as the NC."""
from __future__ import annotations

import asyncio
import dataclasses

import pytest
from pymodbus.client import AsyncModbusSerialClient
from pymodbus.exceptions import ModbusException
from pymodbus.framer import FramerType

from machine_interface.nc import NcLinkError, NcServer, read_result, read_words


def test_rtu_result_and_commands(nc_config, register_map, sample_result, pty_pair):
    server_end, client_end = pty_pair
    cfg = dataclasses.replace(nc_config, transport="rtu", serial_port=server_end, parity="N", unit_id=3)
    m = register_map
    seen = []

    async def body():
        async with NcServer(cfg, m, seen.append) as server:
            client = AsyncModbusSerialClient(client_end, framer=FramerType.RTU, baudrate=cfg.baudrate,
                                             parity="N", timeout=0.3, retries=0)
            assert await client.connect()
            try:
                seq = await server.publish_result(sample_result)
                got = await read_result(client, m, device_id=3)
                assert got.seq == seq and got.values["tooth0.edge_distance_mm.int"] == pytest.approx(9.65)
                assert got.values["keep_length.equalised_diameter_mm"] == pytest.approx(18.95, abs=1e-5)

                await client.write_registers(m.by_name["cmd.command"].address,
                                             [m.code("command", "start"), 5], device_id=3)
                assert [(c.kind, c.profile_number) for c in seen] == [("start", 5)]
                rr = await client.write_register(m.by_name["result.seq"].address, 0, device_id=3)
                assert rr.isError() and rr.exception_code == 2
                assert (await read_words(client, m.by_name["result.seq"].address, 1, device_id=3)) == [seq]
                # another slave's unit id (or a broadcast): this device stays silent on the line
                for unit in (0, 4):
                    with pytest.raises(ModbusException):
                        await client.read_holding_registers(10, count=1, device_id=unit)
                await client.write_register(0, m.code("command", "start"), device_id=4, no_response_expected=True)
                await asyncio.sleep(0.1)
                assert len(seen) == 1
                assert (await read_words(client, m.by_name["status.command_count"].address, 1, device_id=3)) == [1]
            finally:
                client.close()

    asyncio.run(asyncio.wait_for(body(), 30))


def test_rtu_missing_port_is_clear_error(nc_config, register_map, tmp_path):
    cfg = dataclasses.replace(nc_config, transport="rtu", serial_port=str(tmp_path / "ttyNONE"))

    async def body():
        with pytest.raises(NcLinkError, match="ttyNONE"):
            await NcServer(cfg, register_map, lambda c: None).start()

    asyncio.run(asyncio.wait_for(body(), 10))
