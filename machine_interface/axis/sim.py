"""The rotary axis drive's twin: a CiA 402 servo drive on a python-can bus.

A ``canopen.LocalNode`` serves the drive's object dictionary (the same EDS the
driver uses) over SDO and NMT. What the library leaves to the device is done
here: received RPDOs are copied into the dictionary, TPDOs are filled from the
live model and sent on change of the statusword and on their event timer (or at
SYNC, for the synchronous transmission types 1..240), the
heartbeat follows the NMT state, and RESET COMMUNICATION answers with a
boot-up message.

Behind the dictionary sits the drive: the CiA 402 state machine, profile
position and homing modes, a trajectory generator (velocity/acceleration
limits from the dictionary) and a position loop driving a second-order shaft
model with imperfect feed-forward, so there is following error, settling and
encoder noise. The shaft starts at a seeded arbitrary angle; physical 0 is the
encoder's index mark. Faults are injected with :meth:`SimulatedDrive.inject`.

Positions inside are encoder counts; ``true_position_deg`` is the physical
shaft angle for the optical twin.
"""
from __future__ import annotations

import math
import random
import struct
import threading
import time
from dataclasses import dataclass

import canopen

from .motion import Trajectory, ramp_to_velocity, trapezoid
from .profile import DriveProfile
from ..silence import SilenceClock

__all__ = ["SimulatedDrive", "MoveRecord", "FAULTS"]


# Statusword of each CiA 402 state (bit 9 "remote" is added always).
_SW = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0031,
    "SWITCHED ON": 0x0033,
    "OPERATION ENABLED": 0x0037,
    "QUICK STOP ACTIVE": 0x0017,
    "FAULT REACTION ACTIVE": 0x001F,
    "FAULT": 0x0008,
}
_POWERED = ("OPERATION ENABLED", "QUICK STOP ACTIVE", "FAULT REACTION ACTIVE")
_SW_REMOTE, _SW_TARGET_REACHED, _SW_BIT12, _SW_BIT13 = 0x0200, 0x0400, 0x1000, 0x2000
_MODE_PP, _MODE_HOMING = 1, 6
# Objects in the drive's position units (accelerations: per s^2) and in its velocity units.
_POSITION_OBJECTS = frozenset((0x607A, 0x607C, 0x6065, 0x6067, 0x6083, 0x6084, 0x6085, 0x609A))
_VELOCITY_OBJECTS = frozenset((0x6081, 0x6099))

# EMCY codes (CiA 301/402) used by the model and the injected faults.
EMCY_OVERCURRENT = 0x2310
EMCY_TEMPERATURE = 0x4310
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_HEARTBEAT = 0x8130  # heartbeat of the consumed node (the controller) lost
_ERROR_REGISTER = {0x2: 0x03, 0x4: 0x09, 0x8: 0x21}  # by the code's first digit

FAULTS = ("fault_mid_move", "fault_now", "heartbeat_lost", "refuse_enable",
          "mode_not_confirmed", "no_index", "stall", "encoder_jump", "slow_settle", "sdo_abort",
          "stale_homing_attained", "late_target_reached_clear", "emcy_warning", "sdo_drop", "sdo_late",
          "rpdo_in_cycle", "tpdo_event_timer", "tpdo_types", "probe_pdo_lost")


def _ratio(pair) -> float:
    return pair[0] / pair[1]


@dataclass
class MoveRecord:
    """Timing of one profile-position move as the drive saw it (``time.monotonic`` s)."""

    target_counts: int
    accepted_s: float
    planned_s: float  # duration of the planned trajectory
    reached_s: float | None = None


class SimulatedDrive:
    """CiA 402 drive twin on ``interface``/``channel`` (python-can ``virtual`` by default).

    ``seed`` fixes the start angle and the encoder noise. Model options (keyword
    only): ``start_deg`` (physical start angle, seeded if None),
    ``bandwidth_hz`` and ``damping`` of the position loop, ``feedforward``
    (fraction of the demand acceleration fed forward), ``peak_accel_deg_s2``
    (what the motor's peak torque gives the shaft), ``noise_counts``
    (encoder noise, 1 sigma), ``tick_s`` (control cycle), ``factor_group``
    (a drive with the CiA 402 factor group, see :meth:`_factor_group`). Any other keyword
    is a fault of :data:`FAULTS` injected at start, with ``True`` or a dict of
    its options as value.
    """

    def __init__(self, channel: str, profile: DriveProfile, seed: int = 0, *,
                 interface: str = "virtual", start_deg: float | None = None,
                 bandwidth_hz: float = 40.0, damping: float = 0.9, feedforward: float = 0.9,
                 peak_accel_deg_s2: float = 50000.0, noise_counts: float = 0.5,
                 tick_s: float = 0.001, factor_group: dict | None = None, **fault_options):
        self.profile = profile
        fg = factor_group or {}
        # Internal counts (the motor encoder's) per axis revolution, and per unit of the dictionary's
        # positions (_k) and velocities (_k_velocity); 1 without a factor group.
        counts_per_rev = fg.get("increments", profile.counts_per_rev) * _ratio(fg.get("gear", (1, 1)))
        self._k = counts_per_rev / _ratio(fg.get("feed", (counts_per_rev, 1)))
        self._k_velocity = self._k / (60.0 if fg.get("per_minute") else 1.0) * 10.0 ** fg.get("velocity_prefix", 0)
        self._counts_per_rev = counts_per_rev
        self._rng = random.Random(seed)
        self._bus_args = dict(interface=interface, channel=channel)
        self._omega = 2.0 * math.pi * bandwidth_hz
        self._damping = damping
        self._feedforward = feedforward
        self._peak_accel = peak_accel_deg_s2 * counts_per_rev / 360.0
        self._noise = noise_counts
        self._tick_s = tick_s
        self._cpd = counts_per_rev / 360.0
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

        # Physical shaft (counts from the index mark) and encoder reading = x + offset.
        start = self._rng.uniform(0.0, 360.0) if start_deg is None else start_deg
        self._x = start * self._cpd
        self._enc_offset = -self._x  # an incremental encoder reads 0 at power-up
        self._power_up_state()
        self._faults: dict[str, dict] = {}
        self._settle_factor = 1.0
        self.moves: list[MoveRecord] = []

        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.05  # quick, clean shutdown of the notifier thread
        self.node = canopen.LocalNode(profile.node_id, str(profile.eds_path))
        self.network.add_node(self.node)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        for rpdo in self.node.rpdo.map.values():
            rpdo.add_callback(self._on_rpdo)
        self.network.subscribe(0, self._on_nmt)  # after NmtSlave's own handler
        # SDO requests pass through here first (the variants that answer late or not at all).
        self.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        self.network.subscribe(self.node.sdo.rx_cobid, self._on_sdo_request)
        self._sdo_requests = 0  # upload/download requests received
        self._sync_count = 0
        self.network.subscribe(0x80, self._on_sync)
        self._sdo_timers: list[threading.Timer] = []
        self._tpdo_sent: dict[int, float] = {}
        # (COB-ID, silence clock) per 0x1016:1. The twin runs in the controller's
        # process, so it counts silence as the controller does (SilenceClock): a
        # stall of the process is not a lost controller, as it is not for a
        # drive's own timer.
        self._consumer: tuple[int, SilenceClock] | None = None
        self._consumer_live = False  # monitoring starts with the first heartbeat
        self._in_pdo = False
        self._cw_pending: int | None = None
        self._rpdo_inbox: list[tuple[int, list]] = []  # (COB-ID, entries) not applied yet (a variant)

        if factor_group is not None:
            self._factor_group(**factor_group)
        for name, options in fault_options.items():
            self.inject(name, **(options if isinstance(options, dict) else {}))

    def _factor_group(self, gear=(1, 1), feed=None, increments=None, per_minute=False,
                      velocity_prefix=0, si_units=True) -> None:
        """The CiA 402 factor group in the dictionary: gear ratio 0x6091 (motor : shaft revolutions),
        feed constant 0x6092 (position units : shaft revolutions, if ``feed``), with ``si_units`` the SI
        units 0x60A8 (increments, 0xB5) and 0x60A9 (that per second or, ``per_minute``, per minute;
        prefix 10^``velocity_prefix``); ``increments`` per motor revolution inside."""
        od = self.node.object_dictionary
        objects = [(0x6091, "Gear ratio", gear)] + ([(0x6092, "Feed constant", feed)] if feed else [])
        for index, name, (first, second) in objects:
            record = canopen.objectdictionary.ODRecord(name, index)
            for sub, value in ((0, 2), (1, first), (2, second)):
                var = canopen.objectdictionary.ODVariable(f"{name} {sub}", index, sub)
                var.data_type = canopen.objectdictionary.UNSIGNED8 if sub == 0 else canopen.objectdictionary.UNSIGNED32
                var.access_type = "ro" if sub == 0 else "rw"
                var.default = value
                record.add_member(var)
            od.add_object(record)
        if si_units:
            time_unit = 0x47 if per_minute else 0x03
            for index, name, value in ((0x60A8, "SI unit position", 0x00B50000),
                                       (0x60A9, "SI unit velocity", (velocity_prefix & 0xFF) << 24
                                        | 0xB5 << 16 | time_unit << 8)):
                var = canopen.objectdictionary.ODVariable(name, index, 0)
                var.data_type, var.access_type, var.default = canopen.objectdictionary.UNSIGNED32, "rw", value
                od.add_object(var)

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "SimulatedDrive":
        """Connect to the bus, send the boot-up message and start the control loop."""
        self.network.connect(**self._bus_args)
        self._t_last = time.monotonic()
        with self._lock:
            self._boot()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-drive", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the control loop, the heartbeat and the notifier; release the bus."""
        self._stop.set()
        self._wake.set()
        for timer in self._sdo_timers:
            timer.cancel()
            timer.join(1.0)
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self.network.bus is not None:
            self.node.nmt.stop_heartbeat()
            self.network.disconnect()

    def __enter__(self) -> "SimulatedDrive":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ observation
    @property
    def true_position_deg(self) -> float:
        """The physical shaft angle, deg (unwrapped; 0 is the index mark)."""
        with self._lock:
            return self._x / self._cpd

    @property
    def state(self) -> str:
        """The CiA 402 state of the modelled drive."""
        with self._lock:
            return self._state

    @property
    def power_on(self) -> bool:
        with self._lock:
            return self._state in _POWERED

    # ------------------------------------------------------------------ faults
    def inject(self, fault: str, **kw) -> None:
        """Arm a fault (see :data:`FAULTS`).

        - ``fault_mid_move(code=0x2310, after_s=None)``: FAULT with EMCY ``code``
          ``after_s`` into the next move (half its planned time if None).
        - ``fault_now(code=0x4310)``: FAULT with EMCY now (idle or not).
        - ``heartbeat_lost(now=False)``: the heartbeat stops half-way through
          the next move (or now); PDOs and SDOs still work.
        - ``refuse_enable()``: ENABLE OPERATION is ignored (as with STO active).
        - ``mode_not_confirmed()``: 0x6061 stops following 0x6060.
        - ``no_index()``: homing never sees the index mark.
        - ``stall(short_deg=0.5)``: the next move's shaft blocks ``short_deg`` before the target.
        - ``encoder_jump(deg=5.0, after_s=None)``: the reading jumps by ``deg`` in the next move.
        - ``slow_settle(factor=20.0)``: the position loop is ``factor`` times slower from now on.
        - ``stale_homing_attained(delay_s=0.05)``: bits 10 and 12 keep reporting the last homing
          as attained in homing mode, and a new homing starts (and clears them) only ``delay_s``
          after the start edge (CiA 402 leaves open when the bits clear).
        - ``emcy_warning(code=0x4210)``: an EMCY now that reports a warning (the drive goes on:
          no fault reaction, the state machine stays where it is).
        - ``late_target_reached_clear(delay_s=0.003)``: the status that acknowledges a set-point
          (bit 12) still has "target reached" (bit 10) from the last move; it drops ``delay_s`` later.
        - ``rpdo_in_cycle()``: received RPDOs are applied by the next control cycle, those received
          since the last one in PDO number order (RPDO1 before RPDO2, whatever came first), as drives
          that process their PDOs in a cyclic task do.
        - ``tpdo_event_timer(mode="abort", code=0x06090030)``: a drive without an event timer:
          a write of a TPDO's event timer (0x18xx:05) is aborted with ``code``; or, with
          ``mode="ignore"``, accepted (it reads back) but the TPDO is sent only on change (and once
          when the drive starts).
        - ``tpdo_types(allowed=range(1, 241), code=0x06090030)``: a TPDO transmission type
          (0x18xx:02) outside ``allowed`` is aborted with ``code`` (the default: synchronous only,
          the drive needs SYNC; ``(252, 253)``: RTR only).
        - ``sdo_drop(count=1)``: the first ``count`` SDO requests (upload or download initiations,
          counted from the twin's start) get no answer, as if lost on a loaded bus.
        - ``sdo_late(delay_s=0.4, count=inf)``: the first ``count`` SDO requests are answered
          ``delay_s`` late (a drive busy with something else).
        - ``probe_pdo_lost(count=1)``: the next ``count`` touch probe latches are stored and counted
          but their TPDO never reaches the bus (lost frames).
        - ``sdo_abort(index, code=0x06090030, access="write")``: every SDO ``access`` ("read" or
          "write") of object ``index`` is aborted with the CiA 301 abort ``code`` (a drive that
          does not have, or does not accept, that object or value).
        """
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")
        with self._lock:
            if fault == "fault_now":
                self._fault(kw.get("code", EMCY_TEMPERATURE))
            elif fault == "emcy_warning":
                if self.network.bus is not None:
                    self.node.emcy.send(kw.get("code", 0x4210), 0x09)  # generic + temperature bits
            elif fault == "heartbeat_lost" and kw.get("now"):
                self.node.nmt.stop_heartbeat()
            elif fault == "slow_settle":
                self._settle_factor = float(kw.get("factor", 20.0))
            else:
                self._faults[fault] = kw

    # ------------------------------------------------------------------ NMT and PDO wiring
    def _boot(self) -> None:
        self.node.nmt.send_command(0x81)  # INITIALISING: sends the boot-up message
        self.node.nmt.send_command(0x80)  # PRE-OPERATIONAL: heartbeat per 0x1017

    def _on_nmt(self, can_id, data, timestamp) -> None:
        cmd, node_id = struct.unpack_from("BB", data)
        if node_id not in (0, self.profile.node_id):
            return
        with self._lock:
            if self._state == "OPERATION ENABLED" and self.node.nmt.state != "OPERATIONAL":
                self._quick_stop()  # PDO communication ends: stop safely (0x6007 reaction)
            if cmd in (0x81, 0x82):  # reset node / reset communication
                self._reset(application=cmd == 0x81)
            elif self.node.nmt.state == "OPERATIONAL":
                # PDO configuration is read when the node starts, as a device does.
                self.node.tpdo.read()
                self.node.rpdo.read()
                self._tpdo_sent.clear()

    def _reset(self, application: bool) -> None:
        """NMT reset: communication only, or the application too (as at power-up); then boot-up."""
        self.node.nmt.stop_heartbeat()
        self._consume_heartbeat(0)
        keep = (lambda i: False) if application else (lambda i: i >= 0x2000)
        self.node.data_store = {i: v for i, v in self.node.data_store.items() if keep(i)}
        if application:
            self._enc_offset = -self._x
            self._power_up_state()
        self._boot()

    def reboot(self) -> None:
        """The drive restarts by itself (supply dip, watchdog, firmware): power stage off, state
        and dictionary as at power-up, boot-up message, PRE-OPERATIONAL."""
        with self._lock:
            self._reset(application=True)  # no last status: the power-up state holds the shaft still

    def _on_rpdo(self, pdo_map) -> None:
        if self.node.nmt.state != "OPERATIONAL":
            return
        entries = [(var.index, var.subindex, bytes(var.get_data())) for var in pdo_map]
        with self._lock:
            if "rpdo_in_cycle" in self._faults:
                self._rpdo_inbox.append((pdo_map.cob_id, entries))  # applied by the control cycle
            else:
                self._apply_rpdo(entries)
        self._wake.set()

    def _apply_rpdo(self, entries) -> None:
        # The library does not copy RPDOs into the dictionary; the device must.
        self._in_pdo = True
        try:
            for index, subindex, data in entries:
                self.node.set_data(index, subindex, data)
        finally:
            self._in_pdo = False
        if self._cw_pending is not None:
            cw, self._cw_pending = self._cw_pending, None
            self._controlword(cw)

    def _apply_rpdo_inbox(self) -> None:
        """The variant's cycle: the RPDOs received since the last one, in PDO number order."""
        inbox, self._rpdo_inbox = sorted(self._rpdo_inbox, key=lambda item: item[0]), []
        for _, entries in inbox:
            self._apply_rpdo(entries)

    def _on_sdo_request(self, can_id, data, timestamp) -> None:
        if data[0] >> 5 in (1, 2):  # initiate download / upload: a new transfer (not a segment, not an abort)
            self._sdo_requests += 1
        n = self._sdo_requests
        drop, late = self._faults.get("sdo_drop"), self._faults.get("sdo_late")
        if drop is not None and n <= drop.get("count", 1):
            return
        if late is not None and n <= late.get("count", math.inf):
            timer = threading.Timer(late.get("delay_s", 0.4), self.node.sdo.on_request, (can_id, data, timestamp))
            timer.daemon = True
            self._sdo_timers.append(timer)
            timer.start()
            return
        self.node.sdo.on_request(can_id, data, timestamp)

    def _tpdo_parameter_refused(self, subindex: int, value: int) -> None:
        """The TPDO variants: an event timer (sub 5) or a transmission type (sub 2) this drive lacks."""
        timer, types = self._faults.get("tpdo_event_timer"), self._faults.get("tpdo_types")
        if subindex == 5 and value and timer is not None and timer.get("mode", "abort") == "abort":
            raise canopen.SdoAbortedError(timer.get("code", 0x06090030))
        if subindex == 2 and types is not None and value not in types.get("allowed", range(1, 241)):
            raise canopen.SdoAbortedError(types.get("code", 0x06090030))

    def _on_sync(self, can_id, data, timestamp) -> None:
        """SYNC: each synchronous TPDO (transmission type n in 1..240) goes out at every n-th SYNC."""
        with self._lock:
            if self.network.bus is None or self.node.nmt.state != "OPERATIONAL":
                return
            self._sync_count += 1
            for tpdo in self.node.tpdo.map.values():
                if tpdo.enabled and 1 <= (tpdo.trans_type or 0) <= 240 and self._sync_count % tpdo.trans_type == 0:
                    self._send_tpdo(tpdo)

    def _send_tpdo(self, tpdo) -> None:
        for var in tpdo:
            value = self._live_value(var.index)
            var.raw = value if value is not None else self.node.sdo[var.index].raw
        tpdo.transmit()

    def _sdo_refused(self, index: int, access: str) -> None:
        abort = self._faults.get("sdo_abort")
        if abort and abort.get("index") == index and abort.get("access", "write") == access:
            raise canopen.SdoAbortedError(abort.get("code", 0x06090030))

    def _on_write(self, index, subindex, od, data) -> None:
        self._sdo_refused(index, "write")
        if 0x1800 <= index <= 0x1803:
            self._tpdo_parameter_refused(subindex, od.decode_raw(data))
        with self._lock:
            if 0x1800 <= index <= 0x1803 or 0x1A00 <= index <= 0x1A03:
                self._pdo_config_changed = True  # a TPDO re-mapped in OPERATIONAL applies from its next event
            if index == 0x60B8:
                self._probe_function(od.decode_raw(data))
            elif index == 0x6040:
                value = od.decode_raw(data)
                if self._in_pdo:
                    self._cw_pending = value  # after the whole PDO is stored
                else:
                    self._controlword(value)
            elif index == 0x1016:
                self._consume_heartbeat(od.decode_raw(data))
            elif index == 0x6060 and "mode_not_confirmed" not in self._faults:
                mode = od.decode_raw(data)
                if mode != self._mode:
                    self._mode = mode
                    self._bits &= ~(_SW_BIT12 | _SW_BIT13)  # their meaning is the mode's
                    if mode == _MODE_HOMING and self._homed_before and "stale_homing_attained" in self._faults:
                        self._bits |= _SW_TARGET_REACHED | _SW_BIT12  # the last homing's "attained"
                    self._transmit(force=True)

    def _consume_heartbeat(self, entry: int) -> None:
        """0x1016:1 = node id << 16 | time ms; 0 ends the monitoring."""
        node_id, time_ms = entry >> 16 & 0x7F, entry & 0xFFFF
        if self._consumer is not None:
            self.network.unsubscribe(self._consumer[0], self._on_consumed_heartbeat)
        self._consumer, self._consumer_live = None, False
        if node_id and time_ms:
            self._consumer = (0x700 + node_id, SilenceClock(time_ms / 1000.0, min(0.05, time_ms / 1000.0)))
            self.network.subscribe(0x700 + node_id, self._on_consumed_heartbeat)

    def _on_consumed_heartbeat(self, can_id, data, timestamp) -> None:
        with self._lock:
            if self._consumer is not None:
                self._consumer[1].heard(time.monotonic())
                self._consumer_live = True

    def _on_read(self, index, subindex, od):
        self._sdo_refused(index, "read")
        with self._lock:
            return self._live_value(index)

    def _live_value(self, index: int):
        if index == 0x6041:
            return self._statusword()
        if index == 0x6061:
            return self._mode
        if index == 0x6064:
            return round((self._enc() + self._rng.gauss(0.0, self._noise)) / self._k)
        if index == 0x6062:
            return round(self._pd / self._k)
        if index == 0x60F4:
            return round((self._pd - self._enc()) / self._k)
        if index == 0x603F:
            return self._error_code
        if index in self._probe:
            return self._probe[index]
        if index == 0x1001:
            return self._error_register
        return None

    def _transmit(self, now: float | None = None, force: bool = False, probe: bool = False) -> None:
        """Send each event-driven TPDO on ``force`` (a status change) or when its timer is due;
        one mapping a touch probe's latched position only on ``probe`` (a new latch: its change)."""
        if self.network.bus is None or self.node.nmt.state != "OPERATIONAL":
            return
        now = time.monotonic() if now is None else now
        if self._pdo_config_changed:
            self._pdo_config_changed = False
            self.node.tpdo.read()
        for no, tpdo in self.node.tpdo.map.items():
            if not tpdo.enabled or tpdo.trans_type not in (254, 255):
                continue
            if any(var.index in (0x60BA, 0x60BB) for var in tpdo) != probe:
                continue
            timer_s = self._event_timer_s(no, tpdo)
            due = timer_s > 0 and now - self._tpdo_sent.get(no, -math.inf) >= timer_s
            if not (force or due or probe):
                continue
            self._send_tpdo(tpdo)
            self._tpdo_sent[no] = now

    def _event_timer_s(self, no: int, tpdo) -> float:
        if "tpdo_event_timer" in self._faults and no in self._tpdo_sent:
            return 0.0  # the variant that accepts a timer and ignores it: on change only (once at start)
        return (tpdo.event_timer or 0) / 1000.0

    def _next_tpdo_due(self, now: float) -> float:
        due = math.inf
        for no, tpdo in self.node.tpdo.map.items():
            if tpdo.enabled and tpdo.trans_type in (254, 255) and self._event_timer_s(no, tpdo):
                due = min(due, self._tpdo_sent.get(no, now) + self._event_timer_s(no, tpdo))
        return due

    # ------------------------------------------------------------------ touch probe 1
    def probe_input(self, level: bool) -> None:
        """The level of the drive's touch probe input 1 (wired to the head's trigger output).

        With 0x60B8 bit 0 (enable) and its source probe input 1 (bits 2-3 = 00),
        a rising edge with bit 4 latches the position actual value at that
        instant into 0x60BA, sets 0x60B9 bit 1 and counts in 0x60D5; a falling
        edge with bit 5 latches into 0x60BB and sets bit 2. In first-event mode
        (bit 1 = 0) an edge is latched only while its stored bit is clear; in
        continuous mode (bit 1 = 1) every edge is. Each latch is sent at once in
        the TPDOs that map 0x60BA or 0x60BB.
        """
        with self._lock:
            rising = level and not self._probe_level
            falling = self._probe_level and not level
            self._probe_level = level
            fn, st = self._probe[0x60B8], self._probe[0x60B9]
            if not fn & 0x0001 or fn & 0x000C or not (rising or falling):
                return
            edge_bit, stored_bit, target = (0x0010, 0x0002, 0x60BA) if rising else (0x0020, 0x0004, 0x60BB)
            if not fn & edge_bit or (st & stored_bit and not fn & 0x0002):
                return
            now = time.monotonic()
            self._advance(now)  # the shaft where it is at the edge, not at the last control cycle
            self._probe[target] = round((self._enc() + self._rng.gauss(0.0, self._noise)) / self._k)
            self._probe[0x60B9] = st | stored_bit
            if rising:
                self._probe[0x60D5] = (self._probe[0x60D5] + 1) & 0xFFFF
            lost = self._faults.get("probe_pdo_lost")
            if lost is not None and lost.setdefault("count", 1) > 0:
                lost["count"] -= 1
                return
            self._transmit(now, probe=True)

    def _probe_function(self, fn: int) -> None:
        """0x60B8 written: enabling (bit 0 rising) or re-writing clears the stored values' bits."""
        self._probe[0x60B8] = fn
        self._probe[0x60B9] = 0x0001 if fn & 0x0001 else 0

    # ------------------------------------------------------------------ CiA 402 state machine
    def _power_up_state(self) -> None:
        self._state = "SWITCH ON DISABLED"
        self._xd = 0.0
        self._mode = 0
        self._cw = 0
        self._bits = _SW_TARGET_REACHED  # mode-specific statusword bits 10, 12, 13
        self._error_code = 0
        self._error_register = 0
        self._traj: Trajectory | None = None
        self._traj_t0 = 0.0
        self._pd = self._enc()
        self._vd = self._ad = 0.0
        self._target: int | None = None
        self._move: MoveRecord | None = None
        self._in_window_since: float | None = None
        self._fe_since: float | None = None
        self._homing: str | None = None  # "search", "stopping", "approach" while homing
        self._homing_due: float | None = None  # a start edge taken, the homing not begun yet (a variant)
        self._homed_before = False
        self._tr_clear_due: float | None = None
        self._block: tuple[float, float] | None = None  # (physical counts, direction) of a stall
        self._fault_at: tuple[float, str, dict] | None = None
        # touch probe 1 (0x60B8 function, 0x60B9 status, 0x60BA/0x60BB latched positions, 0x60D5 count)
        self._probe = {0x60B8: 0, 0x60B9: 0, 0x60BA: 0, 0x60BB: 0, 0x60D5: 0}
        self._probe_level = False
        self._pdo_config_changed = False

    def _statusword(self) -> int:
        return _SW[self._state] | _SW_REMOTE | self._bits

    def _set_state(self, state: str) -> None:
        if state == self._state:
            return
        was_powered = self._state in _POWERED
        self._state = state
        if was_powered and state not in _POWERED:
            # Power stage off: the brake holds the shaft, the demand follows the actual.
            self._xd = 0.0
            self._traj = None
            self._homing = None
            self._block = None
            self._pd, self._vd, self._ad = self._enc(), 0.0, 0.0
        if state == "OPERATION ENABLED" and not was_powered:
            self._pd, self._vd, self._ad = self._enc(), 0.0, 0.0
        self._transmit(force=True)

    def _controlword(self, cw: int) -> None:
        # A command acts on the motion as it is now: bring the model up to now
        # first. Otherwise a cycle that ran late (a loaded PC) integrates a new
        # trajectory from before its start, where its ramp extrapolates
        # backwards: a following error no drive would have.
        self._advance(time.monotonic())
        old, self._cw = self._cw, cw
        state = self._state
        if state == "FAULT":
            if cw & 0x80 and not old & 0x80:
                self._error_code = self._error_register = 0
                self.node.emcy.reset()
                self._set_state("SWITCH ON DISABLED")
            return
        if cw & 0x80 or state in ("FAULT REACTION ACTIVE", "NOT READY TO SWITCH ON"):
            return
        disable_voltage = not cw & 0x02
        quick_stop = cw & 0x06 == 0x02
        shutdown = cw & 0x07 == 0x06
        switch_on = cw & 0x0F == 0x07
        enable = cw & 0x0F == 0x0F
        refuse = "refuse_enable" in self._faults
        if disable_voltage:
            self._set_state("SWITCH ON DISABLED")
        elif quick_stop:
            if state == "OPERATION ENABLED":
                self._quick_stop()
            elif state != "QUICK STOP ACTIVE":
                self._set_state("SWITCH ON DISABLED")
        elif shutdown:
            if state != "QUICK STOP ACTIVE":
                self._set_state("READY TO SWITCH ON")
        elif switch_on or enable:
            if state == "READY TO SWITCH ON":
                self._set_state("SWITCHED ON")
                state = "SWITCHED ON"
            elif state == "OPERATION ENABLED" and switch_on:
                self._set_state("SWITCHED ON")
            if enable and state == "SWITCHED ON" and not refuse:
                self._set_state("OPERATION ENABLED")
        if self._state == "OPERATION ENABLED":
            self._mode_bits(cw, old)

    def _mode_bits(self, cw: int, old: int) -> None:
        rising = cw & 0x10 and not old & 0x10
        if self._mode == _MODE_PP:
            if rising and not self._bits & _SW_BIT12:
                self._new_setpoint(cw)
            elif not cw & 0x10 and self._bits & _SW_BIT12:
                self._bits &= ~_SW_BIT12
                self._transmit(force=True)
        elif self._mode == _MODE_HOMING and rising:
            stale = self._faults.get("stale_homing_attained")
            if stale is not None and self._homed_before:
                self._homing_due = time.monotonic() + stale.get("delay_s", 0.05)
            else:
                self._start_homing()

    def _quick_stop(self) -> None:
        self._set_state("QUICK STOP ACTIVE")
        self._stop_ramp()

    def _fault(self, code: int) -> None:
        """Fault reaction: EMCY, quick-stop ramp (FAULT REACTION ACTIVE), then FAULT."""
        if self._state in ("FAULT", "FAULT REACTION ACTIVE"):
            return
        self._error_code = code
        self._error_register = _ERROR_REGISTER.get(code >> 12, 0x01)
        if self.network.bus is not None:
            self.node.emcy.send(code, self._error_register)
        if self._state in _POWERED:
            self._set_state("FAULT REACTION ACTIVE")
            self._stop_ramp()
        else:
            self._set_state("FAULT")

    def _stop_ramp(self) -> None:
        self._homing = None
        self._start_traj(ramp_to_velocity(self._pd, self._vd, 0.0,
                                          self._param(0x6085) or 1.0, hold=False))

    # ------------------------------------------------------------------ modes
    def _param(self, index: int, subindex: int = 0):
        """A dictionary value for the model: positions, velocities and accelerations in internal counts."""
        obj = self.node.sdo[index]
        raw = (obj[subindex] if subindex else obj).raw
        if index in _POSITION_OBJECTS:
            return raw * self._k
        return raw * self._k_velocity if index in _VELOCITY_OBJECTS else raw

    def _start_traj(self, traj: Trajectory, now: float | None = None) -> None:
        self._traj = traj
        self._traj_t0 = time.monotonic() if now is None else now
        self._in_window_since = None

    def _new_setpoint(self, cw: int) -> None:
        # This drive takes no set-point while a trajectory runs (no buffer, no
        # change-immediately): bit 12 stays low and the master's handshake times out.
        if self._traj is not None:
            return
        target = self._param(0x607A)  # absolute (this drive ignores bit 6, relative)
        now = time.monotonic()
        traj = trapezoid(self._pd, target, self._param(0x6081) or 1.0,
                         self._param(0x6083) or 1.0, self._param(0x6084) or 1.0)
        late = self._faults.get("late_target_reached_clear")
        if late is not None:
            self._bits |= _SW_BIT12    # bit 10 of the last move stays in the acknowledging status
            self._tr_clear_due = now + late.get("delay_s", 0.003)
        else:
            self._bits = (self._bits | _SW_BIT12) & ~_SW_TARGET_REACHED
        self._target = target
        self._move = MoveRecord(target, now, traj.duration_s)
        self.moves.append(self._move)
        self._start_traj(traj, now)
        self._arm_move_faults(now, traj.duration_s, target)
        self._transmit(force=True)
        self._wake.set()

    def _arm_move_faults(self, now: float, duration_s: float, target: int) -> None:
        for name in ("fault_mid_move", "heartbeat_lost", "encoder_jump"):
            if name in self._faults:
                kw = self._faults.pop(name)
                after = kw.get("after_s")
                self._fault_at = (now + (duration_s / 2 if after is None else after), name, kw)
        if "stall" in self._faults:
            kw = self._faults.pop("stall")
            short = kw.get("short_deg", 0.5) * self._cpd
            direction = 1.0 if target >= self._pd else -1.0
            self._block = (target - self._enc_offset - direction * short, direction)

    def _start_homing(self) -> None:
        method = self._param(0x6098)
        self._bits &= ~(_SW_TARGET_REACHED | _SW_BIT12 | _SW_BIT13)
        if method in (35, 37):
            self._set_home(self._x)
            self._bits |= _SW_TARGET_REACHED | _SW_BIT12
        elif method in (33, 34):
            speed = self._param(0x6099, 2) or 1.0
            v = speed if method == 34 else -speed
            self._homing = "search"
            self._start_traj(ramp_to_velocity(self._pd, 0.0, v, self._param(0x609A) or 1.0))
        else:
            self._bits |= _SW_BIT13  # homing error: method not supported
        self._transmit(force=True)
        self._wake.set()

    def _set_home(self, x_home: float) -> None:
        self._homed_before = True
        """Re-reference the encoder: the home position reads -home offset (CiA 402)."""
        new_offset = -self._param(0x607C) - x_home
        shift = new_offset - self._enc_offset
        self._enc_offset = new_offset
        self._pd += shift
        if self._traj is not None:
            self._traj = Trajectory(self._traj.p0 + shift, self._traj.v0, self._traj.segments)

    # ------------------------------------------------------------------ control loop
    def _enc(self) -> float:
        return self._x + self._enc_offset

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                self._apply_rpdo_inbox()
                now = time.monotonic()
                if self._consumer_live and self._consumer[1].check(now):
                    self._consumer_live = False
                    self._fault(EMCY_HEARTBEAT)
                self._advance(now)
                self._transmit(now)
                active = self._state in _POWERED
                wait = self._tick_s if active else max(0.0, self._next_tpdo_due(now) - now)
            self._wake.wait(min(wait, 0.05))
            self._wake.clear()

    def _advance(self, now: float) -> None:
        """Integrate the model from the last call to ``now``."""
        dt_total = now - self._t_last
        self._t_last = now
        if self._state not in _POWERED:
            return
        if self._fault_at is not None and now >= self._fault_at[0]:
            self._fire(*self._fault_at[1:])
        omega = self._omega / self._settle_factor
        fe_window, fe_timeout_s = self._param(0x6065), self._param(0x6066) / 1000.0
        steps = max(1, math.ceil(dt_total / 2.5e-4))
        h = dt_total / steps
        x_prev = self._x
        for i in range(steps):
            t = now - dt_total + (i + 1) * h
            if self._traj is not None:
                self._pd, self._vd, self._ad = self._traj.at(t - self._traj_t0)
            err = self._pd - self._enc()
            acc = (self._feedforward * self._ad + omega * omega * err
                   + 2.0 * self._damping * omega * (self._vd - self._xd))
            acc = max(-self._peak_accel, min(self._peak_accel, acc))  # the motor's torque limit
            self._xd += acc * h
            self._x += self._xd * h
            if self._block is not None and self._block[1] * (self._x - self._block[0]) > 0:
                self._x, self._xd = self._block[0], 0.0
            # Following-error monitor, every control cycle as in a drive.
            if abs(err) <= fe_window:
                self._fe_since = None
            elif self._fe_since is None:
                self._fe_since = t
            elif t - self._fe_since >= fe_timeout_s:
                if self._mode == _MODE_PP:
                    self._bits |= _SW_BIT13
                self._fault(EMCY_FOLLOWING_ERROR)
                return
        if self._tr_clear_due is not None and now >= self._tr_clear_due:
            self._tr_clear_due = None
            self._bits &= ~_SW_TARGET_REACHED
            self._transmit(now, force=True)
        if self._homing_due is not None and now >= self._homing_due:
            self._homing_due = None
            self._start_homing()
        if self._homing == "search" and "no_index" not in self._faults:
            self._check_index(x_prev, now)
        self._end_of_trajectory(now)
        self._target_reached(now)

    def _fire(self, name: str, kw: dict) -> None:
        self._fault_at = None
        if name == "fault_mid_move":
            self._fault(kw.get("code", EMCY_OVERCURRENT))
        elif name == "heartbeat_lost":
            self.node.nmt.stop_heartbeat()
        elif name == "encoder_jump":
            self._enc_offset += kw.get("deg", 5.0) * self._cpd

    def _check_index(self, x_prev: float, now: float) -> None:
        rev = self._counts_per_rev
        k_prev, k_now = math.floor(x_prev / rev), math.floor(self._x / rev)
        if k_prev == k_now:
            return
        self._set_home(max(k_prev, k_now) * rev)
        self._homing = "stopping"
        self._start_traj(ramp_to_velocity(self._pd, self._vd, 0.0,
                                          self._param(0x609A) or 1.0, hold=False), now)

    def _end_of_trajectory(self, now: float) -> None:
        traj = self._traj
        if traj is None or now - self._traj_t0 < traj.duration_s:
            return
        self._traj = None
        self._pd, self._vd, _ = traj.at(traj.duration_s)
        self._ad = 0.0
        if self._state == "QUICK STOP ACTIVE":
            if self._param(0x605A) not in (5, 6, 7, 8):
                self._set_state("SWITCH ON DISABLED")
            return
        if self._state == "FAULT REACTION ACTIVE":
            self._set_state("FAULT")
            return
        if self._homing == "stopping":
            self._homing = "approach"
            self._start_traj(trapezoid(self._pd, -self._param(0x607C), self._param(0x6099, 2) or 1.0,
                                       self._param(0x609A) or 1.0, self._param(0x609A) or 1.0), now)
            self._target = -self._param(0x607C)
        elif self._homing == "approach":
            self._homing = None
            self._bits |= _SW_BIT12  # attained; target reached follows when settled
            self._transmit(now, force=True)

    def _target_reached(self, now: float) -> None:
        """Trajectory done and the actual inside the window for the window time: bit 10."""
        enc = self._enc()
        if self._traj is not None or self._target is None or self._state != "OPERATION ENABLED" \
                or self._bits & _SW_TARGET_REACHED or self._homing is not None:
            return
        if self._mode == _MODE_HOMING and not self._bits & _SW_BIT12:
            return
        if abs(enc - self._target) <= self._param(0x6067):
            self._in_window_since = now if self._in_window_since is None else self._in_window_since
            if now - self._in_window_since >= self._param(0x6068) / 1000.0:
                self._bits |= _SW_TARGET_REACHED
                if self._move is not None:
                    self._move.reached_s = now
                    self._move = None
                self._transmit(now, force=True)
        else:
            self._in_window_since = None
