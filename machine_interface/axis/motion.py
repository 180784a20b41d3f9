"""Motion profiles of a positioning axis (pure functions, no I/O).

Any consistent length unit works (the simulated drive uses encoder counts, the
driver degrees); times are seconds. A :class:`Trajectory` is a start state plus
segments of constant acceleration, which covers the trapezoidal profile
position move, the quick-stop ramp and the constant-velocity homing search.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Trajectory", "trapezoid", "move_time_s", "ramp_to_velocity"]


@dataclass(frozen=True)
class Trajectory:
    """Start position ``p0`` and velocity ``v0``, then ``(duration_s, acceleration)`` segments.

    The last segment may last ``math.inf`` (a constant-velocity search).
    After the end the trajectory holds its final position and velocity.
    """

    p0: float
    v0: float
    segments: tuple[tuple[float, float], ...]

    @property
    def duration_s(self) -> float:
        return sum(d for d, _ in self.segments)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """Position, velocity and acceleration ``t_s`` seconds after the start."""
        p, v = self.p0, self.v0
        for dur, acc in self.segments:
            if t_s <= dur:
                return p + v * t_s + 0.5 * acc * t_s * t_s, v + acc * t_s, acc
            p += v * dur + 0.5 * acc * dur * dur
            v += acc * dur
            t_s -= dur
        return p + v * t_s, v, 0.0


def trapezoid(p0: float, p1: float, v_max: float, accel: float, decel: float) -> Trajectory:
    """Move from rest at ``p0`` to rest at ``p1`` within the velocity and acceleration limits.

    A triangle when the distance is too short to reach ``v_max``.
    """
    dist = abs(p1 - p0)
    sign = 1.0 if p1 >= p0 else -1.0
    if dist == 0.0:
        return Trajectory(p0, 0.0, ())
    # Peak speed of the triangle: dist = v^2/(2a) + v^2/(2d).
    v_peak = min(v_max, math.sqrt(2.0 * dist * accel * decel / (accel + decel)))
    t_acc, t_dec = v_peak / accel, v_peak / decel
    t_cruise = (dist - 0.5 * v_peak * (t_acc + t_dec)) / v_peak
    segs = [(t_acc, sign * accel)]
    if t_cruise > 0.0:
        segs.append((t_cruise, 0.0))
    segs.append((t_dec, -sign * decel))
    return Trajectory(p0, 0.0, tuple(segs))


def move_time_s(distance: float, v_max: float, accel: float, decel: float) -> float:
    """Duration of the trapezoidal move over ``distance`` (either sign)."""
    return trapezoid(0.0, abs(distance), v_max, accel, decel).duration_s


def ramp_to_velocity(p0: float, v0: float, v1: float, accel: float, hold: bool = True) -> Trajectory:
    """Ramp from ``v0`` to ``v1`` at ``|accel|``; then cruise at ``v1`` forever if ``hold``.

    With ``v1 = 0`` this is a stop ramp (quick stop, halt, end of a search).
    """
    dur = abs(v1 - v0) / accel
    segs = [(dur, math.copysign(accel, v1 - v0))] if dur > 0.0 else []
    if hold and v1 != 0.0:
        segs.append((math.inf, 0.0))
    return Trajectory(p0, v0, tuple(segs))
