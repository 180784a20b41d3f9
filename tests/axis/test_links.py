"""The drive link against drives that differ where CiA 301/402 leave room (issue 17 part 2):
SDO answers lost or late, TPDO transmission, PDO order, a reboot, the factor group."""
from __future__ import annotations

import logging
import re

import canopen
import pytest

from machine_interface.axis import BusError, ConfigurationError, DriveFault
from machine_interface.axis.units import UnitsError, resolve_units

from .conftest import assert_no_further_motion, wait_until

# CiA 301 v4.2 table 22, the SDO abort codes (the standard's list, not canopen's).
CIA301_ABORT_CODES = (
    0x05030000, 0x05040000, 0x05040001, 0x05040002, 0x05040003, 0x05040004, 0x05040005,
    0x06010000, 0x06010001, 0x06010002, 0x06020000, 0x06040041, 0x06040042, 0x06040043,
    0x06040047, 0x06060000, 0x06070010, 0x06070012, 0x06070013, 0x06090011, 0x06090030,
    0x06090031, 0x06090032, 0x06090036, 0x060A0023, 0x08000000, 0x08000020, 0x08000021,
    0x08000022, 0x08000023, 0x08000024,
)


def test_a_lost_first_sdo_request_is_retried(make_rig):
    # the old axis made one 0.3 s try: ConfigurationError "reading 0x1000:00 failed: No SDO response received"
    sim, axis = make_rig(sdo_drop={"count": 1})
    axis.home()
    assert axis.move_to(10.0) == pytest.approx(10.0, abs=0.01)


def test_late_sdo_answers_are_retried_after_a_quiet_time(make_rig):
    # the first two requests are answered 0.45 s late, beyond the 0.3 s timeout (the old axis: one try, failed)
    sim, axis = make_rig(sdo_late={"delay_s": 0.45, "count": 2})
    axis.home()
    assert axis.move_to(10.0) == pytest.approx(10.0, abs=0.01)


def test_an_sdo_timeout_names_the_object_and_the_tries(make_rig):
    with pytest.raises(ConfigurationError, match=r"reading 0x1000:00 failed: No SDO response received "
                                                 r"\(2 tries of 0.3 s\)"):
        make_rig(profile_changes={"sdo_retries": 1}, sdo_drop={"count": 2})


@pytest.mark.parametrize("code", CIA301_ABORT_CODES)
def test_every_cia301_abort_code_is_named(code):
    from machine_interface.axis.canopen_axis import _sdo_text
    text = _sdo_text(canopen.SdoAbortedError(code))
    assert text.startswith(f"Code 0x{code:08X}, ") and "not a CiA 301" not in text


def test_a_makers_own_abort_code_is_named_by_number(make_rig):
    with pytest.raises(ConfigurationError, match=r"0x6083:00 = .*Code 0x0BAD0001 \(not a CiA 301 abort code"):
        make_rig(sdo_abort={"index": 0x6083, "code": 0x0BAD0001})


def test_a_drive_applying_its_rpdos_in_number_order_moves_to_the_new_target(make_rig):
    # the old axis sent the target (RPDO2) and then the new set-point edge (RPDO1) in two frames: a drive that
    # applies RPDO1 first (or a CAN controller that sends the lower COB-ID first) took the edge with the last
    # target: the first move went nowhere, the next ones to the previous target (TargetNotReached)
    sim, axis = make_rig(seed=2, rpdo_in_cycle=True)
    axis.home()
    for theta in (30.0, 75.0, 10.0):
        assert axis.move_to(theta) == pytest.approx(theta, abs=0.01)


def test_a_drive_that_rebooted_is_a_fault_and_stop_does_not_wait_on_its_old_status(homed_rig, caplog, profile):
    # the old axis took the boot-up for "left NMT OPERATIONAL", and stop() waited state_timeout_s on the
    # OPERATION ENABLED of before the reboot ("quick stop: the drive still reports ...")
    sim, axis = homed_rig
    axis.move_to(20.0)
    sim.reboot()
    assert wait_until(lambda: axis.state == "fault")
    assert isinstance(axis.fault, DriveFault) and "rebooted" in str(axis.fault)
    with caplog.at_level(logging.ERROR, logger="machine_interface.axis.canopen_axis"):
        axis.stop()
    assert not [r for r in caplog.records if "quick stop" in r.getMessage()]
    axis.reset()                                  # re-initialises the drive
    axis.home()
    assert axis.move_to(40.0) == pytest.approx(40.0, abs=2 * profile.in_position_window_deg)


@pytest.mark.parametrize("variant, mode", [
    ({"tpdo_event_timer": {"mode": "abort"}}, "sync"),      # old axis: ConfigurationError, PDO mapping refused
    ({"tpdo_event_timer": {"mode": "ignore"}}, "sync"),     # old axis: a status only on change: ModeNotConfirmed
    ({"tpdo_types": {"allowed": range(1, 241)}}, "sync"),   # synchronous only; old axis: ConfigurationError
    ({"tpdo_types": {"allowed": (252, 253)}}, "poll"),      # RTR only; old axis: ConfigurationError
    ({}, "event"),
])
def test_the_status_reaches_the_axis_however_the_drive_sends_it(make_rig, profile, variant, mode):
    sim, axis = make_rig(seed=3, **variant)
    assert axis.status_transmission == mode
    axis.home()
    for theta in (15.0, 200.0, 201.0):
        assert axis.move_to(theta) == pytest.approx(theta, abs=2 * profile.in_position_window_deg)
    axis.stop()
    assert wait_until(lambda: not sim.power_on)


def test_a_drive_whose_status_cannot_be_had_any_way_is_a_configuration_error(make_rig):
    with pytest.raises(ConfigurationError) as info:
        make_rig(tpdo_types={"allowed": (253,)}, sdo_abort={"index": 0x6041, "code": 0x06010001, "access": "read"})
    text = str(info.value)
    assert text.startswith("no status from node 5: event: drive refused TPDO1's transmission: Code 0x06090030")
    assert "; sync: drive refused TPDO1's transmission" in text
    assert "; poll: " in text and "0x06010001" in text


def test_a_status_transmission_forced_by_the_profile_is_not_left(make_rig):
    with pytest.raises(ConfigurationError, match=r"^no status from node 5: event: drive refused .*0x06090030[^;]*$"):
        make_rig(profile_changes={"status_transmission": "event"}, tpdo_event_timer={"mode": "abort"})


@pytest.mark.parametrize("factor_group", [
    {"gear": (7, 2), "increments": 131072, "feed": (360000, 1)},                      # 0.001 deg, 3.5:1 gearbox
    {"gear": (50, 1), "increments": 4096, "feed": (360000, 1), "per_minute": True},   # velocity per minute
    {"gear": (3, 1), "increments": 65536, "feed": (720000, 2), "velocity_prefix": -1},  # 0.1 units/s velocity
])
def test_a_move_of_x_degrees_lands_at_x_degrees_in_the_drives_units(make_rig, factor_group):
    # the old axis wrote encoder counts (counts_per_rev 2^20) into objects the drive reads in its own units:
    # a move to 10 deg landed at 29.13 deg (the per-minute drive: HomingTimeout)
    sim, axis = make_rig(seed=6, factor_group=factor_group)
    axis.home()
    axis.move_to(0.0)
    zero = sim.true_position_deg
    for theta in (10.0, 95.5, 3.25):
        assert axis.move_to(theta) == pytest.approx(theta, abs=0.01)
        assert sim.true_position_deg - zero == pytest.approx(theta, abs=0.01)  # the shaft, not only the reading
    assert "feed constant 0x6092" in axis.units.source


def test_drive_units_coarser_than_the_in_position_window_are_refused(make_rig):
    with pytest.raises(ConfigurationError, match=r"in_position_window_deg = 0.005 is less than one drive position "
                                                 r"unit \(0.01 deg, feed constant 0x6092 = 36000 units per 1 rev"):
        make_rig(factor_group={"feed": (36000, 1)})


@pytest.mark.parametrize("objects, message", [
    ({(0x60A9, 0): 0x00B5FF00}, "time unit 0xFF is neither second (0x03) nor minute (0x47)"),
    ({(0x60A8, 0): 0x00410000, (0x60A9, 0): 0x00B50300}, "is not of the position's unit"),
    ({(0x6092, 1): 0, (0x6092, 2): 1}, "feed constant 0x6092 = 0 : 1"),
])
def test_unit_objects_the_axis_cannot_convert_are_refused(objects, message):
    with pytest.raises(UnitsError, match=re.escape(message)):
        resolve_units(lambda index, sub: objects.get((index, sub)), 1048576)


def test_without_a_factor_group_the_profiles_counts_hold():
    units = resolve_units(lambda index, sub: None, 1048576)
    assert units.position(360.0) == 1048576 and units.velocity(360.0) == 1048576
    assert units.source == "profile counts_per_rev = 1048576"


def test_a_polled_status_that_stops_answering_stops_the_axis(make_rig):
    sim, axis = make_rig(tpdo_types={"allowed": (252, 253)})
    assert axis.status_transmission == "poll"
    axis.home()
    sim.inject("sdo_abort", index=0x6041, code=0x08000000, access="read")
    assert wait_until(lambda: axis.state == "fault")
    assert isinstance(axis.fault, BusError) and "status poll failed: Code 0x08000000, General error" in str(axis.fault)
    assert_no_further_motion(sim)


def test_an_inhibit_time_is_written_and_read_back(make_rig):
    sim, axis = make_rig(profile_changes={"status_inhibit_time_ms": 1.5})
    assert axis.status_transmission == "event"
    assert sim.node.sdo[0x1800][3].raw == 15  # 100 us units
    axis.home()
    assert axis.move_to(5.0) == pytest.approx(5.0, abs=0.01)
