"""NcServer over Modbus TCP on loopback, driven by a pymodbus client playing the NC."""
from __future__ import annotations

import asyncio
import dataclasses

import pytest
from pymodbus.client import AsyncModbusTcpClient
from pymodbus.exceptions import ModbusException

from machine_interface.nc import CommandRefused, NcLinkError, NcServer, ResultDoesNotFit, read_result, read_words


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20))


def addr(m, name):
    return m.by_name[name].address


async def status(client, m):
    regs = await read_words(client, addr(m, "status.state"), 10)
    names = ["state", "error_code", "progress", "alive", "scan_seq", "command_count", "command_echo",
             "command_error", "strategy", "map_version"]
    return dict(zip(names, regs))


def test_status_and_commands(tcp_link, register_map):
    m = register_map
    seen = []

    async def body():
        async with tcp_link(seen.append) as (server, client):
            st = await status(client, m)
            assert st["state"] == m.code("state", "idle") and st["map_version"] == m.version

            await client.write_registers(addr(m, "cmd.profile_number"), [42])
            rr = await client.write_register(addr(m, "cmd.command"), m.code("command", "start"))
            assert not rr.isError()
            assert [c.kind for c in seen] == ["start"] and seen[0].profile_number == 42
            st = await status(client, m)
            assert st["command_count"] == 1 and st["command_echo"] == m.code("command", "start")
            assert st["command_error"] == 0
            # the command register is consumed; the parameter stays
            assert await read_words(client, 0, 2) == [0, 42]

            await server.set_status("scanning", progress_pct=37.5, scan_seq=9)
            st = await status(client, m)
            assert (st["state"], st["progress"], st["scan_seq"]) == (m.code("state", "scanning"), 375, 9)

            # start while scanning: refused by the map's state table, on_command not called
            await client.write_register(addr(m, "cmd.command"), m.code("command", "start"))
            st = await status(client, m)
            assert st["command_error"] == m.code("command_error", "not_allowed_in_state")
            assert st["command_count"] == 2 and len(seen) == 1

            await client.write_register(addr(m, "cmd.command"), m.code("command", "abort"))
            assert [c.kind for c in seen] == ["start", "abort"]
            assert (await status(client, m))["command_error"] == 0

            a0 = (await status(client, m))["alive"]
            await asyncio.sleep(0.3)
            assert (await status(client, m))["alive"] - a0 >= 2

    run(body())


def test_protection_answers_and_changes_nothing(tcp_link, register_map):
    m = register_map
    seen = []

    async def body():
        async with tcp_link(seen.append) as (server, client):
            before = await read_words(client, 0, 36)
            # write outside the command registers: illegal data address
            for a in (addr(m, "status.state"), addr(m, "result.valid"), addr(m, "tool.diameter_mm"), 5, 497):
                rr = await client.write_register(a, 1)
                assert rr.isError() and rr.exception_code == 2, a
            rr = await client.write_registers(2, [1, 0, 0])  # spills from commands into reserved 4
            assert rr.isError() and rr.exception_code == 2
            # past the end of the map: illegal address for reads too
            rr = await client.read_holding_registers(m.end, count=1)
            assert rr.isError() and rr.exception_code == 2
            # out-of-range values: illegal data value, nothing applied (not even the valid word before it)
            rr = await client.write_registers(addr(m, "cmd.profile_number"), [7, 99])  # strategy 99
            assert rr.isError() and rr.exception_code == 3
            rr = await client.write_register(addr(m, "cmd.command"), 77)
            assert rr.isError() and rr.exception_code == 3
            rr = await client.write_register(addr(m, "cmd.profile_number"), 10000)
            assert rr.isError() and rr.exception_code == 3
            # coils are not part of this device, nor are read/write-multiple and mask-write
            rr = await client.write_coil(0, True)
            assert rr.isError() and rr.exception_code == 1
            rr = await client.readwrite_registers(read_address=10, read_count=1, write_address=1, values=[5])
            assert rr.isError() and rr.exception_code == 1
            rr = await client.mask_write_register(address=1, and_mask=0, or_mask=3)
            assert rr.isError() and rr.exception_code == 1
            # input registers (FC4) are the same words as holding registers (FC3)
            assert (await client.read_input_registers(0, count=36)).registers == before
            assert await read_words(client, 0, 36) == before and seen == []

    run(body())


def test_result_roundtrip_with_nulls_and_int_copies(tcp_link, register_map, sample_result):
    m = register_map

    async def body():
        async with tcp_link() as (server, client):
            assert await read_result(client, m) is None
            seq = await server.publish_result(sample_result)
            got = await read_result(client, m)
            assert got.seq == seq == 1 and got.attempts == 1
            v = got.values
            assert v["result.flutes"] == 3 and v["result.teeth_count"] == 3
            assert v["result.strategy_mask"] == 0b101 and v["result.warning_count"] == 1
            assert v["tool.diameter_mm"] == pytest.approx(19.29, abs=1e-5)
            assert v["tool.diameter_mm.int"] == pytest.approx(19.29, abs=1e-9)
            assert v["tooth2.rake_deg"] == pytest.approx(5.9, abs=1e-5)
            assert v["tooth1.rake_deg"] is None and v["tooth1.rake_deg.int"] is None
            assert v["tooth3.edge_distance_mm"] is None  # slot beyond the flutes
            assert v["keep_length.tooth2.rake_depth_mm.int"] == pytest.approx(0.02)
            assert v["min_removal.tooth1.clearance_depth_mm"] == pytest.approx(0.041, abs=1e-6)
            assert v["keep_diameter.new_diameter_mm"] is None  # strategy absent
            # raw words: float32 high word first, NaN for null, INT32_MIN in the copy
            dia = await read_words(client, addr(m, "tool.diameter_mm"), 2)
            assert dia == m.encode(m.by_name["tool.diameter_mm"], 19.29) and dia[0] == 0x419A
            null = await read_words(client, addr(m, "tooth1.rake_deg.int"), 2)
            assert null == [0x8000, 0x0000]

            assert await server.publish_result(sample_result) == 2
            await server.invalidate_result()
            assert await read_result(client, m) is None
            words = await read_words(client, addr(m, "tool.diameter_mm"), 2)
            assert words == [0x7FC0, 0x0000]  # quiet NaN

    run(body())


def test_result_too_many_teeth_keeps_published_one(tcp_link, register_map, sample_result):
    async def body():
        async with tcp_link() as (server, client):
            await server.publish_result(sample_result)
            big = dict(sample_result, teeth=[dict(sample_result["teeth"][0], index=i) for i in range(10)])
            with pytest.raises(ResultDoesNotFit, match="max_teeth"):
                await server.publish_result(big)
            got = await read_result(client, register_map)
            assert got.seq == 1 and got.values["result.teeth_count"] == 3

    run(body())


def test_handshake_detects_publication_between_reads(tcp_link, register_map, sample_result):
    """A publication between the NC's chunk reads is caught by the seq check and re-read."""
    m = register_map

    async def body():
        async with tcp_link() as (server, client):
            await server.publish_result(sample_result)
            newer = dict(sample_result, tool=dict(sample_result["tool"], diameter_mm=18.5))
            real_read = client.read_holding_registers
            calls = 0

            async def read_and_publish(address, *, count, device_id):
                nonlocal calls
                calls += 1
                rr = await real_read(address, count=count, device_id=device_id)
                if calls == 3:  # after the header and the first chunk of the block
                    await server.publish_result(newer)
                return rr

            client.read_holding_registers = read_and_publish
            got = await read_result(client, m)
            assert got.attempts == 2 and got.seq == 2
            assert got.values["tool.diameter_mm"] == pytest.approx(18.5, abs=1e-5)

            async def publish_always(address, *, count, device_id):
                rr = await real_read(address, count=count, device_id=device_id)
                await server.publish_result(newer)
                return rr

            client.read_holding_registers = publish_always
            with pytest.raises(NcLinkError, match="changed during each of 3 reads"):
                await read_result(client, m, attempts=3)

    run(body())


def test_ack_and_strategy_selection(tcp_link, register_map, sample_result):
    m = register_map
    seen = []

    async def body():
        async with tcp_link(seen.append) as (server, client):
            ack = m.code("command", "ack")
            await server.set_status("done")
            await client.write_register(addr(m, "cmd.command"), ack)
            assert (await status(client, m))["command_error"] == m.code("command_error", "no_result")
            seq = await server.publish_result(sample_result)
            await client.write_registers(addr(m, "cmd.ack_seq"), [seq + 5])
            await client.write_register(addr(m, "cmd.command"), ack)
            assert (await status(client, m))["command_error"] == m.code("command_error", "stale_ack")
            await client.write_registers(addr(m, "cmd.ack_seq"), [seq])
            await client.write_register(addr(m, "cmd.command"), ack)
            assert (await status(client, m))["command_error"] == 0
            assert seen[-1].kind == "ack" and seen[-1].ack_seq == seq

            sel = m.code("command", "select_strategy")
            await client.write_registers(addr(m, "cmd.strategy"), [m.code("strategy", "keep_diameter")])
            await client.write_register(addr(m, "cmd.command"), sel)
            st = await status(client, m)
            assert st["command_error"] == m.code("command_error", "strategy_not_available")
            # parameters and command in one write (FC16): the command sees the new strategy
            await client.write_registers(addr(m, "cmd.command"), [sel, 0, m.code("strategy", "min_removal")])
            st = await status(client, m)
            assert st["command_error"] == 0 and st["strategy"] == m.code("strategy", "min_removal")
            assert seen[-1].kind == "select_strategy" and seen[-1].strategy == "min_removal"

    run(body())


def test_controller_refusal_and_failure(tcp_link, nc_config, register_map):
    m = register_map

    async def on_command(cmd):
        await asyncio.sleep(0)
        if cmd.profile_number == 13:
            raise CommandRefused("unknown_profile", "no profile 13")
        if cmd.profile_number == 14:
            raise RuntimeError("controller bug")
        if cmd.profile_number == 15:
            await asyncio.sleep(30)  # a hung controller

    async def body():
        async with tcp_link(on_command, dataclasses.replace(nc_config, command_timeout_s=0.2)) as (server, client):
            start = m.code("command", "start")
            await client.write_registers(addr(m, "cmd.command"), [start, 13])
            assert (await status(client, m))["command_error"] == m.code("command_error", "unknown_profile")
            rr = await client.write_registers(addr(m, "cmd.command"), [start, 14])
            assert rr.isError() and rr.exception_code == 4  # server device failure
            assert (await status(client, m))["command_error"] == m.code("command_error", "controller_failure")
            rr = await client.write_registers(addr(m, "cmd.command"), [start, 15])
            assert rr.isError() and rr.exception_code == 4
            assert (await status(client, m))["command_count"] == 3
            await client.write_registers(addr(m, "cmd.command"), [start, 0])
            assert (await status(client, m))["command_error"] == m.code("command_error", "missing_parameter")

    run(body())


def test_other_unit_ids_are_not_this_device(tcp_link, register_map):
    async def body():
        async with tcp_link() as (server, client):
            # 0 and 255 address a directly connected TCP device (Messaging Implementation Guide 4.4.2)
            for unit in (0, 255):
                rr = await client.read_holding_registers(19, count=1, device_id=unit)
                assert rr.registers == [register_map.version], unit
            for unit in (2, 254):
                rr = await client.read_holding_registers(10, count=1, device_id=unit)
                assert rr.isError() and rr.exception_code == 0x0B, unit
                rr = await client.write_register(0, 1, device_id=unit)
                assert rr.isError() and rr.exception_code == 0x0B, unit
            assert (await status(client, register_map))["command_count"] == 0

    run(body())


def test_bad_state_rejected(tcp_link):
    async def body():
        async with tcp_link() as (server, _):
            with pytest.raises(ValueError, match="unknown controller state 'sleeping'"):
                await server.set_status("sleeping")
            with pytest.raises(ValueError, match="progress_pct"):
                await server.set_status("scanning", progress_pct=101)

    run(body())


def test_allowlist_drops_other_clients(nc_config, register_map, free_port):
    async def body():
        # only 127.0.0.2 allowed: a client from 127.0.0.1 is dropped
        cfg = dataclasses.replace(nc_config, allow=("127.0.0.2",))
        server = NcServer(cfg, register_map, lambda c: None)
        await server.start()
        try:
            denied = AsyncModbusTcpClient("127.0.0.1", port=cfg.port, timeout=0.5, retries=0, reconnect_delay=0)
            await denied.connect()
            try:
                answered = not (await denied.read_holding_registers(10, count=1)).isError()
            except ModbusException:
                answered = False
            assert not answered
            denied.close()
            allowed = AsyncModbusTcpClient("127.0.0.1", port=cfg.port, timeout=1, retries=0,
                                           source_address=("127.0.0.2", 0))
            assert await allowed.connect()
            assert (await allowed.read_holding_registers(10, count=1)).registers == [0]
            allowed.close()
        finally:
            await server.stop()

    run(body())


def test_port_in_use_is_clear_error(nc_config, register_map):
    async def body():
        async with NcServer(nc_config, register_map, lambda c: None):
            with pytest.raises(NcLinkError, match=f"cannot open tcp 127.0.0.1:{nc_config.port}"):
                await NcServer(nc_config, register_map, lambda c: None).start()

    run(body())


def test_concurrent_pollers_never_see_a_torn_result(tcp_link, register_map, sample_result):
    """4 NCs poll while results are republished at 20 Hz; each accepted read is one publication."""
    m = register_map

    def result_for(k):
        r = dict(sample_result, tool=dict(sample_result["tool"], diameter_mm=10.0 + k))
        r["teeth"] = [dict(t, edge_distance_mm=5.0 + k) for t in r["teeth"]]
        return r

    async def body():
        async with tcp_link() as (server, _):
            accepted, stop = [], asyncio.Event()

            async def publisher():
                k = 0
                while not stop.is_set():
                    await server.publish_result(result_for(k))
                    k += 1
                    await asyncio.sleep(0.05)

            async def poller():
                c = AsyncModbusTcpClient("127.0.0.1", port=server.config.port, timeout=2, retries=0)
                await c.connect()
                while not stop.is_set():
                    got = await read_result(c, m, attempts=50)
                    if got:
                        accepted.append(got)
                c.close()

            tasks = [asyncio.create_task(poller()) for _ in range(4)] + [asyncio.create_task(publisher())]
            await asyncio.sleep(1.5)
            stop.set()
            await asyncio.gather(*tasks)
            assert len(accepted) > 20
            for got in accepted:
                k = got.values["tool.diameter_mm.int"] - 10.0
                assert got.seq == round(k) + 1
                assert got.values["tooth2.edge_distance_mm"] == pytest.approx(5.0 + k)

    run(body())
