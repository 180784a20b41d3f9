"""Typed errors of the NC link."""
from __future__ import annotations


class NcLinkError(Exception):
    """Base of every NC-link error."""


class ResultDoesNotFit(NcLinkError, ValueError):
    """A result (or status) value has no room in the register map."""


class CommandRefused(NcLinkError):
    """Raised by the controller's ``on_command`` to refuse a command.

    ``error`` is a name of the map's ``command_error`` enum (for example
    ``"unknown_profile"``); the NC sees its code in ``status.command_error``.
    """

    def __init__(self, error: str, message: str = ""):
        self.error = error
        super().__init__(message or error)


class NcUnreachable(NcLinkError):
    """Push mode: the NC's Modbus server did not answer after all retries."""


class NcRejected(NcLinkError):
    """Push mode: the NC's server answered a write with a Modbus exception."""
