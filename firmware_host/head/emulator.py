"""Emulated head firmware behind a pseudo-terminal.

The emulator implements the firmware side of ``docs/head_protocol.md`` on the
master end of an ``os.openpty()`` pair; the host opens the slave's device
path with pyserial exactly like ``/dev/ttyACM0``. Its persistent state (A/B
profile and firmware slots, boot record) lives in a file-backed
:class:`~firmware_host.flash.Flash`, so a power cut at any byte can be
followed by a boot from what the file then holds. Losing the supply also
removes the port, as a USB CDC-ACM head leaves the bus; :meth:`power_on` then
:meth:`start` bring it back.

Faults are injected where they happen on a real head: on the wire (flipped,
dropped and duplicated bytes/frames, disconnect), in the MCU (reset), in the
supply (power cut at the n-th flash byte) and at the interlock.
"""
from __future__ import annotations

import logging
import os
import random
import select
import struct
import threading
import time
import tty
from dataclasses import dataclass
from typing import Callable, Mapping

from machine_interface.silence import SilenceClock
from scanner.paths import profiles_dir

from ..dfu.image import check_image, parse_image
from ..dfu.sim import SimDfuDevice
from ..profiles.signing import SignatureError, TrustedKeys, load_public_keys, verify_profile
from ..flash import Flash, FlashStore, Kind, PowerCut, StoreError
from .protocol import (
    ILLUMINATION_VERSION, Cmd, ErrorCode, Fault, Frame, FrameError, FrameType, Deframer, encode_frame, has_boot_id,
    pack_str,
)

__all__ = ["HeadEmulator", "TriggerEvent"]

log = logging.getLogger(__name__)

#: Profile data carried by one PROFILE_WRITE / PROFILE_READ.
DEFAULT_CHUNK = 256


@dataclass(frozen=True)
class TriggerEvent:
    """One camera trigger as the firmware fired it (what the cameras saw)."""

    camera_mask: int
    exposure_us: int
    laser_on: bool
    laser_power_pct: float
    t_monotonic: float
    illuminated: bool = False  # the head's illumination lit for the exposure (protocol 3)


class HeadEmulator:
    """The head MCU firmware, emulated.

    ``seed`` drives the random faults: ``corrupt_rate``, ``drop_rate`` and
    ``duplicate_rate`` are per-frame probabilities applied to both directions.
    Deterministic faults: :meth:`inject`, :meth:`schedule_reset`,
    :meth:`cut_power_after`, :meth:`disconnect`, :attr:`interlock_open`,
    :attr:`temperature_c`.
    """

    def __init__(self, flash_path: str | os.PathLike, seed: int = 0, *,
                 model: str = "SH-2 emulated", serial: str = "EMU-0001",
                 hardware_id: str = "scanhead-r2", firmware_version: tuple[int, int, int] = (1, 0, 0),
                 protocol_versions: tuple[int, int] = (2, 2), watchdog_s: float = 0.5,
                 max_laser_on_s: float = 10.0, max_temperature_c: float = 60.0,
                 trusted_keys: TrustedKeys | None = None,
                 corrupt_rate: float = 0.0, drop_rate: float = 0.0, duplicate_rate: float = 0.0,
                 answer_version: int | None = None, max_chunk: int = DEFAULT_CHUNK, status_extra: bytes = b"",
                 watchdog_cuts_exposure: bool = False, ignore_boot_id: bool = False):
        self.flash = Flash(flash_path, seed=seed)
        self.model, self.serial, self.hardware_id = model, serial, hardware_id
        self.rom_version = firmware_version
        self.protocol_versions = protocol_versions
        self._request_version = protocol_versions[1]
        self.watchdog_s = watchdog_s
        # Variants a firmware written by others may show: answers in another protocol version than the
        # request's, a chunk size beyond what a frame carries, STATUS with fields appended by a newer version.
        self.answer_version = answer_version
        self.max_chunk = max_chunk
        self.status_extra = status_extra
        # A firmware whose watchdog runs on during a FIRE: a strobe longer than the watchdog is cut at it.
        self.watchdog_cuts_exposure = watchdog_cuts_exposure
        # A firmware that runs requests meant for an earlier boot (no BOOT check); its answers still tell.
        self.ignore_boot_id = ignore_boot_id
        self.max_laser_on_s = max_laser_on_s
        self.max_temperature_c = max_temperature_c
        self.trusted_keys = load_public_keys(profiles_dir() / "keys") if trusted_keys is None else trusted_keys
        self.store = FlashStore(self.flash, self._verify)
        self._rates = {"corrupt": corrupt_rate, "drop": drop_rate, "duplicate": duplicate_rate}
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._listeners: list[Callable[[TriggerEvent], None]] = []
        self._injected: dict[str, list[dict]] = {"rx": [], "tx": []}
        self._interlock_open = False
        self._temperature_c = 35.0
        self._laser_seconds = 0.0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master = self._slave = -1
        #: Requests executed since creation as ``(cmd, payload)``; campaigns compare it.
        self.executed: list[tuple[int, bytes]] = []
        self._reset_after: int | None = None
        self._reset_after_cmd: int | None = None
        self._replaced: dict[int, tuple[FrameType, bytes]] = {}
        #: Line faults applied so far, by kind (both directions).
        self.line_faults = {"flip": 0, "drop": 0, "duplicate": 0}
        self._bootloader = False
        #: The head's USB DFU interface (runtime and bootloader), sharing this flash.
        self.usb = SimDfuDevice(self.store, seed=seed, on_bootloader=self._enter_bootloader,
                                on_application=self.reset)
        self._boot(Fault.POWER_ON)

    # -- life cycle ----------------------------------------------------------
    def start(self) -> str:
        """Plug the head in: open a fresh pseudo-terminal, return its device path.
        The firmware keeps running (and its watchdog ticking) until :meth:`stop`."""
        with self._lock:
            if self._master >= 0:
                raise RuntimeError("emulator already connected")
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)  # no echo or line editing: a pty is a tty
            os.set_blocking(self._master, False)
            path = os.ttyname(self._slave)
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._serve, name="head-emulator", daemon=True)
            self._thread.start()
        return path

    def disconnect(self) -> None:
        """Cable pulled: the port disappears, the firmware runs on (its watchdog
        switches the laser off). :meth:`start` plugs it in again."""
        with self._lock:
            if self._master >= 0:
                os.close(self._master)
                os.close(self._slave)
            self._master = self._slave = -1

    def stop(self) -> None:
        """Halt the firmware (laser off) and close the port."""
        with self._lock:
            self._laser_off()
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        self.disconnect()

    def close(self) -> None:
        self.stop()
        self.flash.close()

    def reset(self) -> None:
        """MCU reset: volatile state lost, laser off, boots from flash."""
        with self._lock:
            self._boot(Fault.RESET)

    def schedule_reset(self, after_requests: int) -> None:
        """Reset when the ``after_requests``-th next request arrives (it is lost)."""
        with self._lock:
            self._reset_after = after_requests

    def reset_after_executing(self, cmd: Cmd) -> None:
        """Reset right after the next ``cmd`` request has been executed, before its
        answer leaves (the answer is lost: the command ran, the host cannot know)."""
        with self._lock:
            self._reset_after_cmd = cmd

    def cut_power_after(self, flash_bytes: int) -> None:
        """Cut the supply at the ``flash_bytes``-th next byte written to flash
        (0: now). The laser goes dark and the port disappears."""
        self.flash.cut_power_after(flash_bytes)

    @property
    def powered(self) -> bool:
        return self.flash.powered

    def power_on(self) -> None:
        """Restore the supply after a cut and boot the application from flash;
        :meth:`start` then gives the port's new path."""
        with self._lock:
            self.flash.restore_power()
            self.usb.power_on()
            self._boot(Fault.POWER_ON)

    def _enter_bootloader(self) -> None:
        # DFU detach: the application stops (laser off) until the bootloader resets
        with self._lock:
            self._laser_off()
            self._bootloader = True

    def inject(self, direction: str, *, flip_byte: int | None = None, drop: bool = False,
               duplicate: bool = False, garbage_before: int = 0, noise: bytes = b"") -> None:
        """Fault for the next frame ``"rx"`` (host to head) or ``"tx"``: flip the
        byte at ``flip_byte`` (the delimiter included), drop or duplicate it, or
        put ``garbage_before`` undecodable fragments (a few random bytes and a
        delimiter each: line noise) and then the bytes ``noise`` right before it."""
        with self._lock:
            self._injected[direction].append({"flip": flip_byte, "drop": drop, "duplicate": duplicate,
                                              "garbage": garbage_before, "noise": noise})

    def cancel_injections(self) -> None:
        """Drop injected faults that no frame has consumed yet."""
        with self._lock:
            for pending in self._injected.values():
                pending.clear()

    # -- observable and settable physical state --------------------------------
    @property
    def laser_on(self) -> bool:
        with self._lock:
            return self._laser and self.flash.powered  # no supply, no light

    @property
    def laser_power_pct(self) -> float:
        return self._power_pct

    @property
    def interlock_open(self) -> bool:
        return self._interlock_open

    @interlock_open.setter
    def interlock_open(self, value: bool) -> None:
        with self._lock:
            self._interlock_open = bool(value)
            if value and self._laser:
                self._laser_off(Fault.INTERLOCK_OPENED)

    @property
    def temperature_c(self) -> float:
        return self._temperature_c

    @temperature_c.setter
    def temperature_c(self, value: float) -> None:
        with self._lock:
            self._temperature_c = float(value)
            if value > self.max_temperature_c and self._laser:
                self._laser_off(Fault.OVERTEMP)

    @property
    def firmware_version(self) -> tuple[int, int, int]:
        """Version of the active firmware slot, or the ROM image's if none is valid."""
        data = self.store.active_data(Kind.FIRMWARE)
        return parse_image(data).version if data else self.rom_version

    def add_trigger_listener(self, fn: Callable[[TriggerEvent], None]) -> None:
        """``fn(event)`` is called in the emulator thread during each exposure,
        while the laser is in the state the event reports; keep it short."""
        self._listeners.append(fn)

    # -- firmware ------------------------------------------------------------
    def _boot(self, fault: Fault) -> None:
        self._laser = False
        self._laser_since = self._dark_since = 0.0
        self._power_pct = 100.0
        self._laser_deadline = 0.0
        self._laser_continuous = False
        self._bootloader = False
        self._boot_id = self._rng.getrandbits(32) or 1  # never 0: a request with 0 names no boot
        self._boot_t = time.monotonic()
        self._last_fault = fault
        # Host silence as the controller counts a drive's (SilenceClock): the
        # emulator shares the host's process, and a stall of it is no lost host.
        self._host_clock = SilenceClock(self.watchdog_s, min(0.05, self.watchdog_s))
        self._host_clock.heard(time.monotonic())
        self._host_alive = False
        self._dedupe: tuple[tuple[int, int, bytes], bytes] | None = None
        self._session: dict[Kind, tuple[int, int, int]] = {}
        self._triggers = 0
        self._raw = bytearray()
        self._deframer = Deframer()

    def _verify(self, kind: Kind, data: bytes) -> str | None:
        if kind is Kind.FIRMWARE:
            return check_image(data, self.trusted_keys, self.hardware_id)
        try:
            verify_profile(data, self.trusted_keys)
        except SignatureError as exc:
            return str(exc)
        return None

    def _laser_on_now(self, power_pct: float, max_on_s: float, continuous: bool) -> None:
        if not self._laser:
            self._laser_since = time.monotonic()
        self._laser = True
        self._power_pct = power_pct
        self._laser_continuous = continuous
        self._laser_deadline = time.monotonic() + max_on_s

    def _laser_off(self, fault: Fault | None = None) -> None:
        if self._laser:
            self._dark_since = time.monotonic()
            self._laser_seconds += self._dark_since - self._laser_since
        self._laser = False
        self._laser_continuous = False
        if fault is not None:
            self._last_fault = fault
            log.warning("head emulator: laser off (%s)", fault.name)

    def _tick(self, now: float) -> None:
        if not self.flash.powered:
            self._laser_off()
            self.disconnect()
            return
        if self._host_alive and self._host_clock.check(now):
            self._host_alive = False
            if self._laser:
                self._laser_off(Fault.HEARTBEAT_LOST)
            else:
                self._last_fault = Fault.HEARTBEAT_LOST
        if self._laser and now > self._laser_deadline:
            self._laser_off(Fault.LASER_TIMEOUT)

    def _serve(self) -> None:
        while not self._stop.is_set():
            master = self._master
            if master < 0:
                time.sleep(0.005)
                readable = []
            else:
                try:
                    readable, _, _ = select.select([master], [], [], 0.005)
                except (OSError, ValueError):  # closed by disconnect() meanwhile
                    readable = []
            with self._lock:
                self._tick(time.monotonic())
                if not readable or master != self._master:
                    continue
                try:
                    data = os.read(master, 4096)
                except OSError:
                    continue
                if self._bootloader or not self.flash.powered:
                    continue
                self._raw += data
                del self._raw[:-4096]  # a line of garbage without delimiters is dropped
                while (end := self._raw.find(0)) >= 0:
                    raw = bytes(self._raw[:end + 1])
                    del self._raw[:end + 1]
                    for piece in self._line_faults("rx", raw):
                        for item in self._deframer.feed(piece):
                            self._on_frame(item)
                            if not self.flash.powered:
                                break

    def _line_faults(self, direction: str, raw: bytes) -> list[bytes]:
        fault = self._injected[direction].pop(0) if self._injected[direction] else {}
        r = self._rates
        if fault.get("drop") or self._rng.random() < r["drop"]:
            self.line_faults["drop"] += 1
            return []
        flip = fault.get("flip")
        if flip is None and self._rng.random() < r["corrupt"]:
            flip = self._rng.randrange(len(raw))
        if flip is not None and flip < len(raw):
            self.line_faults["flip"] += 1
            raw = raw[:flip] + bytes([raw[flip] ^ (self._rng.randrange(255) + 1)]) + raw[flip + 1:]
        noise = [bytes(self._rng.randrange(1, 256) for _ in range(self._rng.randrange(1, 9))) + b"\x00"
                 for _ in range(fault.get("garbage", 0))] + [fault.get("noise", b"")]
        if fault.get("duplicate") or self._rng.random() < r["duplicate"]:
            self.line_faults["duplicate"] += 1
            return noise + [raw, raw]
        return noise + [raw]

    def _on_frame(self, item: Frame | FrameError) -> None:
        if isinstance(item, FrameError):
            self._write_raw(encode_frame(Frame(self.protocol_versions[1], FrameType.NAK, 0, 0,
                                               bytes([ErrorCode.FRAME]) + str(item).encode()[:200], self._boot_id)))
            return
        if item.type is not FrameType.REQUEST:
            return
        if self._reset_after is not None:
            self._reset_after -= 1
            if self._reset_after <= 0:
                self._reset_after = None
                self._boot(Fault.RESET)
                return
        self._host_clock.heard(time.monotonic())
        self._host_alive = True
        lo, hi = self.protocol_versions
        version = item.version if lo <= item.version <= hi else hi
        key = (item.seq, item.cmd, item.payload)
        if item.cmd != Cmd.IDENTIFY and not lo <= item.version <= hi:  # IDENTIFY: any version
            self._reply(item, version, ErrorCode.VERSION, f"version {item.version} not in {lo}..{hi}")
            return
        if has_boot_id(item.version, item.cmd) and item.boot_id != self._boot_id and not self.ignore_boot_id:
            # meant for an earlier boot: its retransmission cache is gone, so running it could run it twice
            self._reply(item, version, ErrorCode.BOOT, f"boot id {item.boot_id:08x} is not {self._boot_id:08x}")
            return
        if self._dedupe is not None and self._dedupe[0] == key:
            self._write_raw(self._dedupe[1])  # retransmission: answer again, do not execute again
            return
        try:
            self._request_version = item.version  # what a payload's reserved bits mean depends on it
            payload = self._execute(Cmd(item.cmd), item.payload)
        except PowerCut:
            self._laser_off()
            self.disconnect()
            log.warning("head emulator: power cut during a flash write")
            return
        except _Nak as nak:
            self._reply(item, version, nak.code, nak.message, nak.detail)
            return
        except (ValueError, struct.error):  # unknown Cmd value, short or long payload
            code = ErrorCode.UNKNOWN_CMD if item.cmd not in Cmd._value2member_map_ else ErrorCode.BAD_ARG
            self._reply(item, version, code, "bad request")
            return
        if self._reset_after_cmd == item.cmd:
            self._reset_after_cmd = None
            self._boot(Fault.RESET)
            return
        self._reply(item, version, None, payload)

    def _reply(self, req: Frame, version: int, code: ErrorCode | None, payload, detail: bytes = b"") -> None:
        if self.answer_version is not None:
            version = self.answer_version
        if req.cmd in self._replaced:
            ftype, body = self._replaced[req.cmd]
            frame = Frame(version, ftype, req.seq, req.cmd, body, self._boot_id)
        elif code is None:
            frame = Frame(version, FrameType.ACK, req.seq, req.cmd, payload, self._boot_id)
        else:
            frame = Frame(version, FrameType.NAK, req.seq, req.cmd, bytes([code]) + detail + payload.encode()[:200],
                          self._boot_id)
        encoded = encode_frame(frame)
        self._dedupe = ((req.seq, req.cmd, req.payload), encoded)
        self._write_raw(encoded)

    def _write_raw(self, encoded: bytes) -> None:
        if self._master < 0:
            return
        for piece in self._line_faults("tx", encoded):
            try:
                os.write(self._master, piece)
            except (BlockingIOError, OSError):
                pass  # nobody reads the port: bytes are lost as on a real UART

    # -- commands --------------------------------------------------------------
    def _execute(self, cmd: Cmd, p: bytes) -> bytes:
        handler = _HANDLERS[cmd]
        out = handler(self, p)
        if cmd is not Cmd.HEARTBEAT:
            self.executed.append((int(cmd), p))
        return out

    def _identify(self, p: bytes) -> bytes:
        major, minor, patch = self.firmware_version
        return (struct.pack("<BBBBBHHI", *self.protocol_versions, major, minor, patch,
                            int(self.watchdog_s * 1000), self.max_chunk, self._boot_id)
                + pack_str(self.model) + pack_str(self.serial) + pack_str(self.hardware_id))

    def _heartbeat(self, p: bytes) -> bytes:
        return b""

    def replace_answer(self, cmd: Cmd, payload: bytes | None, nak: bool = False) -> None:
        """Answer every ``cmd`` request (after executing it) with ``payload`` as an ACK,
        or with ``nak`` as a NAK of that payload: a firmware that answers nonsense.
        ``None`` restores the real answers."""
        with self._lock:
            if payload is None:
                self._replaced.pop(int(cmd), None)
            else:
                self._replaced[int(cmd)] = (FrameType.NAK if nak else FrameType.ACK, payload)

    def record_fault(self, code: int) -> None:
        """Record ``code`` as the last fault STATUS reports (a code the host may not know)."""
        with self._lock:
            self._last_fault = code

    def _status(self, p: bytes) -> bytes:
        now = time.monotonic()
        flags = self._interlock_open | (self._laser << 1) | (self._host_alive << 2)
        seconds = self._laser_seconds + (now - self._laser_since if self._laser else 0.0)
        return struct.pack("<BhIBIIIH", flags, round(self._temperature_c * 100), int(seconds),
                           self._last_fault, self._boot_id, int((now - self._boot_t) * 1000),
                           self._triggers, round(self._power_pct * 100)) + self.status_extra

    def _check_laser_allowed(self) -> None:
        if self._interlock_open:
            raise _Nak(ErrorCode.INTERLOCK, "interlock open")
        if self._temperature_c > self.max_temperature_c:
            raise _Nak(ErrorCode.OVERTEMP, "laser refused",
                       struct.pack("<hh", round(self._temperature_c * 100), round(self.max_temperature_c * 100)))

    def _laser_cmd(self, p: bytes) -> bytes:
        on, power, max_on_ms = struct.unpack("<BHI", p)
        if not on:  # switching off is never refused
            self._laser_off()
            if power <= 10000:
                self._power_pct = power / 100
            return b""
        self._check_laser_allowed()
        if power > 10000:
            raise _Nak(ErrorCode.BAD_ARG, "power above 100 %")
        limit = min(max_on_ms / 1000 or self.max_laser_on_s, self.max_laser_on_s)
        self._laser_on_now(power / 100, limit, continuous=True)
        return b""

    def _fire(self, p: bytes) -> bytes:
        mask, exposure_us, flags, power = struct.unpack("<BIBH", p)
        if not 0 < mask < 16 or not 0 < exposure_us <= 1_000_000:
            raise _Nak(ErrorCode.BAD_ARG, "camera mask 1..15, exposure 1..1e6 us")
        strobe = bool(flags & 1)
        illuminate = bool(flags & 2) and self._request_version >= ILLUMINATION_VERSION  # bit 1 reserved before 3
        if power > 10000:
            raise _Nak(ErrorCode.BAD_ARG, "power above 100 %")
        if strobe:
            self._check_laser_allowed()
        was_continuous = self._laser_continuous
        given_us, cut = exposure_us, Fault.NONE
        t0 = time.monotonic()
        try:
            if strobe and not self._laser:
                self._laser_on_now(power / 100, exposure_us * 1e-6 + 0.1, continuous=False)
            event = TriggerEvent(mask, exposure_us, self._laser, self._power_pct, t0, illuminate)
            self._triggers += 1
            for fn in list(self._listeners):
                try:
                    fn(event)
                except Exception:  # a camera's trouble must not keep the laser on
                    log.exception("trigger listener failed")
            if strobe and self.watchdog_cuts_exposure and exposure_us * 1e-6 > self.watchdog_s:
                time.sleep(max(0.0, self.watchdog_s - (time.monotonic() - t0)))
                self._laser_off(Fault.HEARTBEAT_LOST)  # the cameras expose on, dark
            rest = exposure_us * 1e-6 - (time.monotonic() - t0)
            if rest > 0:
                time.sleep(rest)
            if strobe and not self._laser:  # switched off during the exposure (interlock, watchdog, ...)
                given_us, cut = min(exposure_us, round((self._dark_since - t0) * 1e6)), self._last_fault
        finally:
            if strobe and not was_continuous:
                self._laser_off()
        self._host_clock.heard(time.monotonic())  # the watchdog counts from the end of the exposure
        return struct.pack("<IIB", self._triggers, given_us, cut)

    def _kind(self, value: int) -> Kind:
        if value not in (Kind.FAMILY, Kind.HEAD, Kind.DRIVE):
            raise _Nak(ErrorCode.BAD_ARG, f"profile kind {value} unknown")
        return Kind(value)

    def _store_call(self, fn, *args):
        try:
            return fn(*args)
        except StoreError as exc:
            raise _Nak(ErrorCode[exc.reason], str(exc)) from None

    def _profile_begin(self, p: bytes) -> bytes:
        kind_v, length, crc = struct.unpack("<BII", p)
        kind = self._kind(kind_v)
        slot = self.store.inactive_slot(kind)
        self._session.pop(kind, None)
        self._store_call(self.store.erase, kind, slot, 0, length)
        self._session[kind] = (slot, length, crc)
        return struct.pack("<BH", slot, self.max_chunk)

    def _session_of(self, kind: Kind, slot: int) -> tuple[int, int, int]:
        s = self._session.get(kind)
        if s is None or s[0] != slot:
            raise _Nak(ErrorCode.NO_SESSION, f"no transfer open for {kind.name} slot {slot}")
        return s

    def _profile_write(self, p: bytes) -> bytes:
        kind_v, slot, offset = struct.unpack_from("<BBI", p)
        kind, data = self._kind(kind_v), p[6:]
        _, length, _ = self._session_of(kind, slot)
        if len(data) > self.max_chunk or offset + len(data) > length:
            raise _Nak(ErrorCode.BAD_ARG, f"chunk {offset}+{len(data)} outside the announced {length}")
        self._store_call(self.store.write, kind, slot, offset, data)
        return b""

    def _profile_read(self, p: bytes) -> bytes:
        kind_v, slot, offset, length = struct.unpack("<BBIH", p)
        if length > self.max_chunk:
            raise _Nak(ErrorCode.BAD_ARG, f"read of {length} > {self.max_chunk} bytes")
        return self._store_call(self.store.read, self._kind(kind_v), slot, offset, length)

    def _profile_commit(self, p: bytes) -> bytes:
        kind_v, slot = struct.unpack("<BB", p)
        kind = self._kind(kind_v)
        _, length, crc = self._session_of(kind, slot)
        self._store_call(self.store.commit, kind, slot, length, crc)
        del self._session[kind]
        return b""

    def _profile_activate(self, p: bytes) -> bytes:
        kind_v, slot = struct.unpack("<BB", p)
        self._store_call(self.store.activate, self._kind(kind_v), slot)
        return b""

    def _profile_list(self, p: bytes) -> bytes:
        out = bytearray()
        for kind in (Kind.FAMILY, Kind.HEAD, Kind.DRIVE):
            for slot in (0, 1):
                info = self.store.slot_info(kind, slot)
                out += struct.pack("<BBBBII", kind, slot, info.state, info.active, info.length, info.crc32)
        return bytes(out)


class _Nak(Exception):
    def __init__(self, code: ErrorCode, message: str, detail: bytes = b""):
        self.code, self.message, self.detail = code, message, detail


_HANDLERS: Mapping[Cmd, Callable[[HeadEmulator, bytes], bytes]] = {
    Cmd.IDENTIFY: HeadEmulator._identify,
    Cmd.HEARTBEAT: HeadEmulator._heartbeat,
    Cmd.STATUS: HeadEmulator._status,
    Cmd.LASER: HeadEmulator._laser_cmd,
    Cmd.FIRE: HeadEmulator._fire,
    Cmd.PROFILE_BEGIN: HeadEmulator._profile_begin,
    Cmd.PROFILE_WRITE: HeadEmulator._profile_write,
    Cmd.PROFILE_READ: HeadEmulator._profile_read,
    Cmd.PROFILE_COMMIT: HeadEmulator._profile_commit,
    Cmd.PROFILE_ACTIVATE: HeadEmulator._profile_activate,
    Cmd.PROFILE_LIST: HeadEmulator._profile_list,
}
