"""Host side of the head MCU protocol: :class:`HeadLink` over pyserial.

One request is outstanding at a time (a lock serialises the caller and the
heartbeat thread). Each request carries a sequence number; it is retransmitted
unchanged on timeout or at once when either side saw a damaged frame, and the
firmware answers a retransmission from its cache without executing it again.
Every request names the head's boot id and every answer carries it: a head
that reset (and so forgot that cache) refuses a request meant for its previous
boot, and the host raises :class:`HeadReset` instead of retrying. So a command
runs exactly once, or the call raises.
"""
from __future__ import annotations

import logging
import random
import struct
import threading
import time
from dataclasses import dataclass

import serial

from .protocol import (
    ILLUMINATION_VERSION, MAX_CHUNK, PROTOCOL_VERSIONS, Cmd, Deframer, ErrorCode, Fault, Frame, FrameError, FrameType, encode_frame,
    has_boot_id, unpack_str,
)

__all__ = [
    "HeadLink", "HeadIdentity", "HeadStatus", "HeadError", "HeadTimeout", "HeadDisconnected",
    "HeadProtocolError", "HeadRefused", "InterlockOpen", "HeadOvertemp", "HeadReset", "ExposureCut",
]

log = logging.getLogger(__name__)

_DAMAGE_GRACE_S = 0.03  # after an undecodable fragment, how long a valid answer may still follow


class HeadError(Exception):
    """Any failure talking to the head."""


class HeadTimeout(HeadError):
    """No valid answer after all retries."""


class HeadDisconnected(HeadError):
    """The serial port went away."""


class HeadProtocolError(HeadError):
    """The firmware speaks no common protocol version or answered nonsense."""


class HeadReset(HeadError):
    """The head booted again (its boot id changed): what it was doing is lost,
    and whether the outstanding request ran is unknown; it was not retried."""

    def __init__(self, cmd: Cmd, old_boot_id: int, new_boot_id: int, sent: bool = True):
        self.cmd, self.old_boot_id, self.new_boot_id = cmd, old_boot_id, new_boot_id
        what = (f"while {cmd.name} was outstanding: whether it ran is unknown, it was not retried" if sent
                else f"since the last request (seen by the heartbeat); {cmd.name} not sent")
        super().__init__(f"head reset (boot id {old_boot_id:08x} -> {new_boot_id:08x}) {what}")


class HeadRefused(HeadError):
    """The firmware answered NAK; ``code`` says why."""

    def __init__(self, cmd: Cmd, code: int, message: str):
        self.cmd, self.message = cmd, message
        try:
            self.code: ErrorCode | int = ErrorCode(code)
        except ValueError:
            self.code = code
        name = getattr(self.code, "name", str(code))
        super().__init__(f"head refused {cmd.name}: {name} ({message})")


class InterlockOpen(HeadRefused):
    """Laser refused because the safety interlock is open."""


class HeadOvertemp(HeadRefused):
    """Laser refused because the head is above its temperature limit."""

    def __init__(self, cmd: Cmd, temperature_c: float, limit_c: float, message: str):
        self.temperature_c, self.limit_c = temperature_c, limit_c
        super().__init__(cmd, ErrorCode.OVERTEMP, f"head at {temperature_c:.2f} C, limit {limit_c:.2f} C; {message}")


class ExposureCut(HeadError):
    """FIRE ended with the strobe lit for less than the exposure asked for."""

    def __init__(self, requested_us: int, given_us: int, cause: Fault | int):
        self.requested_us, self.given_us, self.cause = requested_us, given_us, cause
        name = getattr(cause, "name", str(cause))
        super().__init__(f"exposure cut: strobe lit {given_us} us of {requested_us} us ({name})")


@dataclass(frozen=True)
class HeadIdentity:
    model: str
    serial: str
    hardware_id: str
    firmware_version: tuple[int, int, int]
    protocol_version: int             # negotiated
    firmware_protocols: tuple[int, int]
    watchdog_s: float                 # laser off after this long without host traffic
    max_chunk: int                    # profile bytes per write/read
    boot_id: int                      # changes on every firmware boot


@dataclass(frozen=True)
class HeadStatus:
    interlock_open: bool
    laser_on: bool
    host_alive: bool                  # firmware hears the heartbeat
    temperature_c: float
    laser_hours: float
    last_fault: Fault | int           # a code this host does not know stays its number
    boot_id: int
    uptime_s: float
    triggers: int
    laser_power_pct: float


class HeadLink:
    """The scanner head MCU over a serial port (device path or pyserial URL)."""

    def __init__(self, port: str, baudrate: int = 115200, timeout_s: float = 0.25,
                 heartbeat_period_s: float = 0.1, retries: int = 4):
        self.timeout_s, self.retries = timeout_s, retries
        try:
            self._ser = serial.serial_for_url(port, baudrate=baudrate, timeout=0.01)
        except (serial.SerialException, OSError) as exc:
            raise HeadDisconnected(f"cannot open {port}: {exc}") from None
        self._lock = threading.Lock()
        self._deframer = Deframer()
        self._pending: list[Frame | FrameError] = []
        self._seq = random.getrandbits(16)
        self._version = PROTOCOL_VERSIONS[1]
        self._boot_id: int | None = None           # the head's, learnt from IDENTIFY
        self._unreported_reset: HeadReset | None = None  # a reset the heartbeat saw, for the next caller
        self._closed = threading.Event()
        self._lost: HeadError | None = None
        self._beat: threading.Thread | None = None
        try:
            self.identity = self.identify()
        except BaseException:
            self._ser.close()
            raise
        if heartbeat_period_s > 0:
            if heartbeat_period_s * 2 > self.identity.watchdog_s:
                self._ser.close()
                raise ValueError(f"heartbeat every {heartbeat_period_s} s is too slow for the head's "
                                 f"{self.identity.watchdog_s} s watchdog")
            self._beat = threading.Thread(target=self._heartbeat, args=(heartbeat_period_s,),
                                          name="head-heartbeat", daemon=True)
            self._beat.start()

    # -- commands --------------------------------------------------------------
    def identify(self) -> HeadIdentity:
        """Ask who the head is and negotiate the protocol version."""
        answer = self._exchange(Cmd.IDENTIFY)
        p = answer.payload
        try:
            lo, hi, major, minor, patch, watchdog_ms, chunk, boot_id = struct.unpack_from("<BBBBBHHI", p)
            model, off = unpack_str(p, 13)
            serial_no, off = unpack_str(p, off)
            hwid, _ = unpack_str(p, off)
        except (struct.error, FrameError, IndexError):
            raise HeadProtocolError("malformed IDENTIFY answer") from None
        if not lo <= answer.version <= hi:
            raise HeadProtocolError(f"head answered IDENTIFY in protocol version {answer.version}, outside the "
                                    f"versions {lo}..{hi} it announces")
        if not 1 <= chunk <= MAX_CHUNK:
            raise HeadProtocolError(f"head announces max_chunk {chunk}: a PROFILE_WRITE frame carries 1..{MAX_CHUNK}")
        common = min(hi, PROTOCOL_VERSIONS[1])
        if common < max(lo, PROTOCOL_VERSIONS[0]):
            raise HeadProtocolError(f"head speaks protocol {lo}..{hi}, this host {PROTOCOL_VERSIONS[0]}.."
                                    f"{PROTOCOL_VERSIONS[1]}: no common version")
        self._version = common
        if self._boot_id is not None and boot_id != self._boot_id:
            old, self._boot_id = self._boot_id, boot_id
            raise HeadReset(Cmd.IDENTIFY, old, boot_id)
        self._boot_id = boot_id
        return HeadIdentity(model, serial_no, hwid, (major, minor, patch), common, (lo, hi),
                            watchdog_ms / 1000, chunk, boot_id)

    def laser(self, on: bool, power_pct: float = 100.0, max_on_s: float = 2.0) -> None:
        """Switch the laser (service and alignment); the firmware turns it off
        by itself after ``max_on_s``, on interlock or heartbeat loss. For
        scanning use :meth:`expose`, which lights it only during the exposure."""
        self.request(Cmd.LASER, struct.pack("<BHI", bool(on), _centi_pct(power_pct), round(max_on_s * 1000)))

    def fire(self, camera_mask: int, exposure_us: int, strobe: bool = True, power_pct: float = 100.0,
             illuminate: bool = False) -> int:
        """Arm and fire the camera trigger for ``exposure_us``; with ``strobe`` the
        firmware lights the laser at ``power_pct`` for exactly the exposure, with
        ``illuminate`` its illumination (protocol 3; a head speaking 2 has none:
        :class:`HeadProtocolError` before anything is sent).
        Returns the head's trigger count after the exposure has ended; raises
        :class:`ExposureCut` when the strobe was lit for less than the exposure."""
        if not 0 < camera_mask < 16 or not 0 < exposure_us <= 1_000_000:
            raise ValueError(f"camera_mask {camera_mask} must be 1..15, exposure_us {exposure_us} 1..1e6")
        if illuminate and self._version < ILLUMINATION_VERSION:
            raise HeadProtocolError(f"the head speaks protocol {self._version}, which has no illumination "
                                    f"(FIRE flag illuminate needs version {ILLUMINATION_VERSION})")
        flags = int(bool(strobe)) | int(bool(illuminate)) << 1
        p = self.request(Cmd.FIRE, struct.pack("<BIBH", camera_mask, exposure_us, flags, _centi_pct(power_pct)),
                         extra_wait_s=exposure_us * 1e-6)
        try:  # a newer firmware may append fields
            triggers, given_us, cut = struct.unpack_from("<IIB", p)
        except struct.error:
            raise HeadProtocolError(f"malformed FIRE answer ({len(p)} bytes)") from None
        if cut or given_us != exposure_us:
            raise ExposureCut(exposure_us, given_us, _fault(cut))
        return triggers

    def expose(self, camera_mask: int, exposure_us: int, power_pct: float = 100.0) -> int:
        """The scanning call: trigger the cameras with the laser lit only during
        the exposure; return the head's trigger count. On any failure the laser
        is switched off before raising."""
        try:
            return self.fire(camera_mask, exposure_us, strobe=True, power_pct=power_pct)
        except HeadError:
            self._laser_off_best_effort()
            raise

    def status(self) -> HeadStatus:
        p = self.request(Cmd.STATUS)
        try:  # a newer firmware may append fields: the known prefix is read, the rest ignored
            flags, temp, seconds, fault, boot_id, uptime_ms, triggers, power = struct.unpack_from("<BhIBIIIH", p)
        except struct.error:
            raise HeadProtocolError(f"malformed STATUS answer ({len(p)} bytes)") from None
        return HeadStatus(bool(flags & 1), bool(flags & 2), bool(flags & 4), temp / 100, seconds / 3600,
                          _fault(fault), boot_id, uptime_ms / 1000, triggers, power / 100)

    def close(self) -> None:
        """Laser off first, then stop the heartbeat and release the port."""
        if self._closed.is_set():
            return
        self._laser_off_best_effort()
        self._closed.set()
        if self._beat is not None:
            self._beat.join()
        self._ser.close()

    def __enter__(self) -> "HeadLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- transport -------------------------------------------------------------
    def request(self, cmd: Cmd, payload: bytes = b"", extra_wait_s: float = 0.0) -> bytes:
        """Send one request and return the ACK payload (low level; raises
        :class:`HeadRefused` on NAK, :class:`HeadTimeout` after the retries,
        :class:`HeadReset` when the head booted again, :class:`HeadProtocolError`
        on an answer in another protocol version)."""
        answer = self._exchange(cmd, payload, extra_wait_s)
        if answer.version != self._version:
            raise HeadProtocolError(f"head answered {Cmd(cmd).name} in protocol version {answer.version}, "
                                    f"this link speaks version {self._version}")
        return answer.payload

    def _exchange(self, cmd: Cmd, payload: bytes = b"", extra_wait_s: float = 0.0, background: bool = False) -> Frame:
        cmd = Cmd(cmd)
        with self._lock:
            if self._closed.is_set():
                raise HeadDisconnected("link closed")
            if self._lost is not None:
                raise self._lost
            if self._unreported_reset is not None and not background:
                seen, self._unreported_reset = self._unreported_reset, None
                raise HeadReset(cmd, seen.old_boot_id, seen.new_boot_id, sent=False)
            try:
                return self._attempts(cmd, payload, extra_wait_s)
            except HeadReset as exc:
                if background:
                    self._unreported_reset = exc
                raise

    def _attempts(self, cmd: Cmd, payload: bytes, extra_wait_s: float) -> Frame:
        self._seq = (self._seq + 1) & 0xFFFF
        seq = self._seq
        wire = encode_frame(Frame(self._version, FrameType.REQUEST, seq, cmd, payload, self._boot_id or 0))
        for _ in range(self.retries + 1):
            self._write(wire)
            deadline = time.monotonic() + self.timeout_s + extra_wait_s
            while (item := self._next_frame(deadline)) is not None:
                if isinstance(item, FrameError):
                    # Damage on the line: the answer may have been in it, or may still follow it
                    # (noise before a good frame). Read on a little, then retransmit: one attempt
                    # per grace period however many fragments arrive, not one per fragment.
                    deadline = min(deadline, time.monotonic() + min(self.timeout_s, _DAMAGE_GRACE_S))
                    continue
                if item.type is FrameType.REQUEST:
                    continue  # our own request echoed (a loop-back line): never an answer
                if self._boot_id is not None and has_boot_id(item.version, item.cmd) and item.boot_id != self._boot_id:
                    # any frame of the head's new boot, whatever it answers: the old boot's state is gone
                    old, self._boot_id = self._boot_id, item.boot_id
                    raise HeadReset(cmd, old, item.boot_id)
                if item.type is FrameType.NAK and item.seq == 0 and item.payload[:1] == bytes([ErrorCode.FRAME]):
                    break  # the head saw our request damaged: retransmit now
                if item.seq != seq or item.cmd != cmd:
                    continue  # a late answer to an earlier attempt
                if item.type is FrameType.ACK:
                    return item
                raise _refusal(cmd, item.payload)
        raise HeadTimeout(f"no answer to {cmd.name} after {self.retries + 1} attempts")

    def _write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost = HeadDisconnected(f"serial write failed: {exc}")
            raise self._lost from None

    def _next_frame(self, deadline: float) -> Frame | FrameError | None:
        while not self._pending:
            if time.monotonic() > deadline:
                return None
            try:
                data = self._ser.read(max(1, self._ser.in_waiting))
            except (serial.SerialException, OSError) as exc:
                self._lost = HeadDisconnected(f"serial read failed: {exc}")
                raise self._lost from None
            self._pending += self._deframer.feed(data)
        return self._pending.pop(0)

    def _heartbeat(self, period_s: float) -> None:
        while not self._closed.wait(period_s):
            try:
                self._exchange(Cmd.HEARTBEAT, background=True)
            except HeadDisconnected:
                return
            except HeadError as exc:
                log.warning("head heartbeat failed: %s", exc)

    def _laser_off_best_effort(self) -> None:
        try:
            self.laser(False)
        except HeadError as exc:  # the firmware's own watchdog switches it off
            log.warning("could not switch the laser off (%s); relying on the head's watchdog", exc)


def _refusal(cmd: Cmd, p: bytes) -> HeadRefused:
    """The exception a NAK payload (``code:u8``, the code's detail fields, a UTF-8 message) stands for."""
    if not p:
        raise HeadProtocolError(f"NAK to {cmd.name} without a code")
    code = p[0]
    if code == ErrorCode.OVERTEMP:
        try:
            temp, limit = struct.unpack_from("<hh", p, 1)
        except struct.error:
            raise HeadProtocolError(f"NAK OVERTEMP to {cmd.name} without its temperatures") from None
        return HeadOvertemp(cmd, temp / 100, limit / 100, p[5:].decode("utf-8", "replace"))
    exc_type = InterlockOpen if code == ErrorCode.INTERLOCK else HeadRefused
    return exc_type(cmd, code, p[1:].decode("utf-8", "replace"))


def _fault(code: int) -> Fault | int:
    return Fault(code) if code in Fault._value2member_map_ else code  # a code this host does not know: its number


def _centi_pct(power_pct: float) -> int:
    if not 0.0 <= power_pct <= 100.0:
        raise ValueError(f"laser power {power_pct} % outside 0..100")
    return round(power_pct * 100)
