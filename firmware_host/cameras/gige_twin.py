"""The camera twin over GigE Vision: Aravis' own fake camera on loopback, fed the twin's frames.

:class:`FakeGigECamera` runs Aravis' ArvGvFakeCamera in this process: the
real GigE Vision device side (GVCP control on port 3956, GVSP stream over
UDP, packet resend), with its image filled from Python instead of its test
ramp. The controller opens it with :class:`~firmware_host.cameras.GenicamCamera`
like any GigE camera, so a simulated scan takes its frames through GenICam
and GVSP.

Why ctypes and not gi for this side: Aravis annotates the fill callback
``(scope call)``, so PyGObject frees the Python callback when
``set_fill_pattern`` returns and the camera's thread then calls freed
memory (a segfault, seen on Debian 12's 0.8.26). Through ctypes the callback
lives as long as this object. Only Aravis' public C API is used.

The fake camera has no trigger input line; it exposes when its
TriggerSoftware register is set, in ``TriggerSource = Software``. A
simulated station therefore configures that source, and the emulated head's
trigger, once the twin has rendered the frame, sets the register in this
process (the wire from the head to the camera), never over GVCP.

One GigE Vision device per address: GVCP has a fixed port, so a second fake
camera on 127.0.0.1 would answer with the first one's registers
(GenicamCamera refuses that by its serial check).
"""
from __future__ import annotations

import concurrent.futures as cf
import ctypes
import logging
import socket
import threading
import time
from collections import deque

import numpy as np

from firmware_host.cameras.genicam_camera import AravisUnavailable, aravis

log = logging.getLogger(__name__)

__all__ = ["FakeGigECamera", "GigETwinFeed", "GvcpPortTaken", "gvcp_port_free"]

LOOPBACK = "127.0.0.1"
GVCP_PORT = 3956  # GigE Vision's control port, fixed by the standard
TRIGGER_POLL_HZ = 1000.0  # how often the fake camera's thread looks at its trigger register

_FILL = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32)
_LIBS = None


def _libs():
    global _LIBS
    if _LIBS is None:
        aravis()  # the same installation the controller side uses, or the reason it is missing
        try:
            ar, go = ctypes.CDLL("libaravis-0.8.so.0"), ctypes.CDLL("libgobject-2.0.so.0")
        except OSError as exc:
            raise AravisUnavailable(f"libaravis-0.8 cannot be loaded ({exc}); Debian: libaravis-0.8-0") from None
        vp, sz = ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)
        for fn, res, args in (
                ("arv_gv_fake_camera_new", vp, [ctypes.c_char_p, ctypes.c_char_p]),
                ("arv_gv_fake_camera_get_fake_camera", vp, [vp]),
                ("arv_fake_camera_set_fill_pattern", None, [vp, _FILL, vp]),
                ("arv_fake_camera_set_trigger_frequency", None, [vp, ctypes.c_double]),
                ("arv_fake_camera_write_register", ctypes.c_bool, [vp, ctypes.c_uint32, ctypes.c_uint32]),
                ("arv_buffer_get_data", vp, [vp, sz]),
                ("arv_buffer_get_image_width", ctypes.c_int, [vp]),
                ("arv_buffer_get_image_height", ctypes.c_int, [vp]),
                ("arv_buffer_set_timestamp", None, [vp, ctypes.c_uint64])):
            getattr(ar, fn).restype, getattr(ar, fn).argtypes = res, args
        go.g_object_unref.argtypes = [vp]
        _LIBS = ar, go
    return _LIBS


class GvcpPortTaken(AravisUnavailable):
    """The loopback GVCP port is in use: this process cannot serve a GigE twin there."""


def gvcp_port_free(interface: str = LOOPBACK) -> bool:
    """Nobody holds ``interface``'s GVCP port: a fake camera started there would be the one that answers."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((interface, GVCP_PORT))
            return True
        except OSError:
            return False


class FakeGigECamera:
    """A GigE Vision camera on ``interface`` (loopback) whose frames are :meth:`serve`'d from Python.

    ``lost_packet_ratio`` drops that share of GVSP packets (the resends then
    fetch them); ``sensor_px`` sets the sensor (the fake's default is 2048x2048).
    """

    def __init__(self, serial: str, sensor_px: tuple[int, int] = (2560, 1920), lost_packet_ratio: float = 0.0,
                 interface: str = LOOPBACK):
        Ar = aravis()
        self._ar, self._go = _libs()
        if not gvcp_port_free(interface):  # e.g. another simulated station on this machine
            raise GvcpPortTaken(f"{interface}:{GVCP_PORT} is taken by another GigE Vision device")
        self.serial = serial
        self._lock = threading.Lock()
        self._ready: deque[tuple[np.ndarray, int]] = deque()
        self._idle = None  # what a trigger with no served frame sends (the service tool's software trigger)
        self._gv = self._ar.arv_gv_fake_camera_new(interface.encode(), serial.encode())
        if not self._gv:
            raise AravisUnavailable(f"fake GigE camera {serial}: cannot start on {interface}")
        self._fake = self._ar.arv_gv_fake_camera_get_fake_camera(self._gv)
        self._reg = Ar
        w, h = sensor_px
        for reg, value in ((Ar.FAKE_CAMERA_REGISTER_SENSOR_WIDTH, w), (Ar.FAKE_CAMERA_REGISTER_SENSOR_HEIGHT, h),
                           (Ar.FAKE_CAMERA_REGISTER_WIDTH, w), (Ar.FAKE_CAMERA_REGISTER_HEIGHT, h)):
            self._ar.arv_fake_camera_write_register(self._fake, reg, value)
        if lost_packet_ratio:
            self._go.g_object_set(ctypes.c_void_p(self._gv), b"gvsp-lost-ratio", ctypes.c_double(lost_packet_ratio),
                                  None)
        self._ar.arv_fake_camera_set_trigger_frequency(self._fake, TRIGGER_POLL_HZ)
        self._fill_cb = _FILL(self._fill)  # kept: the camera's thread calls it for every frame
        self._ar.arv_fake_camera_set_fill_pattern(self._fake, self._fill_cb, None)
        self.served = 0

    def serve(self, frame: np.ndarray, timestamp_ns: int | None = None) -> None:
        """Send ``frame`` as the next GVSP frame, stamped ``timestamp_ns`` (real-time clock, ns; default now)."""
        with self._lock:
            self._ready.append((np.ascontiguousarray(frame), time.time_ns() if timestamp_ns is None else timestamp_ns))
            self._pulse()

    def _pulse(self) -> None:
        self._ar.arv_fake_camera_write_register(self._fake, self._reg.FAKE_CAMERA_REGISTER_TRIGGER_SOFTWARE, 1)

    def _fill(self, buf, _data, _exposure_us, _gain, pixel_format) -> None:
        # The fake camera's thread, holding its fill lock; the buffer is at least the payload (it checks).
        with self._lock:
            frame, ts = self._ready.popleft() if self._ready else (self._idle, time.time_ns())
            if self._ready:  # two frames served before the thread looked: one pulse was absorbed
                self._pulse()
        w, h = self._ar.arv_buffer_get_image_width(buf), self._ar.arv_buffer_get_image_height(buf)
        dtype = np.uint8 if (pixel_format >> 16) & 0xFF == 8 else np.uint16
        if frame is None or frame.shape != (h, w) or frame.dtype != dtype:
            if frame is not None:
                log.error("fake GigE camera %s: frame %s %s does not fit the camera's %dx%d %s; sending a ramp",
                          self.serial, frame.shape, frame.dtype, w, h, np.dtype(dtype))
            frame = (np.add.outer(np.arange(h), np.arange(w)) % 256).astype(dtype)
            self._idle = frame
        size = ctypes.c_size_t()
        ctypes.memmove(self._ar.arv_buffer_get_data(buf, ctypes.byref(size)), frame.ctypes.data, frame.nbytes)
        self._ar.arv_buffer_set_timestamp(buf, ts)
        self.served += 1

    def close(self) -> None:
        """Stop the camera (its thread joins, its sockets close): to the controller it is gone."""
        if self._gv:
            self._go.g_object_unref(self._gv)
            self._gv = None


class GigETwinFeed:
    """Connects the emulated head's trigger to a fake GigE camera: the twin renders, the camera sends.

    Frames are served in trigger order, stamped with the trigger's time, once
    rendered (a real camera sends after the exposure; the twin after rendering).
    """

    def __init__(self, twin, camera: FakeGigECamera):
        self._twin, self.camera = twin, camera
        self._lock = threading.Lock()
        self._pending: deque[tuple[cf.Future, int]] = deque()

    def on_trigger(self, event) -> None:
        stamp_ns = time.time_ns()
        fut = self._twin.render(event)
        if fut is None:
            return
        with self._lock:
            self._pending.append((fut, stamp_ns))
        fut.add_done_callback(self._serve_done)

    def _serve_done(self, _fut) -> None:
        with self._lock:
            while self._pending and self._pending[0][0].done():
                fut, stamp_ns = self._pending.popleft()
                if not fut.cancelled() and fut.exception() is None:
                    self.camera.serve(fut.result(), stamp_ns)
                else:
                    log.error("twin camera %s: rendering failed: %s", self.camera.serial,
                              "cancelled" if fut.cancelled() else fut.exception())

    def close(self) -> None:
        self.camera.close()
