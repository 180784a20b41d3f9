"""A GenICam camera (GigE Vision or USB3 Vision) through Aravis, hardware-triggered by the head.

The camera is opened by address (GigE: no broadcast) or found by serial or
user-defined name, configured with the standard feature names and every
setting read back; a value the camera does not take is refused at open, not
discovered in a scan. Frames are matched to the head's triggers by the
camera's frame id and timestamp (see :meth:`GenicamCamera.grab`).

Aravis is reached through PyGObject (``gi``, the ``genicam`` extra) and the
Aravis 0.8 typelib (Debian ``gir1.2-aravis-0.8``); :func:`aravis` says which
of the two is missing.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from firmware_host.cameras.errors import CameraError, CameraTimeout

log = logging.getLogger(__name__)

__all__ = ["AravisUnavailable", "CameraLost", "CameraIncomplete", "SettingRefused", "GenicamSettings",
           "GenicamCamera", "DeviceInfo", "aravis", "list_devices"]

# A frame whose exposure (the camera's timestamp on the host clock) is more than this before arm() was
# exposed for an earlier trigger. Loopback and a dedicated NIC carry a frame in well under a millisecond;
# the margin only absorbs the host clock's own jitter.
STALE_MARGIN_NS = 2_000_000
LOST_POLL_S = 0.5  # how often a waiting grab looks whether the camera was lost
OFFSET_WINDOW = 32  # frames over which the camera-to-host clock offset is taken (its minimum)


class AravisUnavailable(CameraError):
    """PyGObject or the Aravis 0.8 typelib is not installed; the message says which and how to get it."""


class CameraLost(CameraError):
    """The camera stopped answering (unplugged, powered off, link down): a scan cannot go on."""


class CameraIncomplete(CameraError):
    """A frame arrived with packets missing after the resends: it is not used."""


class SettingRefused(CameraError):
    """The camera does not take a configured value (or reads back another)."""


_ARAVIS = None


def aravis():
    """The ``Aravis`` module (gi, 0.8), or :class:`AravisUnavailable` naming what is missing."""
    global _ARAVIS
    if _ARAVIS is None:
        try:
            import gi
        except ImportError:
            raise AravisUnavailable("PyGObject is not installed (pip install 'scanhead[genicam]'; building it "
                                    "needs Debian's libgirepository1.0-dev, libcairo2-dev, pkg-config)") from None
        try:
            gi.require_version("Aravis", "0.8")
            from gi.repository import Aravis
        except (ValueError, ImportError):
            raise AravisUnavailable("the Aravis 0.8 typelib is not installed (Debian: apt-get install "
                                    "gir1.2-aravis-0.8)") from None
        _ARAVIS = Aravis
    return _ARAVIS


@dataclass(frozen=True)
class DeviceInfo:
    id: str
    vendor: str
    model: str
    serial: str
    address: str
    protocol: str


def list_devices(addresses: tuple[str, ...] = ()) -> list[DeviceInfo]:
    """Every GenICam device found: by discovery on every interface, or only at ``addresses`` (GigE)."""
    Ar = aravis()
    if not addresses:
        Ar.update_device_list()
        return [DeviceInfo(Ar.get_device_id(i), Ar.get_device_vendor(i), Ar.get_device_model(i),
                           Ar.get_device_serial_nbr(i), Ar.get_device_address(i) or "", Ar.get_device_protocol(i))
                for i in range(Ar.get_n_devices())]
    out = []
    for address in addresses:
        try:
            cam = Ar.Camera.new(address)
        except Exception:  # GLib.Error: nothing answers there
            continue
        out.append(DeviceInfo(address, cam.get_vendor_name(), cam.get_model_name(),
                              cam.get_device_serial_number(), address,
                              "GigEVision" if cam.is_gv_device() else "USB3Vision"))
    return out


@dataclass(frozen=True)
class GenicamSettings:
    """One camera's section of the station file (``[cameras.NAME.genicam]``)."""

    id: str  # serial number or user-defined name (DeviceUserID)
    address: str = ""  # GigE: open at this IP without discovery (a dedicated NIC's fixed address)
    pixel_format: str = "Mono8"
    exposure_us: float | None = None
    gain_db: float | None = None
    trigger_source: str = "Line0"  # the head's trigger line; "Software" only for a simulated camera
    trigger_activation: str = "RisingEdge"
    roi_px: tuple[int, int, int, int] | None = None  # x, y, width, height; None: the calibrated size at 0, 0
    packet_size_bytes: int | None = None  # GigE: GevSCPSPacketSize (jumbo frames: deploy/network)
    packet_delay_ns: int | None = None  # GigE: GevSCPD, spreads the packets of two cameras sharing a link
    packet_resend: bool = True
    buffers: int = 8


@dataclass
class FrameCounters:
    """What the backend saw besides good frames; reported by :meth:`GenicamCamera.stats`."""

    frames: int = 0
    timeouts: int = 0  # a trigger with no frame
    extra_frames: int = 0  # found waiting at arm: no trigger, or after its step's grab gave up
    late_frames: int = 0  # a frame exposed before this trigger (an earlier trigger's, arriving late)
    incomplete: int = 0  # packets missing after the resends
    lost_frame_ids: int = 0  # frame ids skipped: frames the camera sent that never arrived
    notes: list[str] = field(default_factory=list)


class GenicamCamera:
    """Real backend of :class:`~firmware_host.cameras.CameraBackend` over Aravis; see the module docstring."""

    def __init__(self, name: str, settings: GenicamSettings, size_px: tuple[int, int] | None = None,
                 latency_allowance_s: float = 0.0):
        """``latency_allowance_s`` is added to every grab's timeout: what the camera may take from trigger to
        frame beyond the station's ``frame_timeout_s`` (a simulated camera renders the frame first)."""
        self.name = name
        self.settings = settings
        self._allowance_s = latency_allowance_s
        Ar = aravis()
        self._Ar = Ar
        self._cam = self._open(Ar, settings)
        self._device = self._cam.get_device()
        self._lost = threading.Event()
        self._device.connect("control-lost", lambda *_: self._lost.set())  # heartbeat thread: just a flag
        try:
            self._configure(size_px)
            self._stream = self._cam.create_stream(None, None)
        except CameraError:
            raise
        except Exception as exc:  # GLib.Error
            raise CameraError(f"camera {name}: {exc}") from None
        if self._cam.is_gv_device():
            self._stream.set_property("packet-resend", Ar.GvStreamPacketResend.ALWAYS if settings.packet_resend
                                      else Ar.GvStreamPacketResend.NEVER)
            self._tick_hz = self._device.get_timestamp_tick_frequency() or 1_000_000_000
        else:
            self._tick_hz = 1_000_000_000  # USB3 Vision timestamps are in ns
        payload = self._cam.get_payload()
        for _ in range(settings.buffers):
            self._stream.push_buffer(Ar.Buffer.new_allocate(payload))
        self.counters = FrameCounters()
        self._offsets_ns: deque[int] = deque(maxlen=OFFSET_WINDOW)
        self._last_id: int | None = None
        self.last_frame_id: int | None = None  # the camera's id of the last frame taken
        self._arm_ns = 0
        self._cam.start_acquisition()

    # -- open and configure ---------------------------------------------------
    def _open(self, Ar, s: GenicamSettings):
        where = s.address or s.id
        try:
            cam = Ar.Camera.new(s.address) if s.address else Ar.Camera.new(self._find(Ar, s.id))
        except CameraError:
            raise
        except Exception as exc:  # GLib.Error
            raise CameraError(f"camera {self.name}: no GenICam camera answers at {where!r} ({exc})") from None
        serial = cam.get_device_serial_number() or ""
        user = cam.get_string("DeviceUserID") if cam.is_feature_available("DeviceUserID") else ""
        if s.id not in (serial, user):
            # e.g. two GigE devices bound to one address: the one that answers is not the one asked for
            raise CameraError(f"camera {self.name}: asked for {s.id!r} at {where!r}, but camera {serial!r}"
                              f"{f' ({user!r})' if user else ''} answered")
        return cam

    def _find(self, Ar, ident: str) -> str:
        Ar.update_device_list()
        ids = [Ar.get_device_id(i) for i in range(Ar.get_n_devices())]
        serials = [Ar.get_device_serial_nbr(i) for i in range(Ar.get_n_devices())]
        for dev_id, serial in zip(ids, serials):
            if ident in (serial, dev_id):
                return dev_id
        for dev_id in ids:  # a user-defined name is only known to the device itself
            try:
                cam = Ar.Camera.new(dev_id)
                if cam.is_feature_available("DeviceUserID") and cam.get_string("DeviceUserID") == ident:
                    return dev_id
            except Exception:
                continue
        raise CameraError(f"camera {self.name}: no GenICam camera with serial or name {ident!r} "
                          f"(found: {', '.join(serials) or 'none'})")

    def _refuse(self, what: str, value, why: str):
        return SettingRefused(f"camera {self.name}: {what} = {value!r} refused: {why}")

    def _enum(self, feature: str, value: str) -> None:
        cam = self._cam
        if not cam.is_feature_available(feature):
            raise self._refuse(feature, value, "the camera has no such feature")
        allowed = list(cam.dup_available_enumerations_as_strings(feature) or [])
        if value not in allowed:
            raise self._refuse(feature, value, f"the camera offers {allowed}")
        cam.set_string(feature, value)
        if cam.get_string(feature) != value:
            raise self._refuse(feature, value, f"reads back {cam.get_string(feature)!r}")

    def _float(self, what: str, value: float, bounds, setter, getter) -> None:
        lo, hi = bounds()
        if not lo <= value <= hi:
            raise self._refuse(what, value, f"outside the camera's {lo:g}..{hi:g}")
        setter(value)
        got = getter()
        if abs(got - value) > max(1e-6, 0.01 * abs(value)):  # the camera's increment may round it
            raise self._refuse(what, value, f"reads back {got:g}")

    def _configure(self, size_px: tuple[int, int] | None) -> None:
        s, cam = self.settings, self._cam
        formats = list(cam.dup_available_pixel_formats_as_strings() or [])
        if s.pixel_format not in formats:
            raise self._refuse("PixelFormat", s.pixel_format, f"the camera offers {formats}")
        cam.set_pixel_format_from_string(s.pixel_format)
        if cam.get_pixel_format_as_string() != s.pixel_format:
            raise self._refuse("PixelFormat", s.pixel_format, f"reads back {cam.get_pixel_format_as_string()!r}")
        roi = s.roi_px or ((0, 0, *size_px) if size_px else None)
        if roi is not None:
            (wlo, whi), (hlo, hhi) = cam.get_width_bounds(), cam.get_height_bounds()
            if not (wlo <= roi[2] <= whi and hlo <= roi[3] <= hhi):
                raise self._refuse("region", roi, f"width {wlo}..{whi}, height {hlo}..{hhi}")
            cam.set_region(*roi)
            if tuple(cam.get_region()) != tuple(roi):
                raise self._refuse("region", roi, f"reads back {tuple(cam.get_region())}")
        self._size = tuple(cam.get_region()[2:])
        self._dtype = np.uint8 if s.pixel_format.endswith("8") else np.uint16
        cam.set_acquisition_mode(self._Ar.AcquisitionMode.CONTINUOUS)
        self._enum("TriggerSelector", "FrameStart")
        self._enum("TriggerMode", "On")
        self._enum("TriggerSource", s.trigger_source)
        if cam.is_feature_available("TriggerActivation"):
            self._enum("TriggerActivation", s.trigger_activation)
        if s.exposure_us is not None:
            self._float("ExposureTime", s.exposure_us, cam.get_exposure_time_bounds, cam.set_exposure_time,
                        cam.get_exposure_time)
        if s.gain_db is not None:
            self._float("Gain", s.gain_db, cam.get_gain_bounds, cam.set_gain, cam.get_gain)
        if cam.is_gv_device():
            if s.packet_size_bytes is not None:
                cam.gv_set_packet_size(s.packet_size_bytes)
                if cam.gv_get_packet_size() != s.packet_size_bytes:
                    raise self._refuse("GevSCPSPacketSize", s.packet_size_bytes,
                                       f"reads back {cam.gv_get_packet_size()}")
            if s.packet_delay_ns is not None:
                cam.gv_set_packet_delay(s.packet_delay_ns)
        elif s.packet_size_bytes is not None or s.packet_delay_ns is not None:
            raise self._refuse("packet_size_bytes/packet_delay_ns", s.packet_size_bytes, "not a GigE camera")

    def software_trigger(self) -> None:
        """Expose now (``trigger_source = "Software"``): the service tool's grab without the head."""
        self._cam.software_trigger()

    # -- the backend interface ------------------------------------------------
    def arm(self) -> None:
        """Frames still waiting now came with no trigger: counted and dropped."""
        self._check_alive()
        while (buf := self._stream.try_pop_buffer()) is not None:
            fid = buf.get_frame_id()
            self._stream.push_buffer(buf)
            self.counters.extra_frames += 1
            self._note(f"frame {fid} came after its step gave up, or with no trigger (dropped)")
        self._arm_ns = time.time_ns()  # Aravis' system timestamps are on the real-time clock

    def grab(self, timeout_s: float) -> np.ndarray:
        """The frame of the trigger since :meth:`arm`.

        A frame exposed before arm() (its camera timestamp on the host clock) is
        an earlier trigger's arriving late: dropped, the wait goes on. A skipped
        frame id is counted (a frame lost on the wire). An incomplete buffer
        raises :class:`CameraIncomplete`; no frame within ``timeout_s``
        :class:`CameraTimeout`, or :class:`CameraLost` if the camera no longer
        answers."""
        deadline = time.monotonic() + timeout_s + self._allowance_s
        while True:
            left_s = deadline - time.monotonic()
            # in slices: a lost camera (the heartbeat's control-lost) ends the wait before the timeout
            buf = self._stream.timeout_pop_buffer(int(min(left_s, LOST_POLL_S) * 1e6)) if left_s > 0 else \
                self._stream.try_pop_buffer()
            if buf is None and left_s > LOST_POLL_S and not self._lost.is_set():
                continue
            if buf is None:
                self._check_alive()
                self.counters.timeouts += 1
                raise CameraTimeout(f"camera {self.name}: no frame within {timeout_s + self._allowance_s:g} s "
                                    "of the trigger")
            try:
                frame = self._take(buf)
            finally:
                self._stream.push_buffer(buf)
            if frame is not None:
                self.counters.frames += 1
                return frame

    def _take(self, buf) -> np.ndarray | None:
        fid = buf.get_frame_id()
        if self._last_id is not None:
            skipped = (fid - self._last_id - 1) % 65536  # GVSP block ids are 16 bit on the wire
            if self._last_id == 65535 and fid == 1:  # GigE Vision 1.x skips block id 0 when it wraps
                skipped = 0
            if 0 < skipped < 32768:
                self.counters.lost_frame_ids += skipped
                self._note(f"frame ids {self._last_id + 1}..{fid - 1} never arrived")
        self._last_id = self.last_frame_id = fid
        sys_ns, cam_ns = buf.get_system_timestamp(), buf.get_timestamp() * 1_000_000_000 // self._tick_hz
        if cam_ns and sys_ns:
            self._offsets_ns.append(sys_ns - cam_ns)
            exposed_ns = cam_ns + min(self._offsets_ns)  # the least-delayed frame sets the clock offset
            if exposed_ns < self._arm_ns - STALE_MARGIN_NS:
                self.counters.late_frames += 1
                self._note(f"frame {fid} exposed {(self._arm_ns - exposed_ns) / 1e6:.0f} ms before this "
                           "trigger: an earlier trigger's, arriving late (dropped)")
                return None
        status = buf.get_status()
        if status != self._Ar.BufferStatus.SUCCESS:
            self.counters.incomplete += 1
            raise CameraIncomplete(f"camera {self.name}: frame {fid} {status.value_nick} (not used)")
        w, h = self._size
        data = buf.get_image_data()
        if len(data) != w * h * np.dtype(self._dtype).itemsize:
            raise CameraError(f"camera {self.name}: frame {fid} has {len(data)} bytes, expected {w}x{h} "
                              f"{self.settings.pixel_format}")
        return np.frombuffer(data, self._dtype).reshape(h, w).copy()

    def _check_alive(self) -> None:
        if not self._lost.is_set():
            try:
                self._cam.get_integer("Width")  # a register read over the control channel
                return
            except Exception as exc:  # GLib.Error: the control channel timed out
                self._lost.set()
                log.error("camera %s: %s", self.name, exc)
        raise CameraLost(f"camera {self.name} ({self.settings.address or self.settings.id}) stopped answering")

    def _note(self, text: str) -> None:
        log.warning("camera %s: %s", self.name, text)
        self.counters.notes.append(text)

    def stats(self) -> dict[str, int]:
        """Frame counters and the stream's packet counters (resends, missing packets)."""
        c = self.counters
        out = {k: getattr(c, k) for k in ("frames", "timeouts", "extra_frames", "late_frames", "incomplete",
                                          "lost_frame_ids")}
        for key in ("n_resend_requests", "n_resent_packets", "n_missing_packets", "n_received_packets"):
            try:
                out[key.removeprefix("n_")] = self._stream.get_info_uint64_by_name(key)
            except Exception:  # a USB3 stream has no packet counters
                pass
        return out

    def close(self) -> None:
        if self._cam is not None and not self._lost.is_set():  # a lost camera would time out every write
            try:
                self._cam.stop_acquisition()
            except Exception as exc:  # GLib.Error: it went away meanwhile
                log.info("camera %s: stop acquisition: %s", self.name, exc)
        elif self._cam is not None:
            # Releasing a lost GigE device writes to it and waits out each timeout (10 s on 0.8.26):
            # off the caller's path. Another device now at that address ignores the writes (not its controller).
            held = [self._stream, self._cam, self._device]
            threading.Thread(target=held.clear, name=f"release-{self.name}", daemon=True).start()
        self._stream = self._cam = self._device = None
