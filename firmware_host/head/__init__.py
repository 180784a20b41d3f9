"""The scanner head's microcontroller: protocol, host link and emulated firmware."""
from .emulator import HeadEmulator, TriggerEvent
from .link import (
    HeadDisconnected, HeadError, HeadIdentity, HeadLink, HeadProtocolError, HeadRefused, HeadStatus,
    HeadTimeout, InterlockOpen,
)
from .protocol import ErrorCode, Fault

__all__ = [
    "HeadLink", "HeadEmulator", "TriggerEvent", "HeadIdentity", "HeadStatus", "HeadError", "HeadTimeout",
    "HeadDisconnected", "HeadProtocolError", "HeadRefused", "InterlockOpen", "ErrorCode", "Fault",
]
