"""The rotary axis over CANopen: a CiA 402 drive through canopen's ``BaseNode402``.

The CiA 402 state machine, the mode switch and the PDO bookkeeping are the
library's. What it lacks is written here, on top of it:

- bring-up: RESET COMMUNICATION and wait for the boot-up (a fresh node reports
  INITIALISING and ``setup_402_state_machine`` would refuse it), configuration
  by SDO from the drive profile, our own PDO mapping, NMT start;
- the drive's units (factor group, ``units.py``);
- the profile-position move (the library has no helper): target in the RPDO of the edge,
  set-point handshake on controlword bit 4 / statusword bit 12, target reached
  (bit 10), following error (bit 13);
- homing supervised like a move (``BaseNode402.homing()`` blocks without
  looking at EMCY or heartbeat and does not tell a timeout from an error);
- supervision: a heartbeat watchdog (the library has none), EMCY, error frames
  and a dead receive thread. Any of them stops the axis (quick stop), latches
  a typed error and wakes a waiting move, which raises it.

The status TPDO (statusword, mode display, position actual) is sent by the
drive on change and on an event timer: on change so that a move ends within a
frame of the drive's "target reached", on the timer so that the library's
blocking helpers (which wait for the *next* TPDO) work. A drive without an
event timer gets our SYNC instead, one that sends neither way is polled by SDO
(``_start_status``).
"""
from __future__ import annotations

import contextlib
import copy
import logging
import threading
import time
from typing import NamedTuple, Protocol, runtime_checkable

import can
import canopen
from canopen.profiles.p402 import BaseNode402, State402

from .errors import (AxisError, AxisFaulted, BootTimeout, BusError, ConfigurationError,
                     DriveFault, EnableFailed, FollowingError, HeartbeatLost, HomingFailed,
                     HomingTimeout, ModeNotConfirmed, MoveAborted, NotHomed, TargetNotReached)
from .motion import move_time_s
from .profile import DriveProfile
from .units import DriveUnits, UnitsError, resolve_units
from ..silence import SilenceClock

__all__ = ["Axis", "CanopenAxis", "open_axis", "AxisStatus", "ProbeLatch"]

log = logging.getLogger(__name__)

_CW_ENABLE = State402.CW_OPERATION_ENABLED
_CW_NEW_SETPOINT = 0x0010  # also "start homing" in homing mode
_SW_TARGET_REACHED, _SW_BIT12, _SW_BIT13 = 0x0400, 0x1000, 0x2000
_POWERED = ("OPERATION ENABLED", "QUICK STOP ACTIVE", "FAULT REACTION ACTIVE")  # the power stage is on
_EMCY_FOLLOWING_ERROR = 0x8611
# SocketCAN error classes (linux/can/error.h) after which frames may be lost.
_CAN_ERR_BUSOFF, _CAN_ERR_RESTARTED = 0x0040, 0x0100
_NMT_OPERATIONAL, _NMT_BOOTUP = 5, 0
_SDO_NO_OBJECT, _SDO_NO_SUBINDEX = 0x06020000, 0x06090011  # CiA 301 abort codes: the drive lacks it


@runtime_checkable
class Axis(Protocol):
    """The rotary axis as the scan controller sees it (angles in degrees)."""

    def home(self) -> None: ...
    def move_to(self, theta_deg: float) -> float: ...
    def stop(self) -> None: ...
    @property
    def state(self) -> str: ...
    def close(self) -> None: ...


# canopen 2.4's SDO failures: an abort by the drive (with its CiA 301 code, named in str()) and no answer.
_SDO_ERRORS = (canopen.SdoAbortedError, canopen.SdoCommunicationError)


def _sdo_text(exc: Exception) -> str:
    """An SDO failure for a message: the abort code with its CiA 301 name (canopen's table holds all
    of CiA 301's), or said to be the drive maker's own."""
    if isinstance(exc, canopen.SdoAbortedError) and exc.code not in canopen.SdoAbortedError.CODES:
        return f"{exc} (not a CiA 301 abort code: see the drive's manual)"
    return str(exc)


class AxisStatus(NamedTuple):
    """One status TPDO: receive sequence number, statusword, mode display, position actual (drive units)."""

    seq: int
    statusword: int
    mode: int
    position_counts: int


class ProbeLatch(NamedTuple):
    """One rising edge of touch probe input 1 as the drive latched it.

    ``position_deg``: the position actual value at the edge; ``count``: the
    drive's edge counter (0x60D5, 16 bit); ``missed``: edges the drive counted
    before this one whose latches never reached us (a lost PDO, or two edges
    closer than the drive sends its latches).
    """

    count: int
    position_deg: float
    missed: int


# 0x60B8: probe 1 enabled (bit 0), continuous (bit 1), source probe input 1 (bits 2-3 = 00), rising edge (bit 4)
_PROBE_CONTINUOUS_RISING = 0x0013
_PROBE_STORED_RISING = 0x0002  # 0x60B9 bit 1


class _BusWatch(can.Listener):
    """Error frames and receive-thread failures, seen on the network's notifier."""

    def __init__(self, axis: "CanopenAxis"):
        self._axis = axis

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._axis._on_error_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._axis._trip(BusError(f"CAN receive failed: {exc}"))


class CanopenAxis:
    """The rotary axis on a connected ``canopen.Network`` (which it then owns).

    States: ``"disabled"`` (power stage off or not homed), ``"homing"``,
    ``"moving"``, ``"ready"`` (homed, enabled, standing), ``"fault"`` (an
    error is latched: :meth:`reset`, then :meth:`home`), ``"closed"``.
    Operations run one at a time; :meth:`stop` may be called from any thread.
    """

    def __init__(self, network: canopen.Network, profile: DriveProfile):
        self.profile = profile
        self.network = network
        self.node = BaseNode402(profile.node_id, str(profile.eds_path))
        # The library's timeouts are class attributes; the profile sets them per axis.
        self.node.TIMEOUT_SWITCH_STATE_FINAL = profile.state_timeout_s
        self.node.TIMEOUT_SWITCH_STATE_SINGLE = min(0.4, profile.state_timeout_s)
        self.node.TIMEOUT_SWITCH_OP_MODE = profile.mode_timeout_s
        self.node.TIMEOUT_RESET_FAULT = profile.state_timeout_s
        self.node.TIMEOUT_CHECK_TPDO = max(0.2, 5 * profile.status_event_timer_ms / 1000.0)
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = profile.sdo_timeout_s
        self.node.sdo.MAX_RETRIES = 1  # one try per call: _sdo_transfer retries, after a quiet time

        self._cond = threading.Condition()
        self._op_lock = threading.Lock()
        self._status: AxisStatus | None = None
        self._fault: AxisError | None = None
        self._fault_reported = False
        self._last_emcy: int | None = None
        self.warnings: list[str] = []  # EMCY messages the drive sent (warnings, and the cause of a fault)
        self._activity = "idle"
        self._homed = False
        self._abort = False
        self._closed = False
        self._resetting = False
        self._booted = threading.Event()
        self.units: DriveUnits | None = None  # the drive's units, known after the bring-up
        self.status_transmission: str | None = None  # "event", "sync" or "poll" once the drive is up
        self._sdo_lock = threading.Lock()  # SDO transfers: the status poll and the worker thread share one client
        self._poll_stop = threading.Event()
        self._poller: threading.Thread | None = None
        self._rebooted = False  # a boot-up seen since the bring-up: the status is from before it
        self._hb_clock = SilenceClock(profile.heartbeat_timeout_ms / 1000.0,
                                      min(0.05, profile.heartbeat_timeout_ms / 4000.0))
        self._hb_armed = False
        self._hb_operational = False
        self._master_heartbeat = None  # our heartbeat, which the drive watches (0x1016)
        self._probe_count: int | None = None  # the drive's edge counter at the last latch (None: not armed)
        self._latches: list[ProbeLatch] = []

        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        if network.notifier is not None:
            network.notifier.add_listener(_BusWatch(self))
        self._watchdog_stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="axis-watchdog", daemon=True)
        try:
            self._bring_up()
        except BaseException:
            self._shutdown()
            raise
        self._watchdog.start()

    # ------------------------------------------------------------------ public interface
    @property
    def state(self) -> str:
        if self._closed:
            return "closed"
        if self._fault is not None:
            return "fault"
        if self._activity != "idle":
            return self._activity
        st = self._status
        return "ready" if self._homed and st and self._state_name(st) == "OPERATION ENABLED" \
            else "disabled"

    @property
    def position_deg(self) -> float | None:
        """The last reported position actual, deg (None before the first status)."""
        st = self._status
        return None if st is None or self.units is None else self.units.to_deg(st.position_counts)

    @property
    def fault(self) -> AxisError | None:
        """The latched error, if any."""
        return self._fault

    def home(self) -> None:
        """Run the profile's homing method; afterwards reported 0 is index mark + offset."""
        with self._operation("homing"):
            self._homed = False
            self._set_mode("HOMING")
            self._enable()
            seq = self._latest_seq()
            attained = _SW_TARGET_REACHED | _SW_BIT12
            # A drive may still report its last homing as attained when this one starts (CiA 402 does
            # not say when the bits clear): then "attained" counts only after it was seen to drop.
            stale = self._status is not None and self._status.statusword & attained == attained
            self._controlword(_CW_ENABLE | _CW_NEW_SETPOINT)
            if stale:
                began = self._wait(lambda s: s.seq > seq and (s.statusword & attained != attained
                                                              or s.statusword & _SW_BIT13),
                                   self.profile.state_timeout_s, moving=True)
                if began is None:
                    raise HomingTimeout(f"homing (method {self.profile.homing_method}) did not start within "
                                        f"{self.profile.state_timeout_s} s: the drive still reports the last "
                                        "homing as attained")
                seq = began.seq - 1
            st = self._wait(lambda s: s.seq > seq and (
                s.statusword & attained == attained or s.statusword & _SW_BIT13),
                self.profile.homing_timeout_s, moving=True)
            if st is None:
                raise HomingTimeout(f"homing (method {self.profile.homing_method}) not done "
                                    f"after {self.profile.homing_timeout_s} s")
            if st.statusword & _SW_BIT13:
                raise HomingFailed(f"drive reports a homing error (statusword 0x{st.statusword:04X})")
            # homing() and our start leave bit 4 set: clear it, or the first
            # profile-position set-point has no rising edge.
            self._controlword(_CW_ENABLE)
            self._set_mode("PROFILED POSITION")
            self._homed = True

    def move_to(self, theta_deg: float) -> float:
        """Move to ``theta_deg`` (absolute, after homing); return the measured angle, deg."""
        p = self.profile
        with self._operation("moving"):
            if not self._homed:
                raise NotHomed("move_to before home()")
            st = self._status
            if st is None or self._state_name(st) != "OPERATION ENABLED":
                self._enable()
            u = self.units
            target = u.position(theta_deg)
            if not -2**31 <= target < 2**31:
                raise ValueError(f"theta_deg {theta_deg} is beyond the drive's 32-bit position range")
            planned = move_time_s(theta_deg - u.to_deg(self._status.position_counts),
                                  p.velocity_deg_s, p.acceleration_deg_s2, p.deceleration_deg_s2)
            # Handshake: the previous set-point's acknowledge must be low, else a
            # late status still carrying it would pass for this move's.
            if self._wait(lambda s: not s.statusword & _SW_BIT12, p.state_timeout_s,
                          moving=True) is None:
                raise TargetNotReached("drive still acknowledges the previous set-point")
            # The target travels in the frame of the new set-point edge (RPDO1): sent in a frame of its
            # own it may reach the drive after the edge (CAN sends the lower COB-ID first, drives apply
            # their RPDOs in number order) and the drive takes the last target.
            self.node.rpdo_pointers[0x607A].raw = target
            seq = self._latest_seq()
            self._controlword(_CW_ENABLE | _CW_NEW_SETPOINT)
            ack = self._wait(lambda s: s.seq > seq and s.statusword & _SW_BIT12,
                             p.state_timeout_s, moving=True)
            if ack is None:
                raise TargetNotReached(f"drive did not acknowledge the set-point {theta_deg:.4f} deg")
            self._controlword(_CW_ENABLE)
            # CiA 402 profile position: "target reached" falls for the new set-point, then rises when it
            # is reached. Some drives clear it a cycle after the acknowledge: a bit 10 still set in the
            # acknowledging status is the last move's, unless this move goes nowhere (no fall to see).
            start = ack.seq
            window = u.position(p.in_position_window_deg)
            if ack.statusword & _SW_TARGET_REACHED and abs(ack.position_counts - target) > window:
                fell = self._wait(lambda s: s.seq > ack.seq and (not s.statusword & _SW_TARGET_REACHED
                                                                 or s.statusword & _SW_BIT13),
                                  p.state_timeout_s, moving=True)
                if fell is None:
                    raise TargetNotReached(f"drive still reports the last target reached after acknowledging "
                                           f"{theta_deg:.4f} deg")
                start = fell.seq
            done = self._wait(lambda s: s.seq >= start and
                              s.statusword & (_SW_TARGET_REACHED | _SW_BIT13),
                              planned + p.settle_timeout_s, moving=True)
            if done is None:
                where = u.to_deg(self._status.position_counts)
                raise TargetNotReached(f"target {theta_deg:.4f} deg not reached within "
                                       f"{planned + p.settle_timeout_s:.3f} s (at {where:.4f} deg)")
            if done.statusword & _SW_BIT13:
                raise FollowingError(f"following error on the way to {theta_deg:.4f} deg",
                                     self._last_emcy or _EMCY_FOLLOWING_ERROR)
            measured = u.to_deg(done.position_counts)
            # The drive judges its window in whole counts on its own readings; the
            # reading it reports with bit 10 is one more sample, so allow twice the
            # window: beyond that the drive has not done the move we asked for.
            if abs(done.position_counts - target) > 2 * window:
                raise TargetNotReached(f"drive reports target reached at {measured:.4f} deg, "
                                       f"outside twice the window around {theta_deg:.4f} deg")
            return measured

    def arm_touch_probe(self) -> None:
        """Latch the position at every rising edge of touch probe input 1, from now on.

        For scanning on the fly: the head's trigger output is wired to the
        drive's probe input 1 (``deploy/``), so each frame's angle is where the
        axis was when the cameras were triggered, not when the status was read.
        Maps TPDO2 to 0x60B9 (status), 0x60BA (latched position) and 0x60D5
        (edge counter), event-driven (the drive sends it at each latch), and
        sets 0x60B8 to continuous rising-edge latching. Latches arrive in
        :meth:`touch_probe_latches`. A drive without the touch probe refuses
        with :class:`ConfigurationError`. A :meth:`reset` disarms it.
        """
        node = self.node
        self._sdo_write(0x60B8, 0, 0)  # off first: the stored bits clear, a new counting starts
        latches = node.tpdo[2]
        latches.clear()
        for index in (0x60B9, 0x60BA, 0x60D5):
            latches.add_variable(index)
        latches.cob_id = latches.predefined_cob_id
        latches.trans_type, latches.event_timer = 255, None  # on change only: each latch once
        latches.enabled = True
        latches.callbacks.clear()
        self._save_pdos("drive refused TPDO2 for the touch probe", latches.save)
        count = self._sdo_read(0x60D5)
        with self._cond:
            self._probe_count, self._latches = count, []
        latches.add_callback(self._on_probe)
        self._sdo_write(0x60B8, 0, _PROBE_CONTINUOUS_RISING)

    def touch_probe_latches(self) -> list[ProbeLatch]:
        """The latches arrived since the last call, in edge order (empty when none or not armed)."""
        with self._cond:
            out, self._latches = self._latches, []
        return out

    def disarm_touch_probe(self) -> None:
        """Stop latching (0x60B8 = 0); latches not yet taken stay in :meth:`touch_probe_latches`."""
        self._sdo_write(0x60B8, 0, 0)
        with self._cond:
            self._probe_count = None

    def stop(self) -> None:
        """Quick stop (the drive ramps down, then disables); a running move raises MoveAborted.

        Returns once the drive reports its power stage off (or after the profile's
        state timeout, logged): the controller reports a fault as safe only then."""
        if self._closed:
            return
        with self._cond:
            self._abort = self._activity in ("homing", "moving")
            self._cond.notify_all()
        self._quick_stop()
        if self._status is None or self._rebooted:
            return  # no state reported since the drive (re)started: its power stage is off
        if self._wait(lambda s: self._state_name(s) not in _POWERED, self.profile.state_timeout_s,
                      supervised=False) is None:
            log.error("quick stop: the drive still reports %s after %g s", self._state_name(self._status),
                      self.profile.state_timeout_s)

    def reset(self) -> None:
        """Acknowledge a latched fault: re-initialise communication, reset the drive's fault.

        The axis is then ``"disabled"`` and not homed.
        """
        with self._op_lock:
            self._homed = False
            self._resetting = True
            try:
                self._clear_fault()
                self._bring_up()
                if self._state_name(self._status) in ("FAULT", "FAULT REACTION ACTIVE"):
                    self._controlword(State402.CW_DISABLE_VOLTAGE)  # fault reset needs an edge
                    self._library(setattr, self.node, "state", "SWITCH ON DISABLED")
                self._clear_fault()  # the quick stop the supervision sent meanwhile
            except AxisError as exc:
                self._fail(exc)
            finally:
                self._resetting = False

    def close(self) -> None:
        """Disable the drive, stop supervision and release the bus (idempotent)."""
        if self._closed:
            return
        with self._cond:
            self._hb_armed = False  # leaving OPERATIONAL is intended now
        try:
            if self._state_name(self._status) in ("OPERATION ENABLED", "QUICK STOP ACTIVE"):
                self.stop()  # ramp down rather than drop the power stage in motion
            self._controlword(State402.CW_DISABLE_VOLTAGE)
            self._sdo_write(0x1016, 1, 0)  # an orderly end is no lost controller
            self._send(setattr, self.node.nmt, "state", "PRE-OPERATIONAL")
        except AxisError as exc:
            log.warning("axis close: drive not disabled cleanly: %s", exc)
        except Exception:  # whatever the drive or a library did: the bus and the threads are released anyway
            log.exception("axis close: drive not disabled cleanly")
        finally:
            self._shutdown()

    def __enter__(self) -> "CanopenAxis":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ bring-up
    def _bring_up(self) -> None:
        p, node = self.profile, self.node
        self._hb_armed = self._hb_operational = False
        self._stop_status()
        self._booted.clear()
        self._rebooted = False
        self._send(setattr, node.nmt, "state", "RESET COMMUNICATION")
        if not self._booted.wait(p.boot_timeout_s):
            raise BootTimeout(f"drive node {p.node_id} sent no boot-up within {p.boot_timeout_s} s")
        device_type = self._sdo_read(0x1000)
        if device_type & 0xFFFF != 402:
            raise ConfigurationError(f"node {p.node_id} is not a CiA 402 drive "
                                     f"(device type 0x{device_type:08X})")
        self.units = u = self._drive_units()
        c, v = u.position, u.velocity
        for name in ("in_position_window_deg", "following_error_window_deg"):
            if c(getattr(p, name)) < 1:
                raise ConfigurationError(f"{name} = {getattr(p, name)} is less than one drive position unit "
                                         f"({u.to_deg(1):.6g} deg, {u.source})")
        for index, sub, value in (
            (0x605A, 0, 2),  # quick stop: ramp down, then SWITCH ON DISABLED (brake holds)
            (0x6081, 0, v(p.velocity_deg_s)),
            (0x6083, 0, c(p.acceleration_deg_s2)),
            (0x6084, 0, c(p.deceleration_deg_s2)),
            (0x6085, 0, c(p.quick_stop_deceleration_deg_s2)),
            (0x6065, 0, c(p.following_error_window_deg)),
            (0x6066, 0, p.following_error_timeout_ms),
            (0x6067, 0, c(p.in_position_window_deg)),
            (0x6068, 0, p.in_position_time_ms),
            (0x6098, 0, p.homing_method),
            (0x607C, 0, c(p.homing_offset_deg)),
            (0x6099, 1, v(p.homing_velocity_deg_s)),
            (0x6099, 2, v(p.homing_velocity_deg_s)),
            (0x609A, 0, c(p.homing_acceleration_deg_s2)),
        ):
            self._sdo_write(index, sub, value)
        self._map_pdos()
        # A status sent before the drive saw RESET COMMUNICATION may have been
        # received meanwhile; only statuses of the new mapping count.
        with self._cond:
            self._status = None
        self._sdo_write(0x1017, 0, p.heartbeat_period_ms)
        if self._master_heartbeat is None:
            self._master_heartbeat = self._send(
                self.network.send_periodic, 0x700 + p.master_node_id, [_NMT_OPERATIONAL],
                p.master_heartbeat_period_ms / 1000.0)
        # The drive's own safe state if this controller dies: FAULT without our heartbeat.
        self._sdo_write(0x1016, 1, p.master_node_id << 16 | p.master_heartbeat_timeout_ms)
        self._start_status()
        with self._cond:
            self._hb_clock.heard(time.monotonic())
            self._hb_armed = True

    def _start_status(self) -> None:
        """Configure how the status reaches us, start the drive (NMT OPERATIONAL), see it arrive.

        In the profile's order ("auto": event, sync, poll): a way the drive refuses (an SDO
        abort), stores otherwise than written (read back), or does not keep to (the status stops
        after NMT start) is left for the next, in PRE-OPERATIONAL again."""
        p, node = self.profile, self.node
        modes = ("event", "sync", "poll") if p.status_transmission == "auto" else (p.status_transmission,)
        failures = []
        for mode in modes:
            try:
                self._configure_status(mode)
            except ConfigurationError as exc:
                failures.append(f"{mode}: {exc}")
                continue
            with self._cond:
                self._status = None
            self._send(setattr, node.nmt, "state", "OPERATIONAL")
            if mode == "sync":
                self._send(node.network.sync.start, p.status_event_timer_ms / 1000.0)
            elif mode == "poll":
                self._start_poller()
            if self._status_flows():
                self.status_transmission = mode
                log.info("node %d: status %s every %d ms", p.node_id, mode, p.status_event_timer_ms)
                return
            failures.append(f"{mode}: no status every {p.status_event_timer_ms} ms after NMT start")
            self._stop_status()
            self._send(setattr, node.nmt, "state", "PRE-OPERATIONAL")
        raise ConfigurationError(f"no status from node {p.node_id}: " + "; ".join(failures))

    def _configure_status(self, mode: str) -> None:
        """TPDO1's transmission for ``mode``, written and read back (poll: TPDO1 off, one trial poll)."""
        p, status = self.profile, self.node.tpdo[1]
        event = mode == "event"
        # 255: event-driven, the device profile's events (CiA 402: on change) and the timer; 1: every SYNC
        status.trans_type = {"event": 255, "sync": 1}.get(mode)
        status.event_timer = p.status_event_timer_ms if event else None
        # No inhibit time asked for: 0x1800:03 is not written (a drive may not have it).
        status.inhibit_time = round(p.status_inhibit_time_ms * 10) if event and p.status_inhibit_time_ms else None
        status.enabled = mode != "poll"
        try:
            self._save_pdos("drive refused TPDO1's transmission", status.save)
        finally:
            status.enabled = True  # our side: the library's helpers find the status in TPDO1 in every mode
        if mode == "poll":
            try:
                self._poll_once()
            except _SDO_ERRORS as exc:
                raise ConfigurationError(f"reading the status by SDO failed: {_sdo_text(exc)}") from None
            return
        expected = ((2, status.trans_type), (3, status.inhibit_time), (5, status.event_timer))
        for sub, value in ((sub, value) for sub, value in expected if value is not None):
            stored = self._sdo_read(0x1800, sub)
            if stored != value:
                raise ConfigurationError(f"drive stores 0x1800:{sub:02X} = {stored} after {value} was written")

    def _status_flows(self) -> bool:
        """Three statuses after NMT start, each within five periods (or the state timeout): with the drive
        standing nothing changes, so they come from the timer, the SYNC or the poll."""
        p = self.profile
        gap_s = max(p.state_timeout_s, 5 * p.status_event_timer_ms / 1000.0)
        return all(self._wait(lambda s, n=n: s.seq >= n, gap_s, supervised=False) is not None for n in range(3))

    def _poll_once(self) -> None:
        """Read the status objects by SDO (with retries) and hand them to TPDO1 as if the drive had sent it."""
        status = self.node.tpdo[1]
        values = self._sdo_transfer(lambda: [self.node.sdo[var.index].raw for var in status])
        for var, value in zip(status, values):
            var.raw = value
        status.on_message(status.cob_id, bytearray(status.data), time.monotonic())

    def _start_poller(self) -> None:
        self._poll_stop.clear()
        self._poller = threading.Thread(target=self._poll, name="axis-status-poll", daemon=True)
        self._poller.start()

    def _poll(self) -> None:
        """SDO polling of the status (a drive that sends its status neither on a timer nor at SYNC)."""
        while not self._poll_stop.wait(self.profile.status_event_timer_ms / 1000.0):
            try:
                self._poll_once()
            except (*_SDO_ERRORS, can.CanError) as exc:
                self._trip(BusError(f"status poll failed: {_sdo_text(exc)}"))
                return

    def _stop_status(self) -> None:
        """End our SYNC and our poll (whichever runs)."""
        self.network.sync.stop()
        self._poll_stop.set()
        if self._poller is not None and self._poller is not threading.current_thread():
            self._poller.join(2.0)
        self._poller = None

    def _drive_units(self) -> DriveUnits:
        """The drive's units from its factor group where it has one, else the profile's counts."""
        try:
            units = resolve_units(self._sdo_optional, self.profile.counts_per_rev)
        except UnitsError as exc:
            raise ConfigurationError(str(exc)) from None
        log.info("node %d units: %.6g per deg (%s)", self.profile.node_id, units.per_deg, units.source)
        return units

    def _sdo_optional(self, index: int, sub: int) -> int | None:
        """An UNSIGNED32 the EDS need not list; None where the drive has no such object."""
        try:
            data = self._sdo_transfer(self.node.sdo.upload, index, sub)
        except canopen.SdoAbortedError as exc:
            if exc.code in (_SDO_NO_OBJECT, _SDO_NO_SUBINDEX):
                return None
            raise ConfigurationError(f"reading 0x{index:04X}:{sub:02X} failed: {_sdo_text(exc)}") from None
        except canopen.SdoCommunicationError as exc:
            raise ConfigurationError(f"reading 0x{index:04X}:{sub:02X} failed: {exc}") from None
        return int.from_bytes(data[:4], "little")

    def _map_pdos(self) -> None:
        """Our mapping: RPDO1 controlword+mode+target, TPDO1 status+mode+position (velocity by SDO)."""
        node, p = self.node, self.profile
        for maps in (node.rpdo.map, node.tpdo.map):
            for pdo_map in maps.values():
                pdo_map.clear()
                pdo_map.enabled = False
                pdo_map.cob_id = pdo_map.predefined_cob_id
                pdo_map.trans_type = None  # the drive's own for the PDOs we leave off
                pdo_map.callbacks.clear()  # re-mapping after reset() must not stack callbacks
        self._probe_count = None  # the touch probe's TPDO2 is off again: arm_touch_probe anew
        layout = ((node.rpdo[1], (0x6040, 0x6060, 0x607A)), (node.tpdo[1], (0x6041, 0x6061, 0x6064)))
        for pdo_map, objects in layout:
            for index in objects:
                pdo_map.add_variable(index)
        node.rpdo[1].enabled, node.rpdo[1].trans_type = True, 255  # acted on at once (no SYNC)
        status = node.tpdo[1]  # mapped while off; its transmission is _start_status's
        self._save_pdos("drive refused the PDO mapping", node.rpdo.save, node.tpdo.save)
        # The library sees a periodic TPDO (timer, SYNC or our poll): its helpers then
        # wait for the next status instead of reading by SDO.
        status.period = p.status_event_timer_ms / 1000.0
        status.enabled = True  # our side, for the library's helpers; the drive's TPDO1 is still off
        node.tpdo_values.clear()
        node.tpdo_pointers.clear()
        node.rpdo_pointers.clear()
        node.setup_402_state_machine(read_pdos=False)
        try:
            # The library reads the supported modes (0x6502) once, inside its mode switch, where an SDO
            # failure is only logged: read them here, with our retries and errors.
            self._sdo_transfer(node.is_op_mode_supported, "PROFILED POSITION")
        except _SDO_ERRORS as exc:
            raise ConfigurationError(f"reading 0x6502:00 failed: {_sdo_text(exc)}") from None
        status.add_callback(self._on_status)

    # ------------------------------------------------------------------ callbacks (notifier thread)
    def _on_status(self, pdo_map) -> None:
        v = self.node.tpdo_values
        with self._cond:
            seq = 0 if self._status is None else self._status.seq + 1
            st = AxisStatus(seq, v[0x6041], v[0x6061], v[0x6064])
            self._status = st
            self._cond.notify_all()
        name = self._state_name(st)
        if name in ("FAULT", "FAULT REACTION ACTIVE") and not self._resetting:
            code = self._last_emcy
            cls = FollowingError if code == _EMCY_FOLLOWING_ERROR else DriveFault
            self._trip(cls(f"drive in {name} (statusword 0x{st.statusword:04X})", code))

    def _on_probe(self, pdo_map) -> None:
        """TPDO2: a latch, unless it repeats the last one (same counter) or holds no stored edge."""
        status, count = pdo_map[0x60B9].raw, pdo_map[0x60D5].raw
        with self._cond:
            if self._probe_count is None or not status & _PROBE_STORED_RISING or self.units is None:
                return
            new = (count - self._probe_count) & 0xFFFF
            if new == 0:
                return
            self._probe_count = count
            self._latches.append(ProbeLatch(count, self.units.to_deg(pdo_map[0x60BA].raw), new - 1))
            self._cond.notify_all()

    def _on_emcy(self, entry) -> None:
        # An EMCY reports an error condition, not whether the drive stopped for it: many drives send
        # warnings (temperature, supply) and go on. The CiA 402 state machine says which it is: a fault
        # takes the drive to FAULT REACTION ACTIVE / FAULT, which the next status shows (_on_status trips
        # with this code then); anything else is a warning, logged and kept in ``warnings``.
        if entry.code & 0xFF00 == 0:
            return  # error reset
        self._last_emcy = entry.code
        text = f"drive EMCY 0x{entry.code:04X} ({entry.get_desc() or 'no description'}), error register " \
               f"0x{entry.register:02X}"
        self.warnings.append(text)
        log.warning("%s", text)

    def _on_heartbeat(self, nmt_state: int) -> None:
        if nmt_state == _NMT_BOOTUP:
            self._booted.set()
        with self._cond:
            self._hb_clock.heard(time.monotonic())
            armed, was_op = self._hb_armed, self._hb_operational
            if armed and nmt_state == _NMT_OPERATIONAL:
                self._hb_operational = True
            if armed and nmt_state == _NMT_BOOTUP:
                # A boot-up we did not ask for: the drive restarted, its power stage is off (CiA 402
                # starts in SWITCH ON DISABLED) and the last status we have is from before.
                self._rebooted = True
        if armed and nmt_state == _NMT_BOOTUP:
            self._trip(DriveFault(f"drive node {self.profile.node_id} rebooted (boot-up message): "
                                  "reset() re-initialises it, then home()"))
        elif armed and was_op and nmt_state != _NMT_OPERATIONAL:
            self._trip(DriveFault(f"drive left NMT OPERATIONAL (heartbeat state {nmt_state})"))

    def _on_error_frame(self, msg: can.Message) -> None:
        if msg.arbitration_id & (_CAN_ERR_BUSOFF | _CAN_ERR_RESTARTED):
            self._trip(BusError(f"CAN controller bus-off/restart (error class 0x{msg.arbitration_id:X})"))
        else:
            log.warning("CAN error frame 0x%X %s", msg.arbitration_id, bytes(msg.data).hex())

    def _watch(self) -> None:
        """Heartbeat watchdog: the library records heartbeats but never times them out."""
        while not self._watchdog_stop.wait(self._hb_clock.step_s):
            with self._cond:
                silent = self._hb_armed and self._hb_clock.check(time.monotonic())
            if silent:
                self._trip(HeartbeatLost(f"no heartbeat from node {self.profile.node_id} "
                                         f"for {self.profile.heartbeat_timeout_ms} ms"))
            exc = self.network.notifier.exception if self.network.notifier else None
            if exc is not None:
                self._trip(BusError(f"CAN receive thread died: {exc}"))

    def _trip(self, error: AxisError) -> None:
        """Latch the first error, wake any waiter, quick-stop the drive."""
        with self._cond:
            first = self._fault is None
            if first:
                self._fault, self._fault_reported = error, False
                self._hb_armed = False
            self._cond.notify_all()
        if first:
            log.error("axis fault: %s", error)
            self._quick_stop()

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _state_name(st: AxisStatus | None) -> str:
        if st is None:
            return "UNKNOWN"
        for name, (mask, bits) in State402.SW_MASK.items():
            if st.statusword & mask == bits:
                return name
        return "UNKNOWN"

    @contextlib.contextmanager
    def _operation(self, activity: str):
        """One operation at a time; any axis error stops the drive and is latched."""
        with self._op_lock:
            self._begin(activity)
            try:
                yield
            except AxisError as exc:
                self._fail(exc)
            finally:
                self._activity = "idle"

    def _begin(self, activity: str) -> None:
        if self._closed:
            raise AxisError("axis is closed")
        with self._cond:
            fault, reported = self._fault, self._fault_reported
            self._fault_reported = True
            self._abort = False
            if fault is None:
                self._activity = activity
        if fault is not None:
            # The first caller after a fault gets the cause itself (an EMCY in
            # idle has not been raised to anyone yet); later ones AxisFaulted.
            raise AxisFaulted(fault) if reported else copy.copy(fault)

    def _check_fault(self) -> None:
        """Raise the latched error (after library calls, which do not look at supervision)."""
        with self._cond:
            if self._fault is not None:
                self._fault_reported = True
                raise copy.copy(self._fault)

    def _clear_fault(self) -> None:
        with self._cond:
            self._fault, self._fault_reported, self._last_emcy = None, False, None

    def _fail(self, exc: AxisError) -> None:
        """Stop the drive, latch ``exc`` and re-raise it (a user abort or a refused call only re-raise)."""
        if isinstance(exc, (MoveAborted, NotHomed)):
            raise exc
        if isinstance(exc, DriveFault) and exc.emcy_code is None:
            exc = type(exc)(str(exc), self._error_code())
        with self._cond:
            if self._fault is None:
                self._fault = exc
            self._fault_reported = True
        self._quick_stop()
        raise exc

    def _error_code(self) -> int | None:
        """The drive's 0x603F error code by SDO (worker thread only: the reply comes via the notifier)."""
        try:
            return self._sdo_transfer(getattr, self.node.sdo[0x603F], "raw") or None
        except (*_SDO_ERRORS, can.CanError):
            return None

    def _wait(self, pred, timeout_s: float, moving: bool = False,
              supervised: bool = True) -> AxisStatus | None:
        """Wait for a status satisfying ``pred``; raise a latched fault or an abort at once.

        The timeout is counted like the heartbeat's silence, in wake-ups of at
        most one watchdog period: after a stall of this process the drive's
        answer may still be queued, and must be read before time is up."""
        clock = SilenceClock(timeout_s, min(self._hb_clock.step_s, timeout_s))
        clock.heard(time.monotonic())
        with self._cond:
            while True:
                if supervised:
                    self._check_fault()
                if moving and self._abort:
                    raise MoveAborted("stopped by stop()")
                st = self._status
                if st is not None and pred(st):
                    return st
                if moving and st is not None and self._state_name(st) != "OPERATION ENABLED":
                    raise DriveFault(f"drive left OPERATION ENABLED during the move "
                                     f"({self._state_name(st)})", self._last_emcy)
                if clock.check(time.monotonic()):
                    return None
                self._cond.wait(min(clock.step_s, timeout_s - clock.silent_s))

    def _latest_seq(self) -> int:
        with self._cond:
            return -1 if self._status is None else self._status.seq

    def _enable(self) -> None:
        try:
            self._library(setattr, self.node, "state", "OPERATION ENABLED")
            self._check_fault()
            # The library looked at its own copy of the statusword: wait until ours agrees.
            if self._wait(lambda s: self._state_name(s) == "OPERATION ENABLED",
                          self.profile.state_timeout_s) is None:
                raise EnableFailed("drive did not report OPERATION ENABLED")
        except EnableFailed:
            self._controlword(State402.CW_DISABLE_VOLTAGE)
            raise

    def _set_mode(self, mode: str) -> None:
        """Set the mode and read it back: the library only logs an unconfirmed switch."""
        try:
            self._library(setattr, self.node, "op_mode", mode, error=ModeNotConfirmed)
            actual = self._library(getattr, self.node, "op_mode", error=ModeNotConfirmed)
        except KeyError as exc:
            raise ModeNotConfirmed(f"drive reports an unknown mode {exc} after request {mode}") from None
        self._check_fault()
        if actual != mode:
            raise ModeNotConfirmed(f"drive did not confirm mode {mode} (reports {actual})")

    def _library(self, fn, *args, error: type[AxisError] = EnableFailed):
        """Call into BaseNode402, mapping its exceptions to ours."""
        try:
            return fn(*args)
        except (RuntimeError, ValueError) as exc:
            raise error(f"{exc} (drive in {self._state_name(self._status)})") from None
        except TypeError as exc:
            raise ConfigurationError(str(exc)) from None
        except _SDO_ERRORS as exc:
            raise BusError(f"SDO failed: {_sdo_text(exc)}") from None
        except can.CanError as exc:
            raise BusError(f"CAN send failed: {exc}") from None

    def _controlword(self, value: int) -> None:
        self._send(setattr, self.node, "controlword", value)

    def _quick_stop(self) -> None:
        try:
            self._controlword(State402.CW_QUICK_STOP)
        except AxisError as exc:
            log.error("quick stop not sent: %s", exc)

    def _send(self, fn, *args):
        try:
            return fn(*args)
        except can.CanError as exc:
            raise BusError(f"CAN send failed: {exc}") from None
        except RuntimeError as exc:  # "Not connected to CAN bus"
            raise BusError(str(exc)) from None

    def _sdo_transfer(self, fn, *args):
        """One SDO transfer (or a library call made of them), tried 1 + ``sdo_retries`` times.

        A try that got no answer, or an answer that does not fit the request, is repeated after
        a quiet ``sdo_timeout_s``: a late answer to it arrives meanwhile and is discarded when the
        next request starts (canopen's own retry sends at once, and a late answer to the first try
        may then be taken for the answer to a later request). An abort is the drive's answer: no retry.
        """
        p = self.profile
        for attempt in range(p.sdo_retries + 1):
            try:
                with self._sdo_lock:
                    return fn(*args)
            except canopen.SdoCommunicationError as exc:
                if attempt == p.sdo_retries:
                    raise canopen.SdoCommunicationError(
                        f"{exc} ({p.sdo_retries + 1} tries of {p.sdo_timeout_s} s)") from None
                log.warning("SDO try %d of %d: %s", attempt + 1, p.sdo_retries + 1, exc)
                time.sleep(p.sdo_timeout_s)

    def _save_pdos(self, refused: str, *saves) -> None:
        """PDO configuration written (each of ``saves``, a library save); an abort is ``refused``."""
        try:
            for save in saves:
                self._sdo_transfer(save)
        except _SDO_ERRORS as exc:
            raise ConfigurationError(f"{refused}: {_sdo_text(exc)}") from None
        except can.CanError as exc:
            raise BusError(f"CAN send failed: {exc}") from None

    def _sdo_read(self, index: int, sub: int = 0):
        obj = self.node.sdo[index]
        try:
            return self._sdo_transfer(getattr, obj[sub] if sub else obj, "raw")
        except _SDO_ERRORS as exc:
            raise ConfigurationError(f"reading 0x{index:04X}:{sub:02X} failed: {_sdo_text(exc)}") from None

    def _sdo_write(self, index: int, sub: int, value: int) -> None:
        obj = self.node.sdo[index]
        try:
            self._sdo_transfer(setattr, obj[sub] if sub else obj, "raw", value)
        except _SDO_ERRORS as exc:
            raise ConfigurationError(f"drive refused 0x{index:04X}:{sub:02X} = {value}: "
                                     f"{_sdo_text(exc)}") from None

    def _shutdown(self) -> None:
        self._closed = True
        self._stop_status()
        self._watchdog_stop.set()
        if self._watchdog.is_alive():
            self._watchdog.join(2.0)
        if self._master_heartbeat is not None:
            self._master_heartbeat.stop()
        try:
            self.network.disconnect()
        except (can.CanError, OSError) as exc:
            log.warning("axis close: %s", exc)


def open_axis(profile: DriveProfile, interface: str = "socketcan", channel: str = "can0",
              **bus_kwargs) -> CanopenAxis:
    """Connect a python-can bus and bring the drive up; the axis owns the bus.

    ``interface="virtual"`` with the channel of a running
    :class:`~machine_interface.axis.sim.SimulatedDrive` runs the same code
    against the twin.
    """
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.1  # the notifier thread stops within this on close
    try:
        network.connect(interface=interface, channel=channel, **bus_kwargs)
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"cannot open CAN {interface}:{channel}: {exc}") from None
    return CanopenAxis(network, profile)
