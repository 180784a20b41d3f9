"""Service logins: the users file, password hashes (scrypt, ``cryptography``), login rate limits, CSRF tokens.

The users file (``web.credentials`` of the station, written by ``scanhead web-user``) is TOML::

    [users.service]
    scrypt = "scrypt$16384$8$1$<salt, base64>$<hash, base64>"

Only the hash is stored. A wrong user and a wrong password take the same time
(the hash is computed for an unknown user too) and get the same answer.
"""
from __future__ import annotations

import base64
import hmac
import os
import time
import tomllib
from collections import defaultdict, deque
from pathlib import Path

from cryptography.exceptions import InvalidKey
from cryptography.hazmat.primitives.kdf.scrypt import Scrypt

__all__ = ["hash_password", "verify_password", "Users", "RateLimiter", "new_token", "tokens_equal"]

# scrypt cost (RFC 7914): n = 2**14, r = 8, p = 1 takes ~50 ms and 16 MiB per check
_N, _R, _P, _LEN = 2 ** 14, 8, 1, 32


def _b64(b: bytes) -> str:
    return base64.b64encode(b).decode("ascii")


def hash_password(password: str) -> str:
    salt = os.urandom(16)
    key = Scrypt(salt=salt, length=_LEN, n=_N, r=_R, p=_P).derive(password.encode())
    return f"scrypt${_N}${_R}${_P}${_b64(salt)}${_b64(key)}"


def verify_password(password: str, stored: str) -> bool:
    try:
        kind, n, r, p, salt, key = stored.split("$")
        if kind != "scrypt":
            return False
        salt_b, key_b = base64.b64decode(salt), base64.b64decode(key)
        Scrypt(salt=salt_b, length=len(key_b), n=int(n), r=int(r), p=int(p)).verify(password.encode(), key_b)
        return True
    except (InvalidKey, ValueError):
        return False


_DUMMY = hash_password(os.urandom(8).hex())  # checked for an unknown user: same time as a known one


class Users:
    """The users file, read on every login (an edited file counts at once, no restart)."""

    def __init__(self, path: Path | None):
        self.path = path

    def _load(self) -> dict[str, str]:
        if self.path is None or not self.path.exists():
            return {}
        with self.path.open("rb") as f:
            doc = tomllib.load(f)
        users = doc.get("users", {})
        return {name: u["scrypt"] for name, u in users.items() if isinstance(u, dict) and isinstance(u.get("scrypt"), str)}

    @property
    def configured(self) -> bool:
        return bool(self._load())

    def check(self, user: str, password: str) -> bool:
        stored = self._load().get(user)
        ok = verify_password(password, stored or _DUMMY)
        return ok and stored is not None

    def set(self, user: str, password: str) -> None:
        """Add or replace a user (the file is rewritten; other users kept)."""
        users = self._load()
        users[user] = hash_password(password)
        text = "# scanhead service users (scanhead web-user); scrypt hashes only\n" + "".join(
            f'\n[users."{name}"]\nscrypt = "{h}"\n' for name, h in sorted(users.items()))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        if self.path.exists():  # keep who may read it (deploy/install.sh: root, group scanhead, 0640)
            st = self.path.stat()
            os.chown(tmp, st.st_uid, st.st_gid)
            os.chmod(tmp, st.st_mode & 0o7777)
        else:
            os.chmod(tmp, 0o600)
        os.replace(tmp, self.path)


class RateLimiter:
    """At most ``per_min`` failed logins per client address in any 60 s (counted on the monotonic clock)."""

    def __init__(self, per_min: int, clock=time.monotonic):
        self.per_min, self.clock = per_min, clock
        self._fails: dict[str, deque[float]] = defaultdict(deque)

    def _recent(self, key: str) -> deque[float]:
        q, now = self._fails[key], self.clock()
        while q and now - q[0] >= 60.0:
            q.popleft()
        return q

    def blocked(self, key: str) -> float:
        """Seconds until ``key`` may try again (0: now)."""
        q = self._recent(key)
        return 60.0 - (self.clock() - q[0]) if len(q) >= self.per_min else 0.0

    def failed(self, key: str) -> None:
        self._recent(key).append(self.clock())


def new_token() -> str:
    return base64.urlsafe_b64encode(os.urandom(24)).decode("ascii")


def tokens_equal(a: str | None, b: str | None) -> bool:
    return bool(a) and bool(b) and hmac.compare_digest(a, b)
