"""The rotary axis of the work head: a CiA 402 drive over CANopen, and its twin.

The controller uses the small :class:`Axis` interface; :func:`open_axis` gives a
:class:`CanopenAxis` on SocketCAN (``can0``) or, with ``interface="virtual"``,
on the channel of a running :class:`SimulatedDrive`. Same class, same code
path. See ``docs/axis.md``.
"""
from .canopen_axis import Axis, AxisStatus, CanopenAxis, ProbeLatch, open_axis
from .errors import (AxisError, AxisFaulted, BootTimeout, BusError, ConfigurationError,
                     DriveFault, EnableFailed, FollowingError, HeartbeatLost, HomingFailed,
                     HomingTimeout, ModeNotConfirmed, MoveAborted, NotHomed, TargetNotReached)
from .profile import DriveProfile, default_profile_path, load_drive_profile
from .sim import FAULTS, MoveRecord, SimulatedDrive

__all__ = [
    "Axis", "AxisStatus", "CanopenAxis", "ProbeLatch", "open_axis",
    "AxisError", "AxisFaulted", "BootTimeout", "BusError", "ConfigurationError", "DriveFault",
    "EnableFailed", "FollowingError", "HeartbeatLost", "HomingFailed", "HomingTimeout",
    "ModeNotConfirmed", "MoveAborted", "NotHomed", "TargetNotReached",
    "DriveProfile", "default_profile_path", "load_drive_profile",
    "FAULTS", "MoveRecord", "SimulatedDrive",
]
