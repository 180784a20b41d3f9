"""Ed25519 signatures for profiles and firmware images.

A signed profile is the profile's TOML text followed by one comment line::

    # scanhead-signature: ed25519 key=<key id> sig=<base64 signature>

The signature covers every byte before that line, so the file stays valid
TOML for any reader while any change to it is detected. The key id is the
first 8 bytes (hex) of SHA-256 over the raw public key; the verifier looks it
up among its trusted keys (``profiles/keys/*.pub.pem`` on the host, keys built
into the firmware on the head).
"""
from __future__ import annotations

import base64
import hashlib
import re
from pathlib import Path
from typing import Mapping

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

__all__ = [
    "SignatureError", "key_id", "load_private_key", "load_public_keys", "sign_bytes",
    "verify_bytes", "sign_profile", "verify_profile", "split_signed", "TrustedKeys",
]

TrustedKeys = Mapping[str, Ed25519PublicKey]
_LINE = re.compile(rb"\n# scanhead-signature: ed25519 key=([0-9a-f]{16}) sig=([A-Za-z0-9+/=]+)\n\Z")


class SignatureError(Exception):
    """Data is unsigned, signed by an unknown key, or does not match its signature."""


def key_id(public: Ed25519PublicKey) -> str:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    if not isinstance(key, Ed25519PrivateKey):
        raise SignatureError(f"{path}: not an Ed25519 private key")
    return key


def load_public_keys(folder: str | Path) -> dict[str, Ed25519PublicKey]:
    """All ``*.pub.pem`` Ed25519 keys in ``folder`` by key id."""
    keys = {}
    for path in sorted(Path(folder).glob("*.pub.pem")):
        key = serialization.load_pem_public_key(path.read_bytes())
        if not isinstance(key, Ed25519PublicKey):
            raise SignatureError(f"{path}: not an Ed25519 public key")
        keys[key_id(key)] = key
    return keys


def sign_bytes(data: bytes, private: Ed25519PrivateKey) -> tuple[str, bytes]:
    return key_id(private.public_key()), private.sign(data)


def verify_bytes(data: bytes, kid: str, signature: bytes, trusted: TrustedKeys) -> None:
    key = trusted.get(kid)
    if key is None:
        raise SignatureError(f"signed by unknown key {kid}")
    try:
        key.verify(signature, data)
    except InvalidSignature:
        raise SignatureError(f"signature by key {kid} does not match the content") from None


def split_signed(data: bytes) -> tuple[bytes, str, bytes]:
    """``(body, key id, signature)`` of a signed profile; raise if there is no signature line."""
    cut = data.rfind(b"\n# scanhead-signature:")
    m = _LINE.match(data, cut) if cut >= 0 else None
    if m is None:
        raise SignatureError("not signed (no valid '# scanhead-signature:' last line)")
    try:
        sig = base64.b64decode(m.group(2), validate=True)
    except ValueError:
        raise SignatureError("signature is not valid base64") from None
    return data[:cut + 1], m.group(1).decode(), sig


def sign_profile(data: bytes, private: Ed25519PrivateKey) -> bytes:
    """Sign profile text, replacing an earlier signature line."""
    try:
        body = split_signed(data)[0]
    except SignatureError:
        body = data if data.endswith(b"\n") else data + b"\n"
    kid, sig = sign_bytes(body, private)
    return body + f"# scanhead-signature: ed25519 key={kid} sig={base64.b64encode(sig).decode()}\n".encode()


def verify_profile(data: bytes, trusted: TrustedKeys) -> bytes:
    """Return the signed body of ``data``; raise :class:`SignatureError` otherwise."""
    body, kid, sig = split_signed(data)
    verify_bytes(body, kid, sig, trusted)
    return body
