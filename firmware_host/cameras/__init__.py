"""Cameras of the scanner head: one small interface, a real backend, a twin.

The head's microcontroller fires the hardware trigger of both cameras
(``HeadLink.expose``); a camera backend only has to deliver the frame that
trigger produced. :meth:`CameraBackend.arm` is called before the trigger so a
stale frame from an earlier exposure can never be taken for this one.

- :class:`V4l2Camera` - a UVC/V4L2 machine-vision camera in external-trigger
  mode, through OpenCV's V4L2 capture.
- :class:`GenicamCamera` - a GigE Vision / USB3 Vision camera through
  Aravis (GenICam), on the head's hardware trigger line (docs/cameras.md).
- :class:`TwinCamera` - renders the frame with the optical twin at the
  simulated drive's physical shaft angle when the emulated head fires.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from firmware_host.cameras.errors import CameraError, CameraTimeout
from firmware_host.cameras.genicam_camera import CameraLost, GenicamCamera, GenicamSettings
from firmware_host.cameras.twin_camera import TwinCamera
from firmware_host.cameras.v4l2_camera import V4l2Camera

__all__ = ["CameraBackend", "CameraError", "CameraTimeout", "CameraLost", "GenicamCamera", "GenicamSettings",
           "V4l2Camera", "TwinCamera"]


class CameraBackend(Protocol):
    name: str

    def arm(self) -> None:
        """Drop any frame not yet collected; the next frame belongs to the next trigger."""

    def grab(self, timeout_s: float) -> np.ndarray:
        """The frame of the last trigger, (H, W) uint8/uint16; raises CameraTimeout."""

    def close(self) -> None: ...
