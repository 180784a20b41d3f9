"""Cameras of the scanner head: one small interface, a real backend, a twin.

The head's microcontroller fires the hardware trigger of both cameras
(``HeadLink.expose``); a camera backend only has to deliver the frame that
trigger produced. :meth:`CameraBackend.arm` is called before the trigger so a
stale frame from an earlier exposure can never be taken for this one.

- :class:`V4l2Camera` - a UVC/V4L2 machine-vision camera in external-trigger
  mode, through OpenCV's V4L2 capture.
- :class:`TwinCamera` - renders the frame with the optical twin at the
  simulated drive's physical shaft angle when the emulated head fires.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from firmware_host.cameras.twin_camera import TwinCamera
from firmware_host.cameras.v4l2_camera import V4l2Camera

__all__ = ["CameraBackend", "CameraError", "CameraTimeout", "V4l2Camera", "TwinCamera"]


class CameraError(RuntimeError):
    """A camera could not be opened or delivered an unusable frame."""


class CameraTimeout(CameraError):
    """No frame arrived within the timeout after a trigger (missed trigger)."""


class CameraBackend(Protocol):
    name: str

    def arm(self) -> None:
        """Drop any frame not yet collected; the next frame belongs to the next trigger."""

    def grab(self, timeout_s: float) -> np.ndarray:
        """The frame of the last trigger, (H, W) uint8/uint16; raises CameraTimeout."""

    def close(self) -> None: ...
