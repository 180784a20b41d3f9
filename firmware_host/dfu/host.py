"""Firmware update of the head over USB DFU 1.1 (host side).

The updater talks to a transport with pyusb's ``ctrl_transfer`` signature
(:class:`PyUsbTransport` for a real device, :class:`~.sim.SimDfuDevice` in
tests), so every request and every error path is the same in both.

Sequence: check the image (signature, hardware id) before touching the
device; DFU_DETACH and bus reset if the head runs its application; bring the
bootloader to dfuIDLE (CLRSTATUS / ABORT); DNLOAD blocks of ``wTransferSize``
with GETSTATUS after each, waiting ``bwPollTimeout`` while dfuDNBUSY; on a
stall or dfuERROR, CLRSTATUS and start the download again; a zero-length
DNLOAD starts manifestation, after which a manifestation-tolerant device
returns to dfuIDLE and the others wait for a reset.
"""
from __future__ import annotations

import errno
import logging
import time
from typing import Callable, Protocol

import usb.core
import usb.util

from ..profiles.signing import TrustedKeys
from .image import FirmwareImage, check_image, parse_image
from .protocol import REQ_IN, REQ_OUT, Functional, Request, State, Status

__all__ = ["DfuTransport", "DfuUpdater", "DfuError", "DfuRefused", "DfuDisconnected", "PyUsbTransport"]

log = logging.getLogger(__name__)

_MIN_POLL_S = 0.01  # what one busy poll counts at least towards busy_limit_s (a device announcing 0 ms)


class DfuError(Exception):
    """The update failed; the head keeps (and boots) its previous firmware."""


class DfuRefused(DfuError):
    """The image was refused (signature, hardware id, or by the bootloader)."""


class DfuDisconnected(DfuError):
    """The device left the bus (power loss, cable)."""


class DfuTransport(Protocol):
    interface: int
    functional: Functional

    def ctrl_transfer(self, bmRequestType: int, bRequest: int, wValue: int = 0, wIndex: int = 0,
                      data_or_wLength=None, timeout: int | None = None): ...

    def reset(self) -> None:
        """USB bus reset of the device."""

    def reconnect(self, timeout_s: float) -> None:
        """Find the device again after it re-enumerated (runtime <-> DFU mode)."""


class _Restart(Exception):
    """A recoverable device error: clear it and download again from block 0."""


class DfuUpdater:
    def __init__(self, transport: DfuTransport, trusted: TrustedKeys, hardware_id: str, *,
                 attempts: int = 3, timeout_ms: int = 2000, reconnect_s: float = 5.0, busy_limit_s: float = 30.0,
                 sleep: Callable[[float], None] = time.sleep):
        self.t, self.trusted, self.hardware_id = transport, trusted, hardware_id
        self.busy_limit_s = busy_limit_s  # of bwPollTimeout the device announces while busy, per wait
        self.attempts, self.timeout_ms, self.reconnect_s, self._sleep = attempts, timeout_ms, reconnect_s, sleep
        self.restarts = 0  # downloads started again after a device error

    def update(self, image: bytes) -> FirmwareImage:
        """Install ``image``; return what was installed or raise :class:`DfuError`."""
        reason = check_image(image, self.trusted, self.hardware_id)
        if reason:
            raise DfuRefused(f"image refused: {reason}")
        self._enter_dfu()
        try:
            for attempt in range(1, self.attempts + 1):
                try:
                    self._download(image)
                    self._manifest()
                    return parse_image(image)
                except _Restart as exc:
                    if attempt == self.attempts:
                        raise DfuError(f"download failed {attempt} times, last: {exc}") from None
                    log.warning("DFU: %s; clearing and starting again (%d/%d)", exc, attempt, self.attempts)
                    self.restarts += 1
                    self._to_idle()
        except DfuDisconnected:
            raise
        except DfuError:
            self._back_to_application()
            raise

    def _back_to_application(self) -> None:
        # nothing was activated: a reset boots the previous firmware again
        try:
            self._to_idle()
        except DfuError as exc:
            log.warning("DFU: %s; resetting anyway", exc)
        self.t.reset()
        self.t.reconnect(self.reconnect_s)

    # -- requests ------------------------------------------------------------
    def _ctrl(self, request: Request, value: int = 0, data=None):
        out = request not in (Request.GETSTATUS, Request.GETSTATE, Request.UPLOAD)
        try:
            return self.t.ctrl_transfer(REQ_OUT if out else REQ_IN, request, value, self.t.interface,
                                        data, self.timeout_ms)
        except usb.core.USBError as exc:
            if exc.errno == errno.ENODEV:
                raise DfuDisconnected(f"device gone during {request.name}") from None
            raise _Restart(f"{request.name} failed ({exc})") from None

    def get_status(self) -> tuple[Status, int, State]:
        raw = bytes(self._ctrl(Request.GETSTATUS, data=6))
        if len(raw) != 6:
            raise _Restart(f"GETSTATUS returned {len(raw)} bytes")
        try:
            return Status(raw[0]), int.from_bytes(raw[1:4], "little"), State(raw[4])
        except ValueError:
            raise _Restart(f"GETSTATUS returned unknown status/state {raw[0]}/{raw[4]}") from None

    def _wait_while(self, busy: tuple[State, ...]) -> tuple[Status, State]:
        status, poll_ms, state = self.get_status()
        waited_s = 0.0  # counted as the device announces it: our sleeps may be late, its clock is its own
        while state in busy:
            waited_s += max(poll_ms / 1000, _MIN_POLL_S)
            if waited_s > self.busy_limit_s:  # a device busy for ever (or announcing hours) is a device error
                raise _Restart(f"device still {state.name} after {waited_s:.1f} s of bwPollTimeout")
            self._sleep(poll_ms / 1000)  # bwPollTimeout: the device is not listening before
            status, poll_ms, state = self.get_status()
        return status, state

    # -- phases --------------------------------------------------------------
    def _enter_dfu(self) -> None:
        try:
            _, _, state = self.get_status()
        except _Restart:
            state = None
        if state in (State.APP_IDLE, State.APP_DETACH):
            if state is State.APP_IDLE:
                self._ctrl(Request.DETACH, self.t.functional.detach_timeout_ms, b"")
            if not self.t.functional.will_detach:
                self.t.reset()
            self.t.reconnect(self.reconnect_s)
        self._to_idle()

    def _to_idle(self) -> None:
        for _ in range(3):
            try:
                _, _, state = self.get_status()
                if state is State.DFU_IDLE:
                    return
                self._ctrl(Request.CLRSTATUS if state is State.DFU_ERROR else Request.ABORT, 0, b"")
            except _Restart as exc:  # a stalled request sets dfuERROR; the next round clears it
                log.warning("DFU: %s while going to dfuIDLE", exc)
        raise DfuError("device does not return to dfuIDLE")

    def _download(self, image: bytes) -> None:
        size = self.t.functional.transfer_size
        for block, off in enumerate(range(0, len(image), size)):
            self._ctrl(Request.DNLOAD, block & 0xFFFF, image[off:off + size])
            status, state = self._wait_while((State.DFU_DNLOAD_SYNC, State.DFU_DNBUSY))
            if state is not State.DFU_DNLOAD_IDLE or status is not Status.OK:
                raise _Restart(f"block {block}: {status.name} in {state.name}")

    def _manifest(self) -> None:
        self._ctrl(Request.DNLOAD, 0, b"")  # zero length: end of image, manifest
        try:
            status, state = self._wait_while((State.DFU_MANIFEST_SYNC, State.DFU_MANIFEST))
        except _Restart:
            if self.t.functional.manifestation_tolerant:
                raise
            status, state = Status.OK, State.DFU_MANIFEST_WAIT_RESET  # may not answer any more
        if state is State.DFU_ERROR:
            self._ctrl(Request.CLRSTATUS, 0, b"")
            raise DfuRefused(f"bootloader refused the image: {status.name}")
        if state not in (State.DFU_IDLE, State.DFU_MANIFEST_WAIT_RESET) or status is not Status.OK:
            raise _Restart(f"manifestation ended in {state.name} ({status.name})")
        self.t.reset()  # leave DFU mode: boot the new application
        self.t.reconnect(self.reconnect_s)


class PyUsbTransport:
    """A head on the USB bus, found by vendor/product id (runtime or DFU mode)."""

    def __init__(self, vendor_id: int, product_ids: tuple[int, ...], timeout_s: float = 0.0):
        self.vendor_id, self.product_ids = vendor_id, product_ids
        self._dev = None
        self.reconnect(timeout_s)

    def ctrl_transfer(self, bmRequestType, bRequest, wValue=0, wIndex=0, data_or_wLength=None, timeout=None):
        return self._dev.ctrl_transfer(bmRequestType, bRequest, wValue, wIndex, data_or_wLength, timeout)

    def reset(self) -> None:
        try:
            self._dev.reset()
        except usb.core.USBError as exc:  # a detaching device may be gone already
            log.info("USB reset: %s", exc)

    def reconnect(self, timeout_s: float) -> None:
        if self._dev is not None:
            usb.util.dispose_resources(self._dev)
        deadline = time.monotonic() + timeout_s
        while True:
            for dev in usb.core.find(find_all=True, idVendor=self.vendor_id):
                if dev.idProduct in self.product_ids:
                    for intf in dev.get_active_configuration():
                        if intf.bInterfaceClass == 0xFE and intf.bInterfaceSubClass == 0x01:
                            self._dev, self.interface = dev, intf.bInterfaceNumber
                            self.functional = Functional.find(bytes(intf.extra_descriptors))
                            return
            if time.monotonic() > deadline:
                raise DfuDisconnected(f"no DFU interface on {self.vendor_id:04x}:{self.product_ids}")
            time.sleep(0.1)
