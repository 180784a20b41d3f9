"""The NC link: Modbus registers the grinder NC reads and commands it writes.

See docs/nc_link.md (handshake, commands) and docs/nc_registers.md (the map).
"""
from .config import NcConfig, PushConfig, load_nc_config, load_push_config
from .errors import CommandRefused, NcLinkError, NcRejected, NcUnreachable, ResultDoesNotFit
from .push import NcPushClient
from .reader import ResultRead, read_result, read_words
from .register_map import STATES, Register, RegisterMap, load_register_map
from .server import Command, NcServer

__all__ = [
    "Command", "CommandRefused", "NcConfig", "NcLinkError", "NcPushClient", "NcRejected", "NcServer",
    "NcUnreachable", "PushConfig", "Register", "RegisterMap", "ResultDoesNotFit", "ResultRead", "STATES",
    "load_nc_config", "load_push_config", "load_register_map", "read_result", "read_words",
]
