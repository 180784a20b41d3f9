"""A V4L2 camera in external-trigger mode, through OpenCV."""
from __future__ import annotations

import cv2
import numpy as np


class V4l2Camera:
    """Real backend: ``/dev/videoN`` opened with OpenCV's V4L2 capture.

    The camera is configured (trigger source, exposure) by its own tools or
    udev rules in ``deploy/``; here we only read the frames the hardware
    trigger produces. Mono formats (GREY / Y16) are returned as they come.
    """

    def __init__(self, name: str, device: str, size_px: tuple[int, int]):
        from firmware_host.cameras import CameraError

        self.name = name
        self._cap = cv2.VideoCapture(device, cv2.CAP_V4L2)
        if not self._cap.isOpened():
            raise CameraError(f"camera {name}: cannot open {device}")
        w, h = size_px
        self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
        self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
        self._cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        self._cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._size = (w, h)

    def arm(self) -> None:
        # Nothing to flush: with one driver buffer and a hardware trigger the
        # camera holds at most the frame of the trigger that comes next.
        pass

    def grab(self, timeout_s: float) -> np.ndarray:
        from firmware_host.cameras import CameraError, CameraTimeout

        self._cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(timeout_s * 1000))
        ok, frame = self._cap.read()
        if not ok or frame is None:
            raise CameraTimeout(f"camera {self.name}: no frame within {timeout_s} s of the trigger")
        if frame.ndim == 3:
            frame = frame[:, :, 0]
        if (frame.shape[1], frame.shape[0]) != self._size:
            raise CameraError(f"camera {self.name}: frame {frame.shape[1]}x{frame.shape[0]}, "
                              f"expected {self._size[0]}x{self._size[1]}")
        return frame

    def close(self) -> None:
        self._cap.release()
