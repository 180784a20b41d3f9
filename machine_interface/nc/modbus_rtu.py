"""Modbus RTU server transport: the serial line's framing, CRC, unit ids, broadcast.

Written here, over pyserial, rather than taken from pymodbus' serial server
for the same reason as modbus_tcp.py: pymodbus 3.16's server answers FC 7, 8
(diagnostics, listen-only included), 11, 17 and 43 with no public way to
refuse them, answers diagnostics sent to another unit id, leaves function
codes it has no frame size for unanswered (its RTU framer sizes a frame by
its function code), and drops broadcast writes. The PDUs are modbus_pdu.py's,
shared with TCP, and every request goes through the same ``execute``.

Reference: Modbus over Serial Line Specification v1.02 (2.1 broadcast,
2.5.1.1 framing and t3.5, 2.5.1.2 CRC). What the scanner does with each frame
is in docs/nc_link.md, "Modbus RTU: what the scanner does with every frame".
"""
from __future__ import annotations

import asyncio
import logging
import struct

import serial

from .modbus_pdu import WRITE_FCS, Execute, answer

__all__ = ["ModbusRtuLine", "crc16", "silence_s"]

log = logging.getLogger(__name__)

BROADCAST = 0
_MAX_ADU = 256   # unit id + PDU (253) + CRC (2), spec 2.5.1


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> bytes:
    """The CRC field of an RTU frame over ``data`` (unit id + PDU): CRC-16/MODBUS, low byte first."""
    crc = 0xFFFF
    for byte in data:
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ byte) & 0xFF]
    return struct.pack("<H", crc)


def silence_s(baudrate: int, bytesize: int, parity: str, stopbits: int) -> float:
    """t3.5, the silence that ends a frame: 3.5 character times, a fixed 1.75 ms above 19200 baud (2.5.1.1)."""
    if baudrate > 19200:
        return 0.00175
    return 3.5 * (1 + bytesize + (parity != "N") + stopbits) / baudrate


def _request_length(frame: bytes) -> int | None:
    """The length of an FC 3/4/6/16 request frame starting at ``frame[0]``, when its bytes so far tell."""
    if len(frame) < 2:
        return None
    if frame[1] in (3, 4, 6):
        return 8
    if frame[1] == 16 and len(frame) >= 7:
        return 9 + frame[6]
    return None


def split_frame(buffer: bytes, units: frozenset[int]) -> bytes | None:
    """The FC 3/4/6/16 request for one of ``units`` with a good CRC that ``buffer`` ends with, if any.

    Found at any offset, the way pymodbus hunts: bytes before it are line noise
    that no silence separated from it.
    """
    for start in range(max(0, len(buffer) - _MAX_ADU), len(buffer) - 3):
        frame = buffer[start:]
        if frame[0] in units and _request_length(frame) == len(frame) and crc16(frame[:-2]) == frame[-2:]:
            return frame
    return None


class ModbusRtuLine:
    """Answers the requests on one serial line for ``unit`` through ``execute``.

    A frame ends after ``silence_s`` without a byte; an FC 3/4/6/16 request
    for this unit (or a broadcast) with a good CRC is taken as soon as its
    last byte is in, without waiting for the silence. A frame with a CRC
    error, for another unit id, or shorter than 4 bytes is dropped unanswered.
    A broadcast (unit 0) FC 6/16 write is carried out and not answered; any
    other broadcast is dropped. Requests are answered one after the other.
    """

    def __init__(self, execute: Execute, *, port: str, unit: int, baudrate: int, parity: str, stopbits: int,
                 bytesize: int):
        self._execute = execute
        self.unit = unit
        self._units = frozenset({unit, BROADCAST})
        self._settings = dict(port=port, baudrate=baudrate, parity=parity, stopbits=stopbits, bytesize=bytesize)
        self.silence_s = silence_s(baudrate, bytesize, parity, stopbits)
        self._line: serial.Serial | None = None
        self._buffer = bytearray()
        self._overlong = False
        self._silence: asyncio.TimerHandle | None = None
        self._frames: asyncio.Queue[bytes] = asyncio.Queue()
        self._worker: asyncio.Task | None = None

    async def start(self) -> None:
        """Open the port; OSError (serial.SerialException is one) when it cannot be."""
        self._line = serial.Serial(timeout=0, **self._settings)
        loop = asyncio.get_running_loop()
        loop.add_reader(self._line.fileno(), self._on_readable)
        self._worker = asyncio.create_task(self._serve(), name="nc-rtu")

    async def stop(self) -> None:
        if self._line is None:
            return
        asyncio.get_running_loop().remove_reader(self._line.fileno())
        if self._silence:
            self._silence.cancel()
        self._worker.cancel()
        await asyncio.gather(self._worker, return_exceptions=True)
        self._line.close()
        self._line = None

    def _on_readable(self) -> None:
        try:
            data = self._line.read(self._line.in_waiting or 1)
        except (OSError, serial.SerialException) as exc:
            # the port is gone (adapter unplugged): stop reading rather than spin on an error
            log.error("NC link: serial port %s failed, no longer read: %s", self._settings["port"], exc)
            asyncio.get_running_loop().remove_reader(self._line.fileno())
            return
        if self._silence:
            self._silence.cancel()
        self._buffer += data
        frame = split_frame(bytes(self._buffer), self._units)
        if frame is not None:
            self._buffer.clear()
            self._overlong = False
            self._frames.put_nowait(frame)
            return
        if len(self._buffer) > _MAX_ADU:   # too long to be a frame: dropped, memory stays bounded
            self._buffer.clear()
            self._overlong = True
        self._silence = asyncio.get_running_loop().call_later(self.silence_s, self._end_of_frame)

    def _end_of_frame(self) -> None:
        frame = bytes(self._buffer)
        self._buffer.clear()
        self._silence = None
        overlong, self._overlong = self._overlong, False
        if not overlong and len(frame) >= 4 and frame[0] in self._units and crc16(frame[:-2]) == frame[-2:]:
            self._frames.put_nowait(frame)
        else:
            log.debug("NC link: RTU frame dropped (CRC, unit id or length): %s", frame.hex())

    async def _serve(self) -> None:
        while True:
            frame = await self._frames.get()
            unit, pdu = frame[0], frame[1:-2]
            try:
                if unit == BROADCAST:
                    if pdu[0] in WRITE_FCS:
                        await answer(self._execute, pdu)   # carried out; a broadcast is never answered
                    continue
                response = bytes((unit,)) + await answer(self._execute, pdu)
                self._line.write(response + crc16(response))
            except Exception:  # a fault of ours answering: this request gets no answer, the next ones do
                log.exception("NC link: internal error answering RTU request %s", frame.hex())
