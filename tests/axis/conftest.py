"""Fixtures: the simulated drive on a python-can virtual channel and the real driver on it."""
from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from pathlib import Path

import pytest

from machine_interface.axis import SimulatedDrive, load_drive_profile, open_axis

FAST_PROFILE = Path(__file__).with_name("fast_drive.toml")
_channels = itertools.count()


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Every test must leave no thread of the driver, the twin or python-can behind."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        extra = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not extra:
            return
        time.sleep(0.02)
    pytest.fail(f"threads left running: {[t.name for t in extra]}")


@pytest.fixture
def profile():
    return load_drive_profile(FAST_PROFILE)


@pytest.fixture
def channel():
    return f"axis-test-{next(_channels)}"


@pytest.fixture
def make_rig(channel, profile):
    """``make_rig(seed=0, profile_changes={}, **twin_options) -> (sim, axis)``, torn down after."""
    opened = []

    def make(seed=0, profile_changes=None, **twin_options):
        prof = dataclasses.replace(profile, **(profile_changes or {}))
        sim = SimulatedDrive(channel, prof, seed=seed, **twin_options).start()
        opened.append(sim)
        axis = open_axis(prof, "virtual", channel)
        opened.append(axis)
        return sim, axis

    yield make
    for thing in reversed(opened):
        thing.close() if hasattr(thing, "close") else thing.stop()


@pytest.fixture
def rig(make_rig):
    return make_rig(seed=1)


@pytest.fixture
def homed_rig(rig):
    sim, axis = rig
    axis.home()
    return sim, axis


def wait_until(cond, timeout_s=1.0):
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def assert_no_further_motion(sim, hold_s=0.15):
    """The drive ends unpowered (or standing) and the shaft stays where it is."""
    assert wait_until(lambda: not sim.power_on, 1.0), f"drive still powered: {sim.state}"
    before = sim.true_position_deg
    time.sleep(hold_s)
    assert sim.true_position_deg == pytest.approx(before, abs=1e-9)
