"""Where scanhead finds its data: the ``profiles/`` tree of the repository.

A service engineer may point ``SCANHEAD_PROFILES`` at another folder (for
example ``/etc/scanhead/profiles`` on the industrial PC).
"""
from __future__ import annotations

import os
from pathlib import Path


def profiles_dir() -> Path:
    """The profiles folder: ``$SCANHEAD_PROFILES`` or the repository's ``profiles/``."""
    env = os.environ.get("SCANHEAD_PROFILES")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "profiles"
