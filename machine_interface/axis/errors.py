"""Typed errors of the rotary axis.

Every error carries the drive's EMCY code when one is known (``emcy_code``),
so the controller can show the operator the drive's own diagnosis.
"""
from __future__ import annotations


class AxisError(Exception):
    """Base of all axis errors; ``emcy_code`` is the drive's EMCY/0x603F code or None."""

    def __init__(self, message: str, emcy_code: int | None = None):
        self.emcy_code = emcy_code
        if emcy_code is not None:
            message = f"{message} (EMCY 0x{emcy_code:04X})"
        super().__init__(message)


class ConfigurationError(AxisError):
    """The drive did not accept its configuration, or is not the drive the profile describes."""


class BootTimeout(AxisError):
    """No boot-up message after RESET COMMUNICATION: the drive is absent or mute."""


class BusError(AxisError):
    """The CAN bus failed (bus-off, send failure, receive thread died)."""


class DriveFault(AxisError):
    """The drive faulted, rebooted, left NMT OPERATIONAL or OPERATION ENABLED; ``emcy_code`` names the cause.

    An EMCY alone is no fault (a warning, kept in ``CanopenAxis.warnings``): the drive's state says."""


class FollowingError(DriveFault):
    """The drive reported a following error (statusword bit 13 in profile position mode)."""


class HeartbeatLost(AxisError):
    """No heartbeat from the drive within the profile's heartbeat timeout."""


class EnableFailed(AxisError):
    """The drive never reached OPERATION ENABLED."""


class ModeNotConfirmed(AxisError):
    """The drive's mode display (0x6061) did not follow the requested mode (0x6060)."""


class HomingTimeout(AxisError):
    """Homing did not complete within the profile's homing timeout."""


class HomingFailed(AxisError):
    """The drive reported a homing error (statusword bit 13 in homing mode)."""


class TargetNotReached(AxisError):
    """A move did not end in the in-position window within its time limit."""


class NotHomed(AxisError):
    """A move was asked for before homing (or after a fault cleared the reference)."""


class AxisFaulted(AxisError):
    """The axis holds an earlier fault; ``cause`` is that error. Call ``reset()`` then ``home()``."""

    def __init__(self, cause: AxisError):
        self.cause = cause
        super().__init__(f"axis is faulted: {cause}")
        self.emcy_code = cause.emcy_code


class MoveAborted(AxisError):
    """A running move or homing was ended by ``stop()`` (not latched: no reset needed)."""
