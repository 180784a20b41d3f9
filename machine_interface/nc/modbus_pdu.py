"""Modbus PDUs of the NC link, whatever carries them (modbus_tcp.py, modbus_rtu.py).

Only FC 3, 4, 6 and 16 are served; everything else is *illegal function*.
The exception function code is always the request's plus 0x80. The
application (addresses, values, commands) is the ``execute`` callable the
NcServer passes. Reference: Modbus Application Protocol Specification v1.1b3
(PDUs and exceptions: sections 6.3, 6.4, 6.6, 6.12, 7).
"""
from __future__ import annotations

import struct
from enum import IntEnum
from typing import Awaitable, Callable

__all__ = ["Execute", "ExceptionCode", "MAX_PDU", "READ_FCS", "WRITE_FCS", "answer", "encode_response",
           "exception_response", "parse_request"]

READ_FCS = (3, 4)
WRITE_FCS = (6, 16)
MAX_READ = 125        # registers per FC 3 / FC 4 request (spec 6.3, 6.4)
MAX_WRITE = 123       # registers per FC 16 request (spec 6.12)
MAX_PDU = 253         # bytes (spec 4.1)


class ExceptionCode(IntEnum):
    ILLEGAL_FUNCTION = 0x01
    ILLEGAL_ADDRESS = 0x02
    ILLEGAL_VALUE = 0x03
    DEVICE_FAILURE = 0x04
    GATEWAY_NO_RESPONSE = 0x0B


# execute(function_code, address, count, values) -> registers read (FC 3/4), None (write done) or an exception
Execute = Callable[[int, int, int, "list[int] | None"], Awaitable["list[int] | ExceptionCode | None"]]


def parse_request(pdu: bytes) -> tuple[int, int, int, list[int] | None] | ExceptionCode:
    """A request PDU as (function code, address, count, values to write or None), or the exception to answer.

    Only the structure is checked here (length, quantity, byte count); address
    ranges and values are the application's.
    """
    fc = pdu[0]
    body = pdu[1:]
    if fc in READ_FCS:
        if len(body) != 4:
            return ExceptionCode.ILLEGAL_VALUE
        address, count = struct.unpack(">HH", body)
        if not 1 <= count <= MAX_READ:
            return ExceptionCode.ILLEGAL_VALUE
        return fc, address, count, None
    if fc == 6:
        if len(body) != 4:
            return ExceptionCode.ILLEGAL_VALUE
        address, value = struct.unpack(">HH", body)
        return fc, address, 1, [value]
    if fc == 16:
        if len(body) < 5:
            return ExceptionCode.ILLEGAL_VALUE
        address, count, nbytes = struct.unpack(">HHB", body[:5])
        if not 1 <= count <= MAX_WRITE or nbytes != 2 * count or len(body) != 5 + nbytes:
            return ExceptionCode.ILLEGAL_VALUE
        return fc, address, count, list(struct.unpack(f">{count}H", body[5:]))
    return ExceptionCode.ILLEGAL_FUNCTION


def exception_response(fc: int, code: ExceptionCode) -> bytes:
    """Exception PDU: always the request's function code plus 0x80 (spec 7), then the code."""
    return bytes(((fc | 0x80) & 0xFF, code))


def encode_response(fc: int, address: int, count: int, values: list[int] | None,
                    outcome: list[int] | ExceptionCode | None) -> bytes:
    """The response PDU to a request parsed by :func:`parse_request`."""
    if isinstance(outcome, ExceptionCode):
        return exception_response(fc, outcome)
    if fc in READ_FCS:
        return struct.pack(f">BB{count}H", fc, 2 * count, *outcome)
    if fc == 6:
        return struct.pack(">BHH", fc, address, values[0])
    return struct.pack(">BHH", fc, address, count)


async def answer(execute: Execute, pdu: bytes) -> bytes:
    """The response PDU to a request PDU (at least one byte), carried out through ``execute``."""
    request = parse_request(pdu)
    if isinstance(request, ExceptionCode):
        return exception_response(pdu[0], request)
    fc, address, count, values = request
    return encode_response(fc, address, count, values, await execute(fc, address, count, values))
