"""The scanner head's microcontroller: protocol, host link and emulated firmware."""
from .emulator import HeadEmulator, TriggerEvent
from .link import (
    ExposureCut, HeadDisconnected, HeadError, HeadIdentity, HeadLink, HeadOvertemp, HeadProtocolError, HeadRefused,
    HeadReset, HeadStatus, HeadTimeout, InterlockOpen,
)
from .protocol import ErrorCode, Fault

__all__ = [
    "HeadLink", "HeadEmulator", "TriggerEvent", "HeadIdentity", "HeadStatus", "HeadError", "HeadTimeout",
    "HeadDisconnected", "HeadProtocolError", "HeadRefused", "InterlockOpen", "HeadOvertemp", "HeadReset",
    "ExposureCut", "ErrorCode", "Fault",
]
