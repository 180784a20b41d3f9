"""Simulated DFU 1.1 interface of the head behind pyusb's ``ctrl_transfer`` seam.

Runtime mode answers DETACH and GETSTATUS (appIDLE); after a bus reset the
bootloader runs the DFU state machine, writes each block into the inactive
firmware slot of the head's flash (:class:`~firmware_host.flash.FlashStore`),
verifies and activates the image at manifestation. Errors are raised as
pyusb raises them: a stall is ``USBError`` with ``errno.EPIPE`` (and the
device enters dfuERROR / errSTALLEDPKT as the spec says), a device that lost
power is ``USBError`` with ``errno.ENODEV``.

A GETSTATUS sent before the previous ``bwPollTimeout`` has elapsed is
stalled and counted in ``early_polls``, as a busy bootloader cannot answer.
"""
from __future__ import annotations

import errno
import random
import time
import zlib
from typing import Callable

import usb.core

from ..flash import PAGE_SIZE, FlashStore, Kind, PowerCut, StoreError
from .protocol import Functional, Request, State, Status

__all__ = ["SimDfuDevice"]

_APP = (State.APP_IDLE, State.APP_DETACH)
_DOWNLOADING = (State.DFU_DNLOAD_SYNC, State.DFU_DNBUSY, State.DFU_DNLOAD_IDLE, State.DFU_MANIFEST_SYNC,
                State.DFU_MANIFEST)


class SimDfuDevice:
    def __init__(self, store: FlashStore, *, transfer_size: int = 1024, poll_ms: int = 2, manifest_ms: int = 10,
                 manifestation_tolerant: bool = True, will_detach: bool = False, detach_timeout_ms: int = 1000,
                 seed: int = 0, stall_rate: float = 0.0, error_rate: float = 0.0,
                 on_bootloader: Callable[[], None] = lambda: None,
                 on_application: Callable[[], None] = lambda: None):
        if transfer_size % PAGE_SIZE:
            raise ValueError(f"transfer size {transfer_size} must be a multiple of the {PAGE_SIZE}-byte page")
        self.store = store
        self.interface = 0
        self.functional = Functional(0x01 | manifestation_tolerant << 2 | will_detach << 3,
                                     detach_timeout_ms, transfer_size)
        self.poll_ms, self.manifest_ms = poll_ms, manifest_ms
        self._rng = random.Random(seed)
        self.stall_rate, self.error_rate = stall_rate, error_rate
        self._on_bootloader, self._on_application = on_bootloader, on_application
        self._injected: list[tuple[Request, str, int | None]] = []
        self.early_polls = 0
        #: A bootloader that answers GETSTATUS during a download with these bytes (acting on it as usual).
        self.status_answer: bytes | None = None
        self.requests: list[tuple[float, Request, State]] = []  # (t, request, state before)
        self.power_on()

    def power_on(self) -> None:
        """Supply back (after a cut): the head boots its application."""
        self.state, self.status = State.APP_IDLE, Status.OK
        self._busy_until = 0.0
        self._pending: tuple[int, bytes] | None = None
        self._block = 0
        self._slot = 0
        self._length = 0
        self._crc = 0

    def inject(self, request: Request, fault: str = "stall", block: int | None = None) -> None:
        """One-shot fault at the next ``request`` (at download block ``block`` if given):
        ``stall`` (EPIPE) or ``error`` (the block's write fails: dfuERROR/errWRITE)."""
        self._injected.append((request, fault, block))

    # -- USB ------------------------------------------------------------------
    def reset(self) -> None:
        self._alive()
        if self.state is State.APP_DETACH:
            self._enter_bootloader()
        elif self.state not in _APP:
            self.power_on()
            self._on_application()

    def reconnect(self, timeout_s: float) -> None:
        self._alive()  # same object re-enumerates; a dead head does not come back by itself

    def ctrl_transfer(self, bmRequestType: int, bRequest: int, wValue: int = 0, wIndex: int = 0,
                      data_or_wLength=None, timeout: int | None = None):
        self._alive()
        req = Request(bRequest)
        self.requests.append((time.monotonic(), req, self.state))
        fault = self._fault(req, wValue)
        if fault == "stall" or (self.stall_rate and self._rng.random() < self.stall_rate):
            self._stall()
        downloading = self.state in _DOWNLOADING
        try:
            answer = self._handle(req, wValue, data_or_wLength, fault)
            if req is Request.GETSTATUS and downloading and self.status_answer is not None:
                return self.status_answer
            return answer
        except PowerCut:
            raise usb.core.USBError("No such device (it may have been disconnected)",
                                    errno=errno.ENODEV) from None

    # -- device ---------------------------------------------------------------
    def _alive(self) -> None:
        if not self.store.flash.powered:
            raise usb.core.USBError("No such device (it may have been disconnected)", errno=errno.ENODEV)

    def _fault(self, req: Request, value: int) -> str | None:
        # block n: the DNLOAD of block n, or the GETSTATUS that programs it
        at = value if req is Request.DNLOAD else self._block - 1 if self.state is State.DFU_DNLOAD_SYNC else None
        for i, (r, fault, block) in enumerate(self._injected):
            if r is req and (block is None or block == at):
                del self._injected[i]
                return fault
        return None

    def _stall(self, status: Status = Status.ERR_STALLEDPKT):
        if self.state not in _APP:
            self.state, self.status = State.DFU_ERROR, status
        raise usb.core.USBError("Pipe error", errno=errno.EPIPE)

    def _status_bytes(self, poll_ms: int = 0) -> bytes:
        return bytes([self.status]) + poll_ms.to_bytes(3, "little") + bytes([self.state, 0])

    def _enter_bootloader(self) -> None:
        self.state, self.status = State.DFU_IDLE, Status.OK
        self._on_bootloader()

    def _handle(self, req: Request, value: int, data, fault: str | None):
        st = self.state
        if st in _APP:
            if req is Request.GETSTATUS:
                return self._status_bytes()
            if req is Request.DETACH and st is State.APP_IDLE:
                self.state = State.APP_DETACH
                if self.functional.will_detach:
                    self._enter_bootloader()
                return 0
            self._stall()
        if req is Request.GETSTATUS:
            return self._get_status(fault)
        if req is Request.GETSTATE:
            return bytes([st])
        if req is Request.CLRSTATUS and st is State.DFU_ERROR:
            self.state, self.status = State.DFU_IDLE, Status.OK
            return 0
        if req is Request.ABORT and st in (State.DFU_IDLE, State.DFU_DNLOAD_IDLE, State.DFU_UPLOAD_IDLE):
            self.state = State.DFU_IDLE
            return 0
        if req is Request.DNLOAD and st in (State.DFU_IDLE, State.DFU_DNLOAD_IDLE):
            return self._dnload(value, bytes(data or b""))
        self._stall()

    def _dnload(self, block: int, data: bytes) -> int:
        if self.state is State.DFU_IDLE:
            if not data:
                self._stall(Status.ERR_NOTDONE)
            self._block, self._length, self._crc = 0, 0, 0
            self._slot = self.store.inactive_slot(Kind.FIRMWARE)
        if not data:
            self.state = State.DFU_MANIFEST_SYNC
            return 0
        if block != self._block & 0xFFFF or len(data) > self.functional.transfer_size:
            self._stall(Status.ERR_ADDRESS)
        self._pending = (self._length, data)
        self._block += 1
        self.state = State.DFU_DNLOAD_SYNC
        return len(data)

    def _get_status(self, fault: str | None) -> bytes:
        now = time.monotonic()
        if now < self._busy_until:
            self.early_polls += 1
            self._stall()
        if self.state is State.DFU_DNLOAD_SYNC:
            offset, data = self._pending
            try:
                if fault == "error" or (self.error_rate and self._rng.random() < self.error_rate):
                    raise StoreError("FLASH", "injected write error")
                self.store.erase(Kind.FIRMWARE, self._slot, offset, len(data))
                self.store.write(Kind.FIRMWARE, self._slot, offset, data)
            except StoreError:
                self.state, self.status = State.DFU_ERROR, Status.ERR_WRITE
                return self._status_bytes()
            self._length += len(data)
            self._crc = zlib.crc32(data, self._crc)
            self.state, self._busy_until = State.DFU_DNBUSY, now + self.poll_ms / 1000
            return self._status_bytes(self.poll_ms)
        if self.state is State.DFU_DNBUSY:
            self.state = State.DFU_DNLOAD_IDLE
        elif self.state is State.DFU_MANIFEST_SYNC:
            try:
                self.store.commit(Kind.FIRMWARE, self._slot, self._length, self._crc)
                self.store.activate(Kind.FIRMWARE, self._slot)
            except StoreError as exc:
                self.state = State.DFU_ERROR
                self.status = Status.ERR_VERIFY if exc.reason == "VERIFY" else Status.ERR_FILE
                return self._status_bytes()
            self.state, self._busy_until = State.DFU_MANIFEST, now + self.manifest_ms / 1000
            return self._status_bytes(self.manifest_ms)
        elif self.state is State.DFU_MANIFEST:
            self.state = State.DFU_IDLE if self.functional.manifestation_tolerant else State.DFU_MANIFEST_WAIT_RESET
        return self._status_bytes()
