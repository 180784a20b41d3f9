"""The camera backends' errors (a leaf module: every backend raises them)."""
from __future__ import annotations


class CameraError(RuntimeError):
    """A camera could not be opened or delivered an unusable frame."""


class CameraTimeout(CameraError):
    """No frame arrived within the timeout after a trigger (missed trigger)."""
