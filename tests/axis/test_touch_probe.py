"""The CiA 402 touch probe (0x60B8/0x60B9/0x60BA, counter 0x60D5) on the drive twin over the virtual bus.

On the fly, each frame's angle is where the axis was at the trigger edge the
drive latched, not where it was when the host read the status.
"""
from __future__ import annotations

import threading

import pytest

from machine_interface.axis import ConfigurationError

from .conftest import wait_until


def _pulse(sim) -> tuple[float, float]:
    """One trigger pulse on probe input 1; the twin's true angle just before and just after the edge."""
    before = sim.true_position_deg
    sim.probe_input(True)
    after = sim.true_position_deg
    sim.probe_input(False)
    return before, after


def _take(axis, n: int, timeout_s: float = 2.0) -> list:
    """The latches as they arrive, until ``n`` are in (or the time is up)."""
    got: list = []
    wait_until(lambda: got.extend(axis.touch_probe_latches()) or len(got) >= n, timeout_s)
    return got


def test_latches_arrive_in_order_with_the_angle_at_each_edge(homed_rig):
    sim, axis = homed_rig
    axis.move_to(5.0)
    axis.arm_touch_probe()
    offset = axis.position_deg - sim.true_position_deg  # reported angle - physical angle (homing)
    edges = []
    mover = threading.Thread(target=axis.move_to, args=(95.0,))
    mover.start()
    try:
        assert wait_until(lambda: axis.position_deg is not None and axis.position_deg > 20.0, 5.0)
        for _ in range(5):   # while the axis turns
            edges.append(_pulse(sim))
            assert wait_until(lambda: sim.true_position_deg > edges[-1][1] + 3.0, 5.0)
    finally:
        mover.join()
    latches = _take(axis, 5)
    assert [la.missed for la in latches] == [0] * 5
    assert [la.count for la in latches] == [(latches[0].count + k) & 0xFFFF for k in range(5)]
    for la, (before, after) in zip(latches, edges):
        # the angle at the edge (encoder noise: 0.5 counts), not the one the status reads later
        assert before + offset - 1e-3 <= la.position_deg <= after + offset + 1e-3
    assert latches[-1].position_deg < axis.position_deg - 3.0
    assert axis.touch_probe_latches() == []


def test_no_latch_when_disarmed_and_a_lost_latch_is_counted(homed_rig):
    sim, axis = homed_rig
    _pulse(sim)                       # not armed: the drive latches nothing
    axis.arm_touch_probe()
    _pulse(sim)
    assert len(_take(axis, 1)) == 1
    axis.disarm_touch_probe()
    _pulse(sim)                       # disarmed again
    axis.arm_touch_probe()            # a new counting: the edge before does not count as lost
    sim.inject("probe_pdo_lost")      # the next latch's TPDO2 lost on the bus
    _pulse(sim)
    _pulse(sim)
    (la,) = _take(axis, 1)
    assert la.missed == 1


def test_a_drive_without_the_touch_probe_refuses_to_arm(make_rig):
    sim, axis = make_rig(sdo_abort={"index": 0x60B8, "access": "write", "code": 0x06020000})
    axis.home()
    with pytest.raises(ConfigurationError, match="0x60B8"):
        axis.arm_touch_probe()
