"""What the service pages and the live view read off the running station (never while it would disturb a scan)."""
from __future__ import annotations

import collections
import logging
import threading
import time

import can
import cv2
import numpy as np

__all__ = ["BusCounter", "LogRing", "frame_png", "device_report"]


class BusCounter(can.Listener):
    """Frames and error frames seen on the axis' CAN bus, from the network's notifier (a listener added from
    outside: the axis keeps its own)."""

    def __init__(self) -> None:
        self.frames = 0
        self.error_frames = 0
        self.last_error: str | None = None
        self.receive_failures = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        if msg.is_error_frame:
            self.error_frames += 1
            self.last_error = f"0x{msg.arbitration_id:X} {bytes(msg.data).hex()}"

    def on_error(self, exc: Exception) -> None:
        self.receive_failures += 1


class LogRing(logging.Handler):
    """The newest log lines of this process, for the service pages' log view."""

    def __init__(self, lines: int = 500):
        super().__init__(logging.INFO)
        self._lines: collections.deque[str] = collections.deque(maxlen=lines)
        self._lock2 = threading.Lock()
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
        except Exception:
            self.handleError(record)
            return
        with self._lock2:
            self._lines.append(line)

    def lines(self) -> list[str]:
        with self._lock2:
            return list(self._lines)


def frame_png(frame: np.ndarray, uv_px: np.ndarray | None, max_width_px: int = 640) -> bytes:
    """A camera frame as 8-bit PNG, the extracted line's points drawn over it in red, scaled to ``max_width_px``."""
    img = frame
    if img.dtype != np.uint8:  # Y16: scale its range to 8 bits for the eye
        top = float(img.max()) or 1.0
        img = (img.astype(np.float32) * (255.0 / top)).astype(np.uint8)
    scale = min(1.0, max_width_px / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    rgb = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if uv_px is not None and len(uv_px):
        pts = np.round(np.asarray(uv_px, float) * scale).astype(np.int32)
        rgb[np.clip(pts[:, 1], 0, rgb.shape[0] - 1), np.clip(pts[:, 0], 0, rgb.shape[1] - 1)] = (0, 0, 255)
        cv2.polylines(rgb, [pts.reshape(-1, 1, 2)], False, (0, 0, 255), 1, cv2.LINE_AA)
    ok, data = cv2.imencode(".png", rgb)
    if not ok:
        raise ValueError("frame could not be encoded")
    return data.tobytes()


def device_report(service, bus: BusCounter | None, busy: bool) -> dict:
    """Each device's state, as the service page shows it. The head is asked for its status only when no scan
    runs (its link serialises requests: a status read would delay an exposure)."""
    st = service.station
    ax = st.axis
    out = {"axis": {"state": ax.state, "position_deg": ax.position_deg,
                    "fault": str(ax.fault) if ax.fault is not None else None,
                    "warnings": list(ax.warnings)[-10:]}}
    ident = st.head.identity
    head = {"model": ident.model, "serial": ident.serial, "hardware_id": ident.hardware_id,
            "firmware": ".".join(map(str, ident.firmware_version)), "protocol": ident.protocol_version}
    if not busy:
        try:
            s = st.head.status()
            head.update(interlock_open=s.interlock_open, laser_on=s.laser_on, temperature_c=s.temperature_c,
                        laser_hours=s.laser_hours, uptime_s=s.uptime_s,
                        last_fault=getattr(s.last_fault, "name", str(s.last_fault)).lower(),
                        triggers=s.triggers)
        except Exception as exc:  # shown, not raised: the page is how the engineer finds out
            head["error"] = f"{type(exc).__name__}: {exc}"
    out["head"] = head
    out["cameras"] = {name: {"device": cfg["device"], "trigger_bit": cfg["trigger_bit"]}
                      for name, cfg in st.config.raw["cameras"].items()}
    nc = service.nc.config
    out["nc"] = {"transport": nc.transport, "address": f"{nc.host}:{nc.port}" if nc.transport == "tcp" else "",
                 "connections": service.nc.connections, "result_seq": service.nc.result_seq}
    if bus is not None:
        out["can"] = {"interface": st.config.raw["axis"]["interface"], "channel": st.config.raw["axis"]["channel"],
                      "frames": bus.frames, "error_frames": bus.error_frames, "last_error": bus.last_error,
                      "receive_failures": bus.receive_failures}
    out["read_at"] = time.strftime("%Y-%m-%d %H:%M:%S")
    return out
