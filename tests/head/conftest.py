"""Fixtures: an emulated head on a real pseudo-terminal, the host link on it, the test key.

Every emulator made here is checked at teardown: whatever the test did or
however it failed, the laser must be off.
"""
from __future__ import annotations

import pytest

from firmware_host.head import HeadEmulator, HeadLink
from firmware_host.profiles.signing import load_private_key, load_public_keys
from scanner.paths import profiles_dir

KEYS = profiles_dir() / "keys"


@pytest.fixture
def make_emulator(tmp_path):
    made = []

    def make(name: str = "flash.bin", **kw) -> HeadEmulator:
        emu = HeadEmulator(tmp_path / name, **kw)
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.close()
        assert not emu.laser_on, "emulated laser left on"


@pytest.fixture
def emu(make_emulator):
    return make_emulator()


@pytest.fixture
def link(emu):
    head = HeadLink(emu.start(), timeout_s=0.2)
    yield head
    head.close()
    assert not emu.laser_on


@pytest.fixture(scope="session")
def test_key():
    return load_private_key(KEYS / "TEST-KEY-NOT-SECRET.pem")


@pytest.fixture(scope="session")
def trusted():
    return load_public_keys(KEYS)
