"""The drive's units: what one position, velocity and acceleration unit of its objects is in degrees.

CiA 402's factor group says it where the drive has it: the feed constant 0x6092 (feed, sub 1, in
position units per driving-shaft revolutions, sub 2; the driving shaft is the gearbox output, the
work-head axis) gives the position units per axis revolution. The gear ratio 0x6091 (motor : shaft
revolutions) is the drive's own business between its motor encoder and that shaft: it is read and
reported, never needed. Without a feed constant the positions are the profile's encoder counts
(``drive.counts_per_rev``, gearing included). The drive wins where it says.

Velocities are position units per second, or per minute when the drive's velocity SI unit 0x60A9
(CiA 402-2; byte 3 the prefix as a power of ten, byte 2 the numerator, byte 1 the time unit in
CiA 303-2 notation: 0x03 second, 0x47 minute) says minute; its prefix is taken against that of
the position SI unit 0x60A8 (0 when absent). Accelerations are position units per second squared.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["DriveUnits", "UnitsError", "resolve_units", "SI_SECOND", "SI_MINUTE"]

SI_SECOND, SI_MINUTE = 0x03, 0x47  # CiA 303-2 notation index of the time units


class UnitsError(ValueError):
    """The drive's unit objects contradict each other or name a unit the axis does not convert."""


@dataclass(frozen=True)
class DriveUnits:
    """Drive units per axis degree (position, and velocity per deg/s); ``source`` says whence."""

    per_deg: float
    velocity_per_deg_s: float
    source: str
    gear_ratio: tuple[int, int] | None = None  # motor : shaft revolutions (0x6091), for the record

    def position(self, deg: float) -> int:
        """An angle (or acceleration, deg/s^2) in whole drive units."""
        return round(deg * self.per_deg)

    def velocity(self, deg_s: float) -> int:
        return round(deg_s * self.velocity_per_deg_s)

    def to_deg(self, units: float) -> float:
        return units / self.per_deg


def _signed8(byte: int) -> int:
    return byte - 256 if byte >= 128 else byte


def resolve_units(read: Callable[[int, int], int | None], counts_per_rev: int) -> DriveUnits:
    """The units from the drive's objects (``read(index, sub)`` is None where the drive has none)."""
    gear = (read(0x6091, 1), read(0x6091, 2))
    gear_ratio = gear if None not in gear else None
    feed, shaft_revs = read(0x6092, 1), read(0x6092, 2)
    if feed is not None and shaft_revs is not None:
        if not feed or not shaft_revs:
            raise UnitsError(f"feed constant 0x6092 = {feed} : {shaft_revs} (a zero)")
        per_rev, source = feed / shaft_revs, f"feed constant 0x6092 = {feed} units per {shaft_revs} rev"
    else:
        per_rev, source = float(counts_per_rev), f"profile counts_per_rev = {counts_per_rev}"
    per_deg = per_rev / 360.0
    velocity_per_deg_s = per_deg
    si_velocity = read(0x60A9, 0)
    if si_velocity is not None:
        si_position = read(0x60A8, 0)
        if si_position is not None and si_position >> 16 & 0xFF != si_velocity >> 16 & 0xFF:
            raise UnitsError(f"velocity SI unit 0x60A9 = 0x{si_velocity:08X} is not of the position's unit "
                             f"(0x60A8 = 0x{si_position:08X})")
        time_unit = si_velocity >> 8 & 0xFF
        per_s = {SI_SECOND: 1.0, SI_MINUTE: 60.0}.get(time_unit)
        if per_s is None:
            raise UnitsError(f"velocity SI unit 0x60A9 = 0x{si_velocity:08X}: time unit 0x{time_unit:02X} is "
                             "neither second (0x03) nor minute (0x47)")
        exponent = _signed8((si_position or 0) >> 24) - _signed8(si_velocity >> 24)
        velocity_per_deg_s = per_deg * per_s * 10.0 ** exponent
        source += f", velocity SI unit 0x60A9 = 0x{si_velocity:08X}"
    return DriveUnits(per_deg, velocity_per_deg_s, source, gear_ratio)
