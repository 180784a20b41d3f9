"""Firmware update of the scanner head over USB DFU 1.1."""
from .host import DfuDisconnected, DfuError, DfuRefused, DfuTransport, DfuUpdater, PyUsbTransport
from .image import FirmwareImage, ImageError, build_image, check_image, parse_image
from .sim import SimDfuDevice

__all__ = [
    "DfuUpdater", "DfuTransport", "PyUsbTransport", "SimDfuDevice", "DfuError", "DfuRefused", "DfuDisconnected",
    "FirmwareImage", "ImageError", "build_image", "check_image", "parse_image",
]
