"""Benchmark of the GenICam camera path over loopback: Aravis' fake GigE Vision camera, the head's format.

    .venv/bin/python bench/bench_cameras.py [--frames 100] [--width 2560 --height 1920] [--lost 0]
                                            [--packet-size B] [--scan-steps 0]

Transport: the in-process fake camera (firmware_host.cameras.gige_twin) sends a prepared Mono8 frame over
GVSP on each trigger, the controller's GenicamCamera takes it. Trigger-to-frame latency (median, p99) is
from the trigger to grab() returning the frame; sustained frames per second is the same loop back to back;
CPU per frame is this process's CPU time over the frames, and counts both the fake camera's sender and the
receiver (on the grinder only the receiver runs here). Packet counts come from the Aravis stream.

``--scan-steps N`` also runs a short simulated scan (N steps, head_1280 rig) twice, cam0 through GigE and
through the in-process twin, and prints the scanning phase's time: rendering dominates it, so keep N small
on a shared machine.
"""
from __future__ import annotations

import argparse
import logging
import resource
import statistics
import time

import numpy as np

from firmware_host.cameras import GenicamCamera, GenicamSettings
from firmware_host.cameras.gige_twin import FakeGigECamera


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def transport(frames: int, size: tuple[int, int], lost_per_mille: float, packet_size: int | None) -> None:
    fake = FakeGigECamera("BENCH-CAM", sensor_px=size, lost_packet_ratio=lost_per_mille / 1000)
    cam = GenicamCamera("bench", GenicamSettings(id="BENCH-CAM", address="127.0.0.1", trigger_source="Software",
                                                 packet_size_bytes=packet_size), size)
    frame = np.random.default_rng(1).integers(0, 255, size[::-1], dtype=np.uint8)
    lat, failed = [], 0
    try:
        t0, c0 = time.perf_counter(), cpu_s()
        for _ in range(frames):
            cam.arm()
            t = time.perf_counter()
            fake.serve(frame)
            try:
                got = cam.grab(5.0)
                lat.append(time.perf_counter() - t)
                assert got[7, 11] == frame[7, 11]
            except Exception as exc:  # incomplete or missed: counted, the loop goes on
                failed += 1
                logging.info("%s", exc)
        wall, cpu = time.perf_counter() - t0, cpu_s() - c0
        stats = cam.stats()
    finally:
        cam.close()
        fake.close()
    lat.sort()
    mb = size[0] * size[1] / 1e6
    print(f"transport {size[0]}x{size[1]} Mono8 ({mb:.1f} MB), {frames} triggers, packets of "
          f"{packet_size or 'the camera default'} B, lost {lost_per_mille:g}/1000:")
    if lat:
        print(f"  trigger to frame: median {statistics.median(lat) * 1e3:.1f} ms, "
              f"p99 {lat[int(0.99 * (len(lat) - 1))] * 1e3:.1f} ms")
    print(f"  sustained: {len(lat) / wall:.1f} frames/s ({len(lat) * mb / wall:.0f} MB/s), "
          f"CPU {cpu / frames * 1e3:.1f} ms/frame (sender + receiver)")
    print(f"  frames {stats['frames']}, failed {failed}, incomplete {stats['incomplete']}, "
          f"packets {stats['received_packets']} received, {stats['missing_packets']} missing, "
          f"{stats['resend_requests']} resend requests, {stats['resent_packets']} resent")


def scan(steps: int) -> None:
    import asyncio
    import tempfile
    from pathlib import Path

    from machine_interface.nc.sim_nc import SimulatedNc
    from scanner.controller.cli import _free_port
    from scanner.controller.service import running_service
    from scanner.controller.sim_machine import SimulatedMachine
    from scanner.controller.station_config import load_station
    from scanner.paths import profiles_dir

    family = (profiles_dir() / "families" / "demo-4f-d12.toml").read_text()
    for transport_name in ("gige", "in-process"):
        with tempfile.TemporaryDirectory() as tmp:
            fam = Path(tmp) / "family.toml"
            fam.write_text(family.replace("step_deg = 2.0", f"step_deg = 10.0\nsweep_deg = {10.0 * steps}"))
            cfg = load_station("sim")
            cfg.raw.update(families={"1": str(fam)})
            cfg.raw["scan"]["data_dir"] = tmp
            cfg.raw["sim"]["rig"] = "head_1280"
            cfg.raw["axis"]["channel"] = f"bench-{transport_name}"
            if transport_name == "in-process":
                cfg.raw["cameras"]["cam0"] = {"device": "twin", "trigger_bit": 0}

            async def run():
                with SimulatedMachine(cfg) as world:
                    async with running_service(cfg, world, nc_port=_free_port()) as service:
                        async with SimulatedNc("127.0.0.1", service.nc.config.port) as nc:
                            await nc.command("start", profile_number=1)
                            await nc.wait_state("scanning", timeout_s=60)
                            t = time.perf_counter()
                            await nc.wait_state("analysing", "fault", "done", timeout_s=1800)
                            cam0 = service.station.cameras["cam0"]  # its counters while the stream is open
                            return time.perf_counter() - t, cam0.stats() if hasattr(cam0, "stats") else None

            seconds, counts = asyncio.run(run())
            extra = f", cam0 {counts}" if counts else ""
            print(f"scan, {steps} steps, cam0 {transport_name}: scanning {seconds:.1f} s{extra}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--width", type=int, default=2560)
    ap.add_argument("--height", type=int, default=1920)
    ap.add_argument("--lost", type=float, default=0.0, help="GVSP packets the fake camera drops, per thousand")
    ap.add_argument("--packet-size", type=int, help="GevSCPSPacketSize (default: the camera's, 1400 B)")
    ap.add_argument("--scan-steps", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    transport(args.frames, (args.width, args.height), args.lost, args.packet_size)
    if args.scan_steps:
        scan(args.scan_steps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
