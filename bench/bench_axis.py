"""Benchmark: a 360-step scan's motion on the drive twin, through the real driver and bus stack.

Per step: command (move_to called) to target reached seen by the driver, minus
the drive's own modelled motion time (set-point accepted to target reached
inside the twin) = the overhead of driver, CANopen stack and bus. Also the
time beyond the planned trapezoid (includes the modelled settling), and the
accuracy of the measured and of the physical angle against the command.

    .venv/bin/python bench/bench_axis.py [--steps 360] [--step-deg 1] [--seed 0]
"""
from __future__ import annotations

import argparse
import statistics
import time
import uuid

import numpy as np

from machine_interface.axis import SimulatedDrive, default_profile_path, load_drive_profile, open_axis


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=360)
    ap.add_argument("--step-deg", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", default=str(default_profile_path()))
    args = ap.parse_args()

    profile = load_drive_profile(args.profile)
    channel = f"bench-axis-{uuid.uuid4().hex[:8]}"
    with SimulatedDrive(channel, profile, seed=args.seed) as sim, \
            open_axis(profile, "virtual", channel) as axis:
        t0 = time.monotonic()
        axis.home()
        homing_s = time.monotonic() - t0
        index = round(sim.true_position_deg / 360.0) * 360.0
        overhead, beyond_plan, meas_err, phys_err, step_s = [], [], [], [], []
        scan_t0 = time.monotonic()
        for k in range(args.steps):
            theta = k * args.step_deg
            t_cmd = time.monotonic()
            measured = axis.move_to(theta)
            t_done = time.monotonic()
            move = sim.moves[-1]
            step_s.append(t_done - t_cmd)
            overhead.append((t_done - t_cmd) - (move.reached_s - move.accepted_s))
            beyond_plan.append((t_done - t_cmd) - move.planned_s)
            meas_err.append(measured - theta)
            phys_err.append(sim.true_position_deg - index - profile.homing_offset_deg - theta)
        scan_s = time.monotonic() - scan_t0

    ms = lambda xs, q: 1e3 * float(np.percentile(xs, q))  # noqa: E731
    print(f"axis benchmark: {args.steps} steps of {args.step_deg} deg, profile {profile.source}")
    print(f"homing: {homing_s:.3f} s")
    print(f"scan motion: {scan_s:.2f} s total, {1e3 * statistics.median(step_s):.2f} ms median per step")
    print(f"per-step overhead beyond modelled motion (command -> target reached): "
          f"median {ms(overhead, 50):.2f} ms, p99 {ms(overhead, 99):.2f} ms, max {ms(overhead, 100):.2f} ms"
          f"  (target <= 5 ms median)")
    print(f"per-step time beyond the planned trapezoid (incl. modelled settling): "
          f"median {ms(beyond_plan, 50):.2f} ms, p99 {ms(beyond_plan, 99):.2f} ms")
    print(f"measured angle - command: max |err| {np.max(np.abs(meas_err)):.5f} deg "
          f"(in-position window {profile.in_position_window_deg} deg)")
    print(f"physical angle - command (ground truth): max |err| {np.max(np.abs(phys_err)):.5f} deg, "
          f"rms {np.sqrt(np.mean(np.square(phys_err))):.5f} deg")


if __name__ == "__main__":
    main()
