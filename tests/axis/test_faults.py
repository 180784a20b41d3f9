"""Each fault of issue 6 over the virtual bus: the axis ends stopped or disabled, a typed
error names the cause, and the shaft makes no further motion."""
from __future__ import annotations

import threading
import time

import can
import pytest

from machine_interface.axis import (AxisFaulted, BusError, ConfigurationError, DriveFault, EnableFailed,
                                    FollowingError, HeartbeatLost, HomingTimeout,
                                    ModeNotConfirmed, SimulatedDrive, TargetNotReached, open_axis)
from machine_interface.axis.sim import (EMCY_FOLLOWING_ERROR, EMCY_HEARTBEAT, EMCY_OVERCURRENT,
                                        EMCY_TEMPERATURE)

from .conftest import assert_no_further_motion, wait_until


def test_drive_fault_mid_move(homed_rig, profile):
    sim, axis = homed_rig
    sim.inject("fault_mid_move", code=EMCY_OVERCURRENT)
    start = sim.true_position_deg
    with pytest.raises(DriveFault) as info:
        axis.move_to(180.0)
    assert info.value.emcy_code == EMCY_OVERCURRENT
    assert "EMCY 0x2310" in str(info.value)
    assert_no_further_motion(sim)
    assert sim.state == "FAULT"
    assert 20.0 < sim.true_position_deg - start < 170.0  # stopped on the way
    assert axis.state == "fault"
    with pytest.raises(AxisFaulted) as again:
        axis.move_to(10.0)
    assert isinstance(again.value.cause, DriveFault)
    assert not sim.power_on


def test_recovery_after_a_fault_needs_reset_and_homing(homed_rig, profile):
    sim, axis = homed_rig
    sim.inject("fault_mid_move")
    with pytest.raises(DriveFault):
        axis.move_to(90.0)
    axis.reset()
    assert sim.state == "SWITCH ON DISABLED"
    assert axis.state == "disabled"
    with pytest.raises(Exception, match="before home"):
        axis.move_to(1.0)
    axis.home()
    assert axis.move_to(12.0) == pytest.approx(12.0, abs=2 * profile.in_position_window_deg)


def test_heartbeat_lost_mid_move(homed_rig, profile):
    sim, axis = homed_rig
    sim.inject("heartbeat_lost")
    start = sim.true_position_deg
    with pytest.raises(HeartbeatLost, match="no heartbeat"):
        axis.move_to(200.0)
    assert_no_further_motion(sim)
    assert 50.0 < sim.true_position_deg - start < 190.0  # quick-stopped well before the target
    assert axis.state == "fault"


def test_drive_never_reaches_operation_enabled(make_rig):
    sim, axis = make_rig(seed=2, refuse_enable=True)
    start = sim.true_position_deg
    with pytest.raises(EnableFailed) as info:
        axis.home()
    assert "SWITCHED ON" in str(info.value)
    assert not sim.power_on
    assert sim.true_position_deg == start
    assert axis.state == "fault"


def test_mode_change_not_confirmed(make_rig):
    sim, axis = make_rig(seed=2, mode_not_confirmed=True)
    with pytest.raises(ModeNotConfirmed, match="HOMING"):
        axis.home()
    assert not sim.power_on
    assert axis.state == "fault"


def test_homing_timeout(make_rig, profile):
    sim, axis = make_rig(seed=4, no_index=True)
    t0 = time.monotonic()
    with pytest.raises(HomingTimeout):
        axis.home()
    assert time.monotonic() - t0 == pytest.approx(profile.homing_timeout_s, abs=0.3)
    assert_no_further_motion(sim)
    assert axis.state == "fault"


def test_target_never_reached_stalled_shaft(homed_rig, profile):
    sim, axis = homed_rig
    sim.inject("stall", short_deg=0.5)
    start = sim.true_position_deg  # on the index mark, reads -offset
    with pytest.raises(TargetNotReached, match="not reached"):
        axis.move_to(30.0)
    assert_no_further_motion(sim)
    assert sim.true_position_deg - start == pytest.approx(30.0 + profile.homing_offset_deg - 0.5, abs=0.01)


def test_target_reached_at_the_edge_of_the_drives_window_is_accepted(homed_rig, profile):
    # The drive's window is whole counts (0.005 deg -> 15 counts = 0.00515 deg); a move it
    # reports done 0.0051 deg short (a clean-clone CI failure) is a done move.
    sim, axis = homed_rig
    sim.inject("stall", short_deg=0.0051)
    measured = axis.move_to(30.0)
    assert 30.0 - measured == pytest.approx(0.0051, abs=0.001)  # + the reading's noise
    assert axis.state == "ready"


def test_target_reached_far_outside_the_window_is_not_a_done_move(homed_rig, profile):
    # Someone widened the drive's window on its panel after we configured it.
    sim, axis = homed_rig
    sim.node.sdo[0x6067].raw = profile.to_counts(1.0)
    sim.inject("stall", short_deg=0.5)
    with pytest.raises(TargetNotReached, match="outside twice the window"):
        axis.move_to(30.0)


def test_target_never_reached_slow_settling(make_rig):
    # A wide following-error window, so the sluggish loop is not cut short by a drive fault.
    sim, axis = make_rig(seed=5, profile_changes={"following_error_window_deg": 20.0})
    axis.home()
    sim.inject("slow_settle", factor=20.0)
    with pytest.raises(TargetNotReached):
        axis.move_to(30.0)
    assert_no_further_motion(sim)


def test_encoder_jump_trips_the_following_error(homed_rig):
    sim, axis = homed_rig
    sim.inject("encoder_jump", deg=5.0)
    with pytest.raises(FollowingError) as info:
        axis.move_to(90.0)
    assert info.value.emcy_code == EMCY_FOLLOWING_ERROR
    assert_no_further_motion(sim)


def test_emcy_during_idle(homed_rig):
    sim, axis = homed_rig
    axis.move_to(5.0)
    sim.inject("fault_now", code=EMCY_TEMPERATURE)
    assert wait_until(lambda: axis.state == "fault")
    assert_no_further_motion(sim)
    # The next call reports the cause itself, later ones that the axis is faulted.
    with pytest.raises(DriveFault) as info:
        axis.move_to(6.0)
    assert info.value.emcy_code == EMCY_TEMPERATURE
    with pytest.raises(AxisFaulted):
        axis.home()


def test_bus_off_stops_the_axis(homed_rig, channel):
    sim, axis = homed_rig
    with can.Bus(interface="virtual", channel=channel) as other:
        other.send(can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8)))
    assert wait_until(lambda: axis.state == "fault")
    assert isinstance(axis.fault, BusError)
    assert_no_further_motion(sim)


def test_drive_reboot_during_a_move_is_a_fault(homed_rig, channel, profile):
    sim, axis = homed_rig

    def reset_node():
        with can.Bus(interface="virtual", channel=channel) as other:
            other.send(can.Message(arbitration_id=0, is_extended_id=False, data=[0x81, profile.node_id]))

    threading.Timer(0.1, reset_node).start()
    with pytest.raises(DriveFault, match="rebooted \\(boot-up message\\)"):
        axis.move_to(150.0)
    assert_no_further_motion(sim)


def test_drive_stops_by_itself_when_the_controller_heartbeat_stops(homed_rig):
    sim, axis = homed_rig
    # The controller's process dying ends its heartbeat; the drive must not run on.
    threading.Timer(0.1, axis._master_heartbeat.stop).start()
    with pytest.raises(DriveFault) as info:
        axis.move_to(250.0)
    assert info.value.emcy_code == EMCY_HEARTBEAT
    assert_no_further_motion(sim)
    assert sim.state == "FAULT"


def test_moves_on_a_twin_whose_control_cycle_runs_late(make_rig, profile):
    """A set-point that arrives 0.3 s after the twin's last control cycle (a loaded PC)
    moves as any other: the model catches up before the command, not across it."""
    sim, axis = make_rig(seed=4, tick_s=0.05)
    axis.home()
    for target in (40.0, 95.0, 20.0):
        with sim._lock:
            sim._t_last -= 0.3  # the last cycle ran 0.3 s ago
        assert axis.move_to(target) == pytest.approx(target, abs=2 * profile.in_position_window_deg)


@pytest.mark.parametrize("index, access, words", [
    (0x1000, "read", "reading 0x1000:00 failed: Code 0x06020000, Object does not exist"),
    (0x605A, "write", "drive refused 0x605A:00 = 2: Code 0x06090030, Value range of parameter exceeded"),
    (0x1A00, "write", "drive refused the PDO mapping: Code 0x06040041"),
])
def test_an_sdo_abort_on_the_way_up_is_a_configuration_error_naming_the_code(channel, profile, index, access,
                                                                             words):
    # canopen 2.4 has no SdoError: every SDO failure path raised AttributeError instead
    code = 0x06020000 if access == "read" else 0x06040041 if index == 0x1A00 else 0x06090030
    sim = SimulatedDrive(channel, profile, seed=1, sdo_abort={"index": index, "code": code, "access": access}).start()
    try:
        with pytest.raises(ConfigurationError) as info:
            open_axis(profile, "virtual", channel)
        assert words in str(info.value)
    finally:
        sim.stop()


def test_an_sdo_abort_reading_the_error_code_still_reports_the_fault(make_rig):
    sim, axis = make_rig(seed=1, sdo_abort={"index": 0x603F, "code": 0x06020000, "access": "read"})
    axis.home()
    sim.inject("fault_mid_move", code=0x2310)
    with pytest.raises(DriveFault):
        axis.move_to(90.0)
    assert axis.state == "fault"


def test_a_drive_reporting_the_last_homing_as_attained_is_homed_again(make_rig, profile):
    # bits 10 and 12 still say "attained" from the first homing when the second starts; the old axis took
    # that for the new homing and returned at once, the shaft never searched the index again
    sim, axis = make_rig(seed=3, stale_homing_attained={"delay_s": 0.08})
    axis.home()
    axis.move_to(0.0)
    zero = sim.true_position_deg
    axis.move_to(137.0)
    axis.home()
    assert axis.move_to(0.0) == pytest.approx(0.0, abs=0.01)
    assert (sim.true_position_deg - zero + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=0.05)  # same index


def test_a_drive_clearing_target_reached_after_the_acknowledge_is_followed(make_rig):
    # the acknowledging status still carries bit 10 of the last move: the old axis took it for this move's
    sim, axis = make_rig(seed=4, late_target_reached_clear={"delay_s": 0.004})
    axis.home()
    for theta in (30.0, 31.0, 200.0):
        assert axis.move_to(theta) == pytest.approx(theta, abs=0.01)
    assert len(sim.moves) >= 3 and all(m.reached_s is not None for m in sim.moves[-3:])


def test_an_emcy_warning_is_logged_and_the_axis_goes_on(homed_rig):
    # the old axis stopped on every EMCY, warnings included
    sim, axis = homed_rig
    axis.move_to(10.0)
    sim.inject("emcy_warning", code=0x4210)
    assert wait_until(lambda: any("0x4210" in w for w in axis.warnings))
    assert axis.move_to(20.0) == pytest.approx(20.0, abs=0.01)
    assert axis.state == "ready" and sim.power_on


def test_close_after_the_drive_went_silent_releases_everything(channel, profile):
    sim = SimulatedDrive(channel, profile, seed=1).start()
    axis = open_axis(profile, "virtual", channel)
    axis.home()
    sim.stop()                                    # the drive is gone: no heartbeat, no SDO answer
    axis.close()                                  # no exception; the no_leaked_threads fixture checks the rest
    assert axis.state == "closed"
    axis.close()                                  # twice is harmless


def test_close_after_a_failed_open_releases_everything(channel, profile):
    with pytest.raises(Exception):
        open_axis(profile, "virtual", channel)    # nobody on the bus: no boot-up
