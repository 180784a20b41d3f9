"""HeadLink against the emulated firmware through a real pty."""
import struct
import threading
import time

import pytest

from firmware_host.head import (
    ErrorCode, ExposureCut, Fault, HeadDisconnected, HeadLink, HeadOvertemp, HeadProtocolError, HeadRefused,
    HeadReset, HeadTimeout, InterlockOpen,
)
from firmware_host.head.protocol import Cmd


def wait_for(cond, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def test_identify_and_status(link, emu):
    ident = link.identify()
    assert (ident.model, ident.serial, ident.hardware_id) == (emu.model, emu.serial, emu.hardware_id)
    assert ident.firmware_version == (1, 0, 0) and ident.protocol_version == 2
    emu.temperature_c = 41.25
    st = link.status()
    assert st.temperature_c == pytest.approx(41.25) and not st.interlock_open and not st.laser_on
    assert st.host_alive and st.last_fault is Fault.POWER_ON and st.boot_id == ident.boot_id


def test_version_negotiation(make_emulator):
    newer = make_emulator("a.bin", protocol_versions=(1, 4))
    with HeadLink(newer.start()) as head:
        assert head.identity.protocol_version == 3 and head.identity.firmware_protocols == (1, 4)
    for name, versions in (("b.bin", (4, 5)), ("c.bin", (1, 1))):  # too new; version 1 (no boot id)
        with pytest.raises(HeadProtocolError, match="no common version"):
            HeadLink(make_emulator(name, protocol_versions=versions).start())


def test_unsupported_frame_version_is_refused(link):
    link._version = 9  # a host speaking a version the head does not
    with pytest.raises(HeadRefused) as err:
        link.status()
    assert err.value.code is ErrorCode.VERSION


@pytest.mark.parametrize("version", [0, 1, 3, 255])
def test_an_answer_in_another_protocol_version_is_refused(make_emulator, version):
    emu = make_emulator(answer_version=version)
    with pytest.raises(HeadProtocolError, match=f"protocol version {version}"):
        HeadLink(emu.start(), heartbeat_period_s=0)


def test_an_answer_in_another_version_after_identify_is_refused(link, emu):
    emu.answer_version = 3                      # e.g. a firmware that switched after a reset
    with pytest.raises(HeadProtocolError, match="STATUS in protocol version 3, this link speaks version 2"):
        link.status()
    emu.answer_version = None


@pytest.mark.parametrize("chunk", [0, 507, 4096])
def test_a_chunk_no_frame_can_carry_is_refused(make_emulator, chunk):
    with pytest.raises(HeadProtocolError, match=f"max_chunk {chunk}: a PROFILE_WRITE frame carries 1..506"):
        HeadLink(make_emulator(max_chunk=chunk).start(), heartbeat_period_s=0)
    with HeadLink(make_emulator("ok.bin", max_chunk=506).start(), heartbeat_period_s=0) as head:
        assert head.identity.max_chunk == 506


def test_status_fields_a_newer_firmware_appends_and_unknown_fault_codes(make_emulator):
    emu = make_emulator(status_extra=bytes(range(12)))
    with HeadLink(emu.start(), heartbeat_period_s=0) as head:
        assert head.status().last_fault is Fault.POWER_ON    # the known fields, the appended ones ignored
        emu.record_fault(42)
        assert head.status().last_fault == 42                # named by its number, not an error
        emu.status_extra = b""
        emu.record_fault(Fault.OVERTEMP)
        assert head.status().last_fault is Fault.OVERTEMP


def test_a_burst_of_line_noise_before_a_good_answer_does_not_use_up_the_retries(link, emu):
    # 20 undecodable fragments, then the valid ACK, all in the buffer at once: the old host retransmitted
    # per fragment and gave up (5 attempts) with the answer waiting behind the noise
    emu.inject("tx", garbage_before=20)
    assert link.status().boot_id == link.identity.boot_id
    emu.inject("tx", garbage_before=200, drop=True)     # noise and no answer: retried after the grace, works
    assert link.status().boot_id == link.identity.boot_id


def test_expose_lights_laser_only_during_exposure(link, emu):
    seen = []
    emu.add_trigger_listener(lambda ev: seen.append((ev, emu.laser_on)))
    link.expose(0b11, 2000, power_pct=40.0)
    assert not emu.laser_on
    (ev, lit), = seen
    assert ev.camera_mask == 3 and ev.exposure_us == 2000 and lit and ev.laser_on
    assert ev.laser_power_pct == pytest.approx(40.0)
    link.fire(0b01, 500, strobe=False)  # dark frame
    assert seen[-1][0].laser_on is False and seen[-1][1] is False
    assert link.status().triggers == 2


def test_exposure_waits_for_the_exposure(link):
    t0 = time.monotonic()
    link.expose(1, 50_000)
    assert time.monotonic() - t0 >= 0.05


def test_failing_listener_does_not_leave_laser_on(link, emu):
    def broken(ev):
        raise RuntimeError("camera twin crashed")
    emu.add_trigger_listener(broken)
    link.expose(1, 1000)
    assert not emu.laser_on


def test_laser_refused_while_interlock_open(link, emu):
    emu.interlock_open = True
    with pytest.raises(InterlockOpen):
        link.laser(True)
    with pytest.raises(InterlockOpen):
        link.expose(1, 1000)
    assert not emu.laser_on
    link.laser(False)  # off is never refused
    emu.interlock_open = False
    link.laser(True, 10.0)
    assert emu.laser_on and emu.laser_power_pct == pytest.approx(10.0)
    link.laser(False)


def test_interlock_opening_switches_laser_off(link, emu):
    link.laser(True, max_on_s=5)
    emu.interlock_open = True
    assert not emu.laser_on
    st = link.status()
    assert st.interlock_open and not st.laser_on and st.last_fault is Fault.INTERLOCK_OPENED


def test_overtemperature_refuses_and_switches_off(link, emu):
    link.laser(True, max_on_s=5)
    emu.temperature_c = 75.0
    assert not emu.laser_on
    with pytest.raises(HeadOvertemp) as err:  # its own type (the old host: a bare HeadRefused), with the figures
        link.laser(True)
    assert err.value.code is ErrorCode.OVERTEMP
    assert (err.value.temperature_c, err.value.limit_c) == (75.0, 60.0) and "75.00 C" in str(err.value)
    with pytest.raises(HeadOvertemp):
        link.expose(1, 1000)
    assert link.status().last_fault is Fault.OVERTEMP


def test_laser_max_on_time(link, emu):
    link.laser(True, max_on_s=0.1)
    assert emu.laser_on
    assert wait_for(lambda: not emu.laser_on, 1.0)
    assert link.status().last_fault is Fault.LASER_TIMEOUT


def test_heartbeat_keeps_laser_and_its_loss_switches_it_off(emu):
    with HeadLink(emu.start(), heartbeat_period_s=0.05) as head:
        head.laser(True, max_on_s=5)
        time.sleep(2.5 * emu.watchdog_s)  # far beyond the watchdog: the heartbeat holds it
        assert emu.laser_on
        head.laser(False)
    silent = HeadLink(emu_path(emu), heartbeat_period_s=0)
    silent.laser(True, max_on_s=5)
    t0 = time.monotonic()
    assert wait_for(lambda: not emu.laser_on, 2.0)
    assert emu.watchdog_s <= time.monotonic() - t0 < emu.watchdog_s + 1.0  # slack for a loaded machine
    assert silent.status().last_fault is Fault.HEARTBEAT_LOST
    silent.close()


def test_a_stall_of_the_host_process_is_no_lost_heartbeat(emu, stall_process):
    with HeadLink(emu.start(), heartbeat_period_s=0.05) as head:
        head.laser(True, max_on_s=5)
        stall_process(3 * emu.watchdog_s)
        time.sleep(2 * emu.watchdog_s)  # the firmware's watchdog runs on
        assert emu.laser_on
        assert head.status().last_fault is not Fault.HEARTBEAT_LOST
        head.laser(False)


def emu_path(emu):
    emu.disconnect()
    return emu.start()


def test_heartbeat_slower_than_watchdog_is_refused(emu):
    with pytest.raises(ValueError, match="too slow"):
        HeadLink(emu.start(), heartbeat_period_s=0.4)


def test_disconnect_laser_goes_off_by_watchdog(link, emu):
    link.laser(True, max_on_s=5)
    emu.disconnect()
    with pytest.raises(HeadDisconnected):
        link.status()
    with pytest.raises(HeadDisconnected):  # stays lost
        link.status()
    assert wait_for(lambda: not emu.laser_on, 2 * emu.watchdog_s)
    with HeadLink(emu.start()) as again:
        assert again.status().last_fault is Fault.HEARTBEAT_LOST


def test_close_switches_laser_off(emu):
    head = HeadLink(emu.start())
    head.laser(True, max_on_s=5)
    head.close()
    assert not emu.laser_on
    with pytest.raises(HeadDisconnected):
        head.status()


def test_power_loss_drops_the_port_and_the_laser(link, emu):
    link.laser(True, max_on_s=5)
    emu.cut_power_after(0)  # supply gone now
    assert not emu.powered and not emu.laser_on
    with pytest.raises(HeadDisconnected):
        for _ in range(100):  # the USB port goes away within one emulator tick
            link.status()
            time.sleep(0.005)
    emu.power_on()
    with HeadLink(emu.start()) as again:
        st = again.status()
        assert st.last_fault is Fault.POWER_ON and not st.laser_on


def test_silent_head_times_out(link, emu):
    link.retries, link.timeout_s = 1, 0.05
    emu.inject("rx", drop=True)
    emu.inject("rx", drop=True)
    t0 = time.monotonic()
    with pytest.raises(HeadTimeout, match="after 2 attempts"):
        link.status()
    assert 0.1 <= time.monotonic() - t0 < 0.5


def test_a_reset_between_requests_is_reported_once(link, emu):
    before = link.status().boot_id
    emu.reset()
    with pytest.raises(HeadReset, match=f"boot id {before:08x} -> "):  # by this request or the heartbeat's
        link.status()
    st = link.status()
    assert st.boot_id != before and st.last_fault is Fault.RESET and not st.laser_on


def test_a_request_lost_in_a_reset_is_not_retried_into_the_new_boot(emu):
    with HeadLink(emu.start(), heartbeat_period_s=0) as head:
        emu.schedule_reset(after_requests=1)
        with pytest.raises(HeadReset, match="LASER was outstanding"):
            head.laser(False, 30.0)  # lost in the reset; its retransmission is refused (NAK BOOT)
        assert (int(Cmd.LASER), struct.pack("<BHI", 0, 3000, 2000)) not in emu.executed
        assert head.status().last_fault is Fault.RESET


FIRE = (int(Cmd.FIRE), struct.pack("<BIBH", 1, 2000, 1, 10000))


@pytest.mark.parametrize("heartbeat_s", [0, 0.1])
def test_a_fire_the_head_ran_before_it_reset_is_a_fault_and_runs_once(emu, heartbeat_s):
    # the head executes FIRE, resets before its answer leaves; the old host retransmitted into the new
    # boot, whose empty cache ran it again, and reported success (FIRE executed 2 times)
    with HeadLink(emu.start(), heartbeat_period_s=heartbeat_s) as head:
        emu.reset_after_executing(Cmd.FIRE)
        with pytest.raises(HeadReset, match="FIRE was outstanding: whether it ran is unknown"):
            head.expose(1, 2000)
        assert emu.executed.count(FIRE) == 1
        assert head.fire(1, 2000) == 1  # the link goes on in the new boot
        assert emu.executed.count(FIRE) == 2


def test_a_reset_the_heartbeat_saw_faults_the_next_request_unsent(emu):
    with HeadLink(emu.start(), heartbeat_period_s=0.02) as head:
        emu.reset()
        assert wait_for(lambda: head._unreported_reset is not None)
        n = len(emu.executed)
        with pytest.raises(HeadReset, match=r"\(seen by the heartbeat\); FIRE not sent"):
            head.fire(1, 1000, strobe=False)
        assert len(emu.executed) == n
        head.fire(1, 1000, strobe=False)


def test_a_head_that_runs_a_request_of_another_boot_is_caught_by_its_answer(link, emu):
    # a firmware that forgot the BOOT check: the host still sees the new boot id in the answer
    emu.ignore_boot_id = True
    emu.reset()
    with pytest.raises(HeadReset):
        link.status()
    emu.ignore_boot_id = False


def test_an_exposure_longer_than_the_watchdog_is_given_whole(emu):
    with HeadLink(emu.start(), heartbeat_period_s=0.05) as head:
        t0 = time.monotonic()
        assert head.expose(1, 800_000) == 1          # 0.8 s > the 0.5 s watchdog: suspended during FIRE
        assert time.monotonic() - t0 >= 0.8
        assert head.status().last_fault is not Fault.HEARTBEAT_LOST


def test_an_exposure_the_watchdog_cut_is_a_fault(make_emulator):
    # a firmware whose watchdog runs on during FIRE cuts the strobe at 0.5 s; the old host reported success
    emu = make_emulator(watchdog_cuts_exposure=True)
    with HeadLink(emu.start(), heartbeat_period_s=0.05) as head:
        with pytest.raises(ExposureCut) as err:
            head.expose(1, 800_000)
        assert err.value.cause is Fault.HEARTBEAT_LOST and err.value.requested_us == 800_000
        assert 500_000 <= err.value.given_us < 800_000
        assert not emu.laser_on
        assert head.expose(1, 400_000) == 2          # shorter than the watchdog: whole


def test_an_interlock_opening_during_the_exposure_is_a_cut_exposure(link, emu):
    def open_interlock(ev):
        emu.interlock_open = True
    emu.add_trigger_listener(open_interlock)
    with pytest.raises(ExposureCut) as err:
        link.expose(1, 20_000)
    assert err.value.cause is Fault.INTERLOCK_OPENED and err.value.given_us < 20_000


def test_random_line_faults_every_command_once(make_emulator):
    emu = make_emulator(seed=7, corrupt_rate=0.1, drop_rate=0.1, duplicate_rate=0.1)
    with HeadLink(emu.start(), timeout_s=0.1, retries=8, heartbeat_period_s=0) as head:
        sent = []
        for i in range(100):
            power = (i % 100) + 0.5
            head.laser(False, power)
            sent.append(round(power * 100))
    got = [int.from_bytes(p[1:3], "little") for c, p in emu.executed if c == Cmd.LASER]
    assert got[:100] == sent  # each exactly once, in order, unchanged (close adds one more)


def test_concurrent_callers_share_the_link(link, emu):
    errors = []

    def worker():
        try:
            for _ in range(30):
                link.status()
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)
    threads = [threading.Thread(target=worker) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
