"""Load benchmark of the NC link (issue 7).

N client processes poll the whole result block as fast as they can, with the
handshake of docs/nc_link.md, over Modbus TCP on loopback, while the server
republishes a result 20 times a second. Every publication k carries values
that all encode k, so a reader can tell whether what it accepted came from one
publication (a torn read) or mixed two. Prints torn reads and errors (both
must be 0), handshake retries and the p50/p99 response time of one request.

    .venv/bin/python bench/bench_modbus.py [--clients 10] [--seconds 10] [--rate 20]
"""
from __future__ import annotations

import argparse
import asyncio
import dataclasses
import multiprocessing as mp
import socket
import time

import numpy as np
from pymodbus.client import AsyncModbusTcpClient
from pymodbus.exceptions import ModbusException

from machine_interface.nc import NcLinkError, NcServer, load_nc_config, load_register_map, read_result, read_words

STRATEGIES = ("keep_length", "keep_diameter", "min_removal")


def result_for(k: int, teeth: int = 8) -> dict:
    """Publication k: every value is (a base exact in float32 and in 0.001 steps) + k."""
    def v(slot: int) -> float:
        return (slot % 40) * 0.25 + k

    return {
        "format": "regrind-result/1",
        "tool": {"flutes": teeth, "diameter_mm": v(0), "runout_mm": v(1), "helix_deg": v(2)},
        "teeth": [{"index": i, "edge_angle_deg": 0.0, "edge_distance_mm": v(3 + 5 * i), "rake_deg": v(4 + 5 * i),
                   "clearance_deg": v(5 + 5 * i), "wedge_deg": v(6 + 5 * i), "helix_deg": v(7 + 5 * i)}
                  for i in range(teeth)],
        "sections": [],
        "stock_removal": {"reference": "bench", "strategies": {
            s: {"new_diameter_mm": v(50 + j), "equalised_diameter_mm": v(53 + j),
                "teeth": [{"index": i, "rake_depth_mm": v(60 + j * 16 + 2 * i),
                           "clearance_depth_mm": v(61 + j * 16 + 2 * i), "area_mm2": 0.0} for i in range(teeth)]}
            for j, s in enumerate(STRATEGIES)}},
        "warnings": [],
    }


def publications_in(values: dict, expected_base: dict) -> set[float]:
    """The k values a decoded block carries (one element if it came from one publication)."""
    return {round(v - expected_base[n], 6) for n, v in values.items()
            if v is not None and n in expected_base}


def client_main(port: int, seconds: float, out: mp.Queue) -> None:
    m = load_register_map()
    regs = [r for r in m.result_registers() if r.type in ("float32", "int32")]
    base = m.decode_words(m.encode_result(result_for(0)), regs)

    async def run():
        client = AsyncModbusTcpClient("127.0.0.1", port=port, timeout=2, retries=0)
        await client.connect()
        real_read = client.read_holding_registers
        latencies: list[float] = []

        async def timed_read(address, *, count, device_id):
            t0 = time.perf_counter()
            rr = await real_read(address, count=count, device_id=device_id)
            latencies.append(time.perf_counter() - t0)
            return rr

        client.read_holding_registers = timed_read
        stats = {"accepted": 0, "retries": 0, "torn": 0, "errors": 0, "invalid": 0,
                 "naive_reads": 0, "naive_mixed": 0}
        full: list[float] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                t0 = time.perf_counter()
                got = await read_result(client, m, registers=regs, attempts=20)
                full.append(time.perf_counter() - t0)
                if got is None:
                    stats["invalid"] += 1
                    continue
                stats["accepted"] += 1
                stats["retries"] += got.attempts - 1
                if publications_in(got.values, base) != {float(got.seq - 1)}:
                    stats["torn"] += 1
                # the same block read once, without the handshake, for comparison
                lo, hi = m.span(regs)
                words = await read_words(client, lo, hi - lo)
                stats["naive_reads"] += 1
                naive = m.decode_words({lo + i: w for i, w in enumerate(words)}, regs)
                if len(publications_in(naive, base)) > 1:
                    stats["naive_mixed"] += 1
            except (ModbusException, NcLinkError, OSError):
                stats["errors"] += 1
        client.close()
        out.put((stats, latencies, full))

    asyncio.run(run())


def free_port() -> int:
    for port in range(15020, 15200):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
                return port
            except OSError:
                pass
    raise RuntimeError("no free loopback port")


async def serve(port: int, clients: int, seconds: float, rate_hz: float) -> None:
    cfg = dataclasses.replace(load_nc_config(), host="127.0.0.1", port=port)
    m = load_register_map()
    server = NcServer(cfg, m, lambda cmd: None)
    await server.start()
    await server.publish_result(result_for(0))
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=client_main, args=(port, seconds, out)) for _ in range(clients)]
    for p in procs:
        p.start()
    k, period = 0, 1.0 / rate_hz
    next_t = time.monotonic()
    publish_s: list[float] = []
    deadline = time.monotonic() + seconds + 30  # start-up of the client processes
    results = []
    while len(results) < clients and time.monotonic() < deadline:
        next_t += period
        await asyncio.sleep(max(0.0, next_t - time.monotonic()))
        k += 1
        t0 = time.perf_counter()
        await server.publish_result(result_for(k))
        publish_s.append(time.perf_counter() - t0)
        while not out.empty():
            results.append(out.get())
    for p in procs:
        p.join(10)
    await server.stop()
    if len(results) < clients:
        raise SystemExit(f"bench_modbus: only {len(results)} of {clients} clients reported")

    total = {key: sum(r[0][key] for r in results) for key in results[0][0]}
    lat = np.concatenate([np.asarray(r[1]) for r in results]) * 1e3
    full = np.concatenate([np.asarray(r[2]) for r in results]) * 1e3
    p50, p99 = np.percentile(lat, [50, 99])
    f50, f99 = np.percentile(full, [50, 99])
    lo, hi = m.span(r for r in m.result_registers() if r.type != "uint16")
    print(f"bench_modbus: {clients} clients, {seconds:g} s, republish {rate_hz:g} Hz ({k} publications), "
          f"result block {lo}..{hi - 1} ({hi - lo} registers)")
    print(f"handshake reads: {total['accepted']} accepted, {total['retries']} retried, "
          f"torn {total['torn']}, errors {total['errors']}, not valid {total['invalid']}")
    print(f"request response time: p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {lat.max():.2f} ms "
          f"over {lat.size} requests ({lat.size / seconds:.0f} req/s); target p99 < 5 ms: "
          f"{'met' if p99 < 5 else 'NOT met'}")
    print(f"full result read (header, block, header): p50 {f50:.2f} ms, p99 {f99:.2f} ms")
    print(f"publish_result: p50 {np.percentile(publish_s, 50) * 1e3:.3f} ms, max {max(publish_s) * 1e3:.3f} ms")
    print(f"without the handshake: {total['naive_mixed']} of {total['naive_reads']} single-pass block reads "
          f"mixed two publications")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=20.0, help="republications per second")
    args = ap.parse_args()
    asyncio.run(serve(free_port(), args.clients, args.seconds, args.rate))


if __name__ == "__main__":
    main()
