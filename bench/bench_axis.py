"""Benchmark: a scan's motion on the drive twin, through the real driver and bus stack.

Per step: command (move_to called) to its return, minus the drive's own
modelled motion time (set-point accepted to target reached inside the twin) =
the overhead of driver, CANopen stack and bus. It is split where the twin
stamps it: before (move_to called -> the twin accepts the set-point: one frame,
one thread hand-over) and after (the twin sees target reached -> move_to
returns: one frame, the receive thread, the hand-over to the caller). Also the
time beyond the planned trapezoid (includes the modelled settling), and the
accuracy of the measured and of the physical angle against the command.
``--rounds N`` repeats the scan on fresh twins (the spread between rounds is
the machine's load, not the code's).

    .venv/bin/python bench/bench_axis.py [--steps 500] [--step-deg 1] [--seed 0] [--rounds 1]
"""
from __future__ import annotations

import argparse
import statistics
import time
import uuid

import numpy as np

from machine_interface.axis import SimulatedDrive, default_profile_path, load_drive_profile, open_axis


def scan(profile, args, seed: int) -> dict[str, list[float]]:
    """One homing and ``args.steps`` moves on a fresh twin; per-step figures, s (errors deg)."""
    channel = f"bench-axis-{uuid.uuid4().hex[:8]}"
    out = {k: [] for k in ("overhead", "before", "after", "beyond_plan", "meas_err", "phys_err", "step", "homing")}
    with SimulatedDrive(channel, profile, seed=seed) as sim, \
            open_axis(profile, "virtual", channel) as axis:
        t0 = time.monotonic()
        axis.home()
        out["homing"].append(time.monotonic() - t0)
        index = round(sim.true_position_deg / 360.0) * 360.0
        for k in range(args.steps):
            theta = k * args.step_deg
            t_cmd = time.monotonic()
            measured = axis.move_to(theta)
            t_done = time.monotonic()
            move = sim.moves[-1]
            out["step"].append(t_done - t_cmd)
            out["overhead"].append((t_done - t_cmd) - (move.reached_s - move.accepted_s))
            out["before"].append(move.accepted_s - t_cmd)
            out["after"].append(t_done - move.reached_s)
            out["beyond_plan"].append((t_done - t_cmd) - move.planned_s)
            out["meas_err"].append(measured - theta)
            out["phys_err"].append(sim.true_position_deg - index - profile.homing_offset_deg - theta)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--step-deg", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--profile", default=str(default_profile_path()))
    args = ap.parse_args()

    profile = load_drive_profile(args.profile)
    ms = lambda xs, q: 1e3 * float(np.percentile(xs, q))  # noqa: E731
    print(f"axis benchmark: {args.rounds} x {args.steps} steps of {args.step_deg} deg, profile {profile.source}")
    rounds = []
    for r in range(args.rounds):
        res = scan(profile, args, args.seed + r)
        rounds.append(res)
        print(f"round {r + 1}: homing {res['homing'][0]:.3f} s, step {1e3 * statistics.median(res['step']):.2f} ms "
              f"median; overhead median {ms(res['overhead'], 50):.2f} ms, p99 {ms(res['overhead'], 99):.2f} ms "
              f"(before {ms(res['before'], 50):.2f}/{ms(res['before'], 99):.2f}, "
              f"after {ms(res['after'], 50):.2f}/{ms(res['after'], 99):.2f} ms median/p99)")
    res = {k: [x for r in rounds for x in r[k]] for k in rounds[0]}
    print(f"per-step overhead beyond modelled motion (command -> target reached), all rounds: "
          f"median {ms(res['overhead'], 50):.2f} ms, p99 {ms(res['overhead'], 99):.2f} ms, "
          f"max {ms(res['overhead'], 100):.2f} ms")
    print(f"per-step time beyond the planned trapezoid (incl. modelled settling): "
          f"median {ms(res['beyond_plan'], 50):.2f} ms, p99 {ms(res['beyond_plan'], 99):.2f} ms")
    print(f"measured angle - command: max |err| {np.max(np.abs(res['meas_err'])):.5f} deg "
          f"(in-position window {profile.in_position_window_deg} deg)")
    print(f"physical angle - command (ground truth): max |err| {np.max(np.abs(res['phys_err'])):.5f} deg, "
          f"rms {np.sqrt(np.mean(np.square(res['phys_err']))):.5f} deg")


if __name__ == "__main__":
    main()
