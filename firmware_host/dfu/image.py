"""Signed firmware image of the head (what DFU downloads and the bootloader checks).

Layout (little endian)::

    magic "SHFW" | format:u16 = 1 | reserved:u16 | hardware_id: 16 bytes, NUL padded
    | version major, minor, patch: u16 x3 | reserved:u16 | payload_len:u32 | payload_crc32:u32
    payload
    key id: 8 bytes | Ed25519 signature: 64 bytes over header + payload
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from ..profiles.signing import SignatureError, TrustedKeys, sign_bytes, verify_bytes

__all__ = ["FirmwareImage", "ImageError", "build_image", "parse_image", "check_image"]

_HDR = struct.Struct("<4sHH16sHHHHII")
_MAGIC = b"SHFW"
_TRAILER = 8 + 64


class ImageError(ValueError):
    """Not a well-formed firmware image."""


@dataclass(frozen=True)
class FirmwareImage:
    hardware_id: str
    version: tuple[int, int, int]
    payload: bytes
    key_id: str
    signature: bytes
    signed: bytes  # header + payload, what the signature covers


def build_image(payload: bytes, hardware_id: str, version: tuple[int, int, int],
                private: Ed25519PrivateKey) -> bytes:
    hwid = hardware_id.encode()
    if len(hwid) > 16:
        raise ValueError(f"hardware id {hardware_id!r} longer than 16 bytes")
    signed = _HDR.pack(_MAGIC, 1, 0, hwid, *version, 0, len(payload), zlib.crc32(payload)) + payload
    kid, sig = sign_bytes(signed, private)
    return signed + bytes.fromhex(kid) + sig


def parse_image(data: bytes) -> FirmwareImage:
    if len(data) < _HDR.size + _TRAILER:
        raise ImageError(f"{len(data)} bytes is too short for a firmware image")
    magic, fmt, _, hwid, major, minor, patch, _, length, crc = _HDR.unpack_from(data)
    if magic != _MAGIC or fmt != 1:
        raise ImageError("not a scanhead firmware image (magic/format)")
    if len(data) != _HDR.size + length + _TRAILER:
        raise ImageError(f"image is {len(data)} bytes, header says {_HDR.size + length + _TRAILER}")
    payload = data[_HDR.size:_HDR.size + length]
    if zlib.crc32(payload) != crc:
        raise ImageError("payload CRC mismatch")
    end = _HDR.size + length
    return FirmwareImage(hwid.rstrip(b"\0").decode("ascii", "replace"), (major, minor, patch), payload,
                         data[end:end + 8].hex(), data[end + 8:], data[:end])


def check_image(data: bytes, trusted: TrustedKeys, hardware_id: str) -> str | None:
    """``None`` if the image may be installed on ``hardware_id``, else the reason."""
    try:
        image = parse_image(data)
        verify_bytes(image.signed, image.key_id, image.signature, trusted)
    except (ImageError, SignatureError) as exc:
        return str(exc)
    if image.hardware_id != hardware_id:
        return f"image is for hardware {image.hardware_id!r}, this head is {hardware_id!r}"
    return None
