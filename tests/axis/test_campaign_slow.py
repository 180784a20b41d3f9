"""Long campaigns (SCANHEAD_SLOW=1): a full 360-step scan, and fault/recovery cycles on one bus."""
from __future__ import annotations

import os
import random

import pytest

from machine_interface.axis import AxisError

from .conftest import assert_no_further_motion

pytestmark = pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="long campaign: set SCANHEAD_SLOW=1")


def test_full_scan_lands_every_step_at_its_physical_angle(homed_rig, profile):
    sim, axis = homed_rig
    index = round(sim.true_position_deg / 360.0) * 360.0
    for k in range(361):
        measured = axis.move_to(float(k))
        assert measured == pytest.approx(k, abs=2 * profile.in_position_window_deg)
        physical = sim.true_position_deg - index - profile.homing_offset_deg
        assert physical == pytest.approx(k, abs=2 * profile.in_position_window_deg)


MOVE_FAULTS = [("fault_mid_move", {}), ("heartbeat_lost", {}), ("stall", {"short_deg": 0.3}),
               ("encoder_jump", {"deg": 4.0})]


def test_repeated_faults_always_stop_and_recover(homed_rig, profile):
    sim, axis = homed_rig
    rng = random.Random(11)
    for cycle in range(20):
        name, options = rng.choice(MOVE_FAULTS)
        sim.inject(name, **options)
        with pytest.raises(AxisError):
            axis.move_to(rng.uniform(200.0, 300.0) * rng.choice([-1, 1]))
        assert_no_further_motion(sim, hold_s=0.05)
        axis.reset()
        axis.home()
        assert axis.move_to(10.0) == pytest.approx(10.0, abs=2 * profile.in_position_window_deg), cycle
