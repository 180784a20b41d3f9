"""USB DFU 1.1 constants and the functional descriptor (DFU 1.1 spec, sections 4-6)."""
from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["Request", "State", "Status", "Functional", "REQ_OUT", "REQ_IN"]

REQ_OUT = 0x21  # class request, interface recipient, host to device
REQ_IN = 0xA1


class Request(IntEnum):
    DETACH = 0
    DNLOAD = 1
    UPLOAD = 2
    GETSTATUS = 3
    CLRSTATUS = 4
    GETSTATE = 5
    ABORT = 6


class State(IntEnum):
    APP_IDLE = 0
    APP_DETACH = 1
    DFU_IDLE = 2
    DFU_DNLOAD_SYNC = 3
    DFU_DNBUSY = 4
    DFU_DNLOAD_IDLE = 5
    DFU_MANIFEST_SYNC = 6
    DFU_MANIFEST = 7
    DFU_MANIFEST_WAIT_RESET = 8
    DFU_UPLOAD_IDLE = 9
    DFU_ERROR = 10


class Status(IntEnum):
    OK = 0x00
    ERR_TARGET = 0x01
    ERR_FILE = 0x02
    ERR_WRITE = 0x03
    ERR_ERASE = 0x04
    ERR_CHECK_ERASED = 0x05
    ERR_PROG = 0x06
    ERR_VERIFY = 0x07
    ERR_ADDRESS = 0x08
    ERR_NOTDONE = 0x09
    ERR_FIRMWARE = 0x0A
    ERR_VENDOR = 0x0B
    ERR_USBR = 0x0C
    ERR_POR = 0x0D
    ERR_UNKNOWN = 0x0E
    ERR_STALLEDPKT = 0x0F


_FUNC = struct.Struct("<BBBHHH")


@dataclass(frozen=True)
class Functional:
    """DFU functional descriptor (type 0x21)."""

    attributes: int
    detach_timeout_ms: int
    transfer_size: int
    dfu_version: int = 0x0110

    can_download = property(lambda self: bool(self.attributes & 0x01))
    manifestation_tolerant = property(lambda self: bool(self.attributes & 0x04))
    will_detach = property(lambda self: bool(self.attributes & 0x08))

    def to_bytes(self) -> bytes:
        return _FUNC.pack(9, 0x21, self.attributes, self.detach_timeout_ms, self.transfer_size, self.dfu_version)

    @classmethod
    def find(cls, extra: bytes) -> "Functional":
        """Parse the functional descriptor out of an interface's extra descriptors."""
        i = 0
        while i + 2 <= len(extra):
            length, dtype = extra[i], extra[i + 1]
            if length < 2:
                break
            if dtype == 0x21 and length >= 7:
                raw = bytes(extra[i:i + 9]).ljust(9, b"\x00")
                _, _, attrs, detach, size, version = _FUNC.unpack(raw)
                if size == 0:  # DNLOAD blocks of nothing would never end the image
                    raise ValueError("DFU functional descriptor announces wTransferSize 0")
                return cls(attrs, detach, size, version or 0x0100)
            i += length
        raise ValueError("interface has no DFU functional descriptor")
