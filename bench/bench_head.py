"""Benchmark of the scanner head link: fault campaigns (counts) and timings.

    .venv/bin/python bench/bench_head.py [--cuts 400] [--seed 1]

Everything runs through the real stack: HeadLink on a pseudo-terminal served
by the emulated firmware, DFU through the simulated USB interface. Runs in
well under a minute on the 2-core test machine.
"""
from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from pathlib import Path

from firmware_host.dfu import DfuUpdater, build_image
from firmware_host.faults import corruption_campaign, power_cut_campaign
from firmware_host.head import HeadEmulator, HeadLink
from firmware_host.head.protocol import Cmd
from firmware_host.profiles.flashing import flash_profile
from firmware_host.profiles.signing import load_private_key, load_public_keys, sign_profile
from scanner.paths import profiles_dir


def ms(values):
    values = sorted(values)
    return f"median {statistics.median(values) * 1e3:.2f} ms, p99 {values[int(0.99 * (len(values) - 1))] * 1e3:.2f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cuts", type=int, default=400, help="power cuts (half profile, half firmware)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the campaigns provoke warnings by the hundred
    keys = profiles_dir() / "keys"
    key, trusted = load_private_key(keys / "TEST-KEY-NOT-SECRET.pem"), load_public_keys(keys)
    fam = profiles_dir() / "families"
    profiles = ((fam / "endmill-2f-d20.toml").read_bytes(), (fam / "endmill-4f-d12.toml").read_bytes())
    work = Path(tempfile.mkdtemp(prefix="bench-head-"))

    t0 = time.monotonic()
    c = corruption_campaign(work / "corrupt.bin")
    print(f"corruption campaign: {c.trials} frames with one byte flipped (rx {c.by_direction['rx']}, "
          f"tx {c.by_direction['tx']}): recovered {c.recovered}, failed {c.failed}, wrong commands executed "
          f"{c.wrong_executed}, lost {c.missing}, executed twice {c.duplicated} ({time.monotonic() - t0:.1f} s)")

    t0 = time.monotonic()
    emu = HeadEmulator(work / "noisy.bin", seed=args.seed, corrupt_rate=0.05, drop_rate=0.05, duplicate_rate=0.05)
    with HeadLink(emu.start(), timeout_s=0.05, retries=8, heartbeat_period_s=0) as head:
        n = 1000
        for i in range(n):
            head.laser(False, (i % 100) + 0.25)
    sent = [round(((i % 100) + 0.25) * 100) for i in range(n)]
    got = [int.from_bytes(p[1:3], "little") for cmd, p in emu.executed if cmd == Cmd.LASER][:n]
    emu.close()
    print(f"noisy line (5 % flipped, 5 % dropped, 5 % duplicated frames): {n} commands, "
          f"{sum(a == b for a, b in zip(got, sent))} executed once and unchanged, {sum(emu.line_faults.values())} "
          f"line faults injected ({time.monotonic() - t0:.1f} s)")

    t0 = time.monotonic()
    p = power_cut_campaign(work, args.cuts, key, trusted, profiles, seed=args.seed)
    phases = ", ".join(f"{k} {v}" for k, v in sorted(p.by_phase.items()))
    print(f"power-cut campaign: {p.cuts} cuts ({phases}): kept previous {p.kept_previous}, took new "
          f"{p.took_new}, heads without a valid active profile {p.no_valid_profile}, without valid firmware "
          f"{p.no_valid_firmware}, unexpected content {p.unexpected}, laser left on {p.laser_left_on} ({time.monotonic() - t0:.1f} s)")

    emu = HeadEmulator(work / "timing.bin")
    with HeadLink(emu.start()) as head:
        rtt = []
        for _ in range(500):
            t = time.perf_counter()
            head.status()
            rtt.append(time.perf_counter() - t)
        print(f"STATUS round trip over the pty: {ms(rtt)}")
        exp = []
        for _ in range(300):
            t = time.perf_counter()
            head.expose(3, 1000, 50.0)
            exp.append(time.perf_counter() - t)
        print(f"expose (2 cameras, 1 ms exposure, laser strobed): {ms(exp)}")
        t = time.perf_counter()
        flash_profile(head, "family", sign_profile(profiles[0], key), trusted)
        print(f"profile flash ({len(profiles[0])} bytes, write + read back + commit + activate): "
              f"{(time.perf_counter() - t) * 1e3:.1f} ms")
        image = build_image(bytes(64 * 1024), emu.hardware_id, (9, 0, 0), key)
        t = time.perf_counter()
        DfuUpdater(emu.usb, trusted, emu.hardware_id).update(image)
        print(f"firmware update ({len(image)} bytes, 1024-byte blocks, 2 ms poll): {time.perf_counter() - t:.2f} s")
        interlock_off = 0
        for _ in range(20):
            head.laser(True, 5.0, max_on_s=5)
            emu.interlock_open = True  # the firmware acts on the edge, before any host traffic
            interlock_off += not emu.laser_on
            emu.interlock_open = False
    emu.close()

    emu = HeadEmulator(work / "watchdog.bin")
    off = []
    for _ in range(5):
        head = HeadLink(emu.start(), heartbeat_period_s=0)
        head.laser(True, 5.0, max_on_s=5)
        t = time.monotonic()
        while emu.laser_on:
            time.sleep(0.001)
        off.append(time.monotonic() - t)
        head.close()
        emu.disconnect()
    emu.close()
    print(f"heartbeat loss -> laser off: {min(off) * 1e3:.0f}..{max(off) * 1e3:.0f} ms "
          f"(watchdog {emu.watchdog_s * 1e3:.0f} ms); interlock opened with the laser on: off at once {interlock_off}/20")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
