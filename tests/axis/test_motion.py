"""The trajectory generator shared by the twin (counts) and the driver's move timeouts (deg)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from machine_interface.axis.motion import move_time_s, ramp_to_velocity, trapezoid


def sample(traj, n=2001):
    t = np.linspace(0.0, traj.duration_s, n)
    return t, np.array([traj.at(float(x)) for x in t])


@pytest.mark.parametrize("p0, p1", [(0.0, 1.0), (10.0, -350.0), (5.0, 95.0)])
def test_trapezoid_ends_at_rest_on_target_within_limits(p0, p1):
    v, a, d = 360.0, 3600.0, 1800.0
    traj = trapezoid(p0, p1, v, a, d)
    _, pva = sample(traj)
    assert pva[0, 0] == pytest.approx(p0)
    assert pva[-1, 0] == pytest.approx(p1, abs=1e-9)
    assert pva[-1, 1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.abs(pva[:, 1]) <= v + 1e-9)
    assert np.all(np.abs(pva[:, 2]) <= max(a, d) + 1e-9)
    # Monotonic: a point-to-point move never overshoots in the demand.
    steps = np.diff(pva[:, 0]) * math.copysign(1.0, p1 - p0)
    assert np.all(steps >= -1e-12)
    after = traj.at(traj.duration_s + 1.0)
    assert after[0] == pytest.approx(p1) and after[1] == 0.0


def test_move_times_match_the_closed_form():
    # Triangle: t = 2 sqrt(d/a) for equal accel and decel.
    assert move_time_s(1.0, 360.0, 3600.0, 3600.0) == pytest.approx(2 * math.sqrt(1 / 3600))
    # Trapezoid: d/v + v/a.
    assert move_time_s(-180.0, 360.0, 3600.0, 3600.0) == pytest.approx(0.5 + 0.1)
    assert move_time_s(0.0, 360.0, 3600.0, 3600.0) == 0.0


def test_ramps_stop_and_hold():
    stop = ramp_to_velocity(0.0, 360.0, 0.0, 7200.0, hold=False)
    assert stop.duration_s == pytest.approx(0.05)
    assert stop.at(stop.duration_s)[0] == pytest.approx(0.5 * 360.0 * 0.05)
    search = ramp_to_velocity(0.0, 0.0, -90.0, 900.0)
    assert math.isinf(search.duration_s)
    p, v, a = search.at(2.0)
    assert v == -90.0 and a == 0.0 and p == pytest.approx(-90.0 * 2.0 + 0.5 * 90.0 * 0.1)
