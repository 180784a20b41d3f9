"""The heartbeat consumers' clock, and a stall of the whole process on the real stack."""
from __future__ import annotations

import threading
import time

import pytest

from machine_interface.axis.motion import move_time_s
from machine_interface.silence import SilenceClock


def test_silence_counts_checks_that_run_on_time():
    clock = SilenceClock(timeout_s=0.2, step_s=0.05)
    clock.heard(10.0)
    assert [clock.check(10.0 + 0.05 * k) for k in range(1, 6)] == [False] * 4 + [True]
    assert clock.silent_s == pytest.approx(0.25)


def test_a_stall_of_ours_counts_one_step_and_a_heartbeat_resets():
    clock = SilenceClock(timeout_s=0.2, step_s=0.05)
    clock.heard(0.0)
    assert not clock.check(0.05)
    assert not clock.check(0.65)  # we were not scheduled for 0.6 s
    assert clock.silent_s == pytest.approx(0.10)
    clock.heard(0.66)
    assert not clock.check(0.70)
    assert clock.silent_s == pytest.approx(0.04)


def test_a_silent_peer_is_declared_under_any_load():
    clock = SilenceClock(timeout_s=0.2, step_s=0.05)
    clock.heard(0.0)
    every_check_late = [clock.check(0.3 * k) for k in range(1, 6)]
    assert every_check_late == [False, False, False, False, True]


def test_clock_refuses_a_step_beyond_the_timeout():
    with pytest.raises(ValueError, match="step_s"):
        SilenceClock(timeout_s=0.05, step_s=0.1)


def test_a_stall_of_the_whole_process_is_no_lost_heartbeat(homed_rig, profile, stall_process):
    """Stopped for 3x the heartbeat timeouts: on resume neither end may fault."""
    sim, axis = homed_rig
    stall_process(3 * max(profile.heartbeat_timeout_ms, profile.master_heartbeat_timeout_ms) / 1000.0)
    time.sleep(4 * profile.heartbeat_timeout_ms / 1000.0)  # supervision runs on, both ends
    assert axis.state == "ready"
    assert sim.state == "OPERATION ENABLED"
    assert axis.move_to(30.0) == pytest.approx(30.0, abs=2 * profile.in_position_window_deg)


def test_a_stall_of_the_whole_process_mid_move_is_no_missed_target(homed_rig, profile, stall_process):
    """Stopped mid-move beyond planned time + settle timeout: the target report is read, not timed out."""
    sim, axis = homed_rig
    planned_s = move_time_s(90.0, profile.velocity_deg_s, profile.acceleration_deg_s2, profile.deceleration_deg_s2)
    stall_s = 4 * (planned_s + profile.settle_timeout_s)
    stopper = threading.Timer(0.05, stall_process, args=(stall_s,))
    stopper.start()
    try:
        assert axis.move_to(90.0) == pytest.approx(90.0, abs=2 * profile.in_position_window_deg)
    finally:
        stopper.join()
    assert axis.state == "ready"
