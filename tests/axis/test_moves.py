"""Moves and homing of the real driver against the simulated drive, over a python-can virtual bus."""
from __future__ import annotations

import math
import threading
import time

import pytest

from machine_interface.axis import (Axis, BootTimeout, MoveAborted, NotHomed, SimulatedDrive,
                                    open_axis)

from .conftest import assert_no_further_motion, wait_until


def physical_of(theta_deg, profile):
    """Physical shaft angle (mod 360) of a reported angle: index mark + homing offset + theta."""
    return (theta_deg + profile.homing_offset_deg) % 360.0


def angle_diff(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


def test_axis_satisfies_the_interface(rig):
    _, axis = rig
    assert isinstance(axis, Axis)
    assert axis.state == "disabled"


@pytest.mark.parametrize("seed", [0, 7])
def test_homing_references_the_index_mark_plus_offset(make_rig, profile, seed):
    sim, axis = make_rig(seed=seed)
    start = sim.true_position_deg
    axis.home()
    assert axis.state == "ready"
    # The drive's home position reads -offset (CiA 402): the shaft stands on the index mark.
    assert axis.position_deg == pytest.approx(-profile.homing_offset_deg, abs=profile.in_position_window_deg)
    assert angle_diff(sim.true_position_deg, 0.0) == pytest.approx(0.0, abs=0.01)
    # Method 34 searches in the positive direction: the next index mark after the start.
    assert sim.true_position_deg == pytest.approx(math.ceil(start / 360.0) * 360.0, abs=0.01)


def test_homing_on_current_position(make_rig, profile):
    sim, axis = make_rig(seed=3, profile_changes={"homing_method": 35})
    start = sim.true_position_deg
    axis.home()
    assert sim.true_position_deg == pytest.approx(start, abs=0.01)
    assert axis.position_deg == pytest.approx(-profile.homing_offset_deg, abs=profile.in_position_window_deg)


def test_steps_return_measured_angles_at_the_physical_angle(homed_rig, profile):
    sim, axis = homed_rig
    for theta in [0.0, 1.0, 2.0, 3.5, 45.0, 44.0, -30.0, 20.0, 0.25]:
        measured = axis.move_to(theta)
        assert measured == pytest.approx(theta, abs=2 * profile.in_position_window_deg)
        assert angle_diff(sim.true_position_deg, physical_of(theta, profile)) == \
            pytest.approx(0.0, abs=2 * profile.in_position_window_deg)
        assert axis.state == "ready"
    # Each move ran the drive's trajectory and was accepted once.
    assert len(sim.moves) == 9
    assert all(m.reached_s is not None for m in sim.moves)


def test_a_zero_length_move_completes(homed_rig, profile):
    _, axis = homed_rig
    a = axis.move_to(10.0)
    b = axis.move_to(10.0)
    assert b == pytest.approx(a, abs=2 * profile.in_position_window_deg)


def test_move_before_homing_is_refused_without_motion(rig):
    sim, axis = rig
    with pytest.raises(NotHomed):
        axis.move_to(5.0)
    assert not sim.power_on


def test_stop_aborts_a_move_and_the_axis_moves_again(homed_rig, profile):
    sim, axis = homed_rig
    threading.Timer(0.15, axis.stop).start()
    with pytest.raises(MoveAborted):
        axis.move_to(300.0)
    assert_no_further_motion(sim)
    assert axis.state == "disabled"
    stopped_at = sim.true_position_deg
    assert 10.0 < angle_diff(stopped_at, physical_of(0.0, profile)) < 290.0
    axis.stop()  # idempotent
    assert axis.move_to(20.0) == pytest.approx(20.0, abs=2 * profile.in_position_window_deg)


def test_close_disables_the_drive_and_is_idempotent(homed_rig, profile):
    sim, axis = homed_rig
    axis.move_to(5.0)
    axis.close()
    axis.close()
    assert axis.state == "closed"
    assert wait_until(lambda: sim.state == "SWITCH ON DISABLED")
    # The drive stopped watching our heartbeat: an orderly close leaves no fault behind.
    time.sleep(2 * profile.master_heartbeat_timeout_ms / 1000.0)
    assert sim.state == "SWITCH ON DISABLED"


def test_no_drive_on_the_bus_is_a_boot_timeout(channel, profile):
    with pytest.raises(BootTimeout, match="no boot-up"):
        open_axis(profile, "virtual", channel)


def test_context_managers(channel, profile):
    with SimulatedDrive(channel, profile, seed=2) as sim, open_axis(profile, "virtual", channel) as axis:
        axis.home()
        assert axis.move_to(1.0) == pytest.approx(1.0, abs=2 * profile.in_position_window_deg)
    assert axis.state == "closed"
    assert sim.network.bus is None


def test_angles_beyond_the_position_range_are_refused(homed_rig):
    sim, axis = homed_rig
    with pytest.raises(ValueError, match="32-bit"):
        axis.move_to(1e9)
    assert axis.state == "ready"
