"""Drive profile: what the axis driver writes to the drive, as validated data.

A drive profile is a TOML file in ``profiles/drives/`` (see
``profiles/drives/rotary_axis.toml``); angles are in degrees of the work-head
axis, the conversion to encoder counts is ``counts_per_rev`` (gearing
included) unless the drive has a feed constant (``units.py``). The object
dictionary file is named relative to the profile.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from scanner.paths import profiles_dir
from scanner.toml_schema import Field, SchemaError, Table, load_toml

__all__ = ["DriveProfile", "load_drive_profile", "default_profile_path", "DRIVE_PROFILE_SCHEMA"]

# Homing methods the driver knows how to supervise (CiA 402-2): index pulse in
# either direction, and "current position" (35 in old, 37 in new numbering).
HOMING_METHODS = (33, 34, 35, 37)

# How the status reaches the axis, in the order "auto" tries them (docs/axis.md).
STATUS_TRANSMISSIONS = ("auto", "event", "sync", "poll")

DRIVE_PROFILE_SCHEMA = Table({
    "drive": Table({
        "node_id": Field(int, min=1, max=127),
        "eds": Field(str, doc="object dictionary file, relative to the profile"),
        "counts_per_rev": Field(int, min=1, doc="encoder counts per axis revolution"),
    }),
    "motion": Table({
        "velocity_deg_s": Field(float, gt=0, unit="deg/s"),
        "acceleration_deg_s2": Field(float, gt=0, unit="deg/s^2"),
        "deceleration_deg_s2": Field(float, gt=0, unit="deg/s^2"),
        "quick_stop_deceleration_deg_s2": Field(float, gt=0, unit="deg/s^2"),
        "in_position_window_deg": Field(float, gt=0, unit="deg"),
        "in_position_time_ms": Field(int, min=0, max=65535, default=0, unit="ms"),
        "following_error_window_deg": Field(float, gt=0, unit="deg"),
        "following_error_timeout_ms": Field(int, min=0, max=65535, unit="ms"),
        "settle_timeout_s": Field(float, gt=0, unit="s",
                                  doc="allowed beyond the planned motion time of a move"),
    }),
    "homing": Table({
        "method": Field(int, choices=HOMING_METHODS),
        "offset_deg": Field(float, default=0.0, unit="deg",
                            doc="reported 0 is physical 0 (the index mark) + offset"),
        "velocity_deg_s": Field(float, gt=0, unit="deg/s",
                                doc="index search speed (0x6099:1 and :2)"),
        "acceleration_deg_s2": Field(float, gt=0, unit="deg/s^2"),
        "timeout_s": Field(float, gt=0, unit="s"),
    }),
    "supervision": Table({
        "heartbeat_period_ms": Field(int, min=1, max=65535, unit="ms"),
        "heartbeat_timeout_ms": Field(int, min=1, unit="ms"),
        "status_event_timer_ms": Field(int, min=1, max=65535, unit="ms",
                                       doc="status period: TPDO1 event timer, SYNC period or SDO poll period"),
        "status_transmission": Field(str, default="auto", choices=STATUS_TRANSMISSIONS,
                                     doc="how the drive sends its status; auto tries event, sync, poll"),
        "status_inhibit_time_ms": Field(float, min=0.0, max=6553.5, default=0.0, unit="ms",
                                        doc="TPDO1 inhibit time (0x1800:03, in 100 us) when event-driven"),
        "master_node_id": Field(int, min=1, max=127, default=127,
                                doc="heartbeat id of this controller"),
        "master_heartbeat_period_ms": Field(int, min=1, max=65535, unit="ms"),
        "master_heartbeat_timeout_ms": Field(int, min=1, max=65535, unit="ms",
                                             doc="drive faults (0x8130) without our heartbeat"),
        "boot_timeout_s": Field(float, gt=0, unit="s"),
        "state_timeout_s": Field(float, gt=0, unit="s"),
        "mode_timeout_s": Field(float, gt=0, unit="s"),
        "sdo_timeout_s": Field(float, gt=0, max=10.0, default=0.3, unit="s",
                               doc="wait for each SDO answer; also the quiet time before a retry"),
        "sdo_retries": Field(int, min=0, max=10, default=2,
                             doc="further tries of an SDO transfer that got no (or a stray) answer"),
    }),
})


@dataclass(frozen=True)
class DriveProfile:
    """A validated drive profile; angles in degrees, times as named."""

    source: str
    node_id: int
    eds_path: Path
    counts_per_rev: int
    velocity_deg_s: float
    acceleration_deg_s2: float
    deceleration_deg_s2: float
    quick_stop_deceleration_deg_s2: float
    in_position_window_deg: float
    in_position_time_ms: int
    following_error_window_deg: float
    following_error_timeout_ms: int
    settle_timeout_s: float
    homing_method: int
    homing_offset_deg: float
    homing_velocity_deg_s: float
    homing_acceleration_deg_s2: float
    homing_timeout_s: float
    heartbeat_period_ms: int
    heartbeat_timeout_ms: int
    status_event_timer_ms: int
    status_transmission: str
    status_inhibit_time_ms: float
    master_node_id: int
    master_heartbeat_period_ms: int
    master_heartbeat_timeout_ms: int
    boot_timeout_s: float
    state_timeout_s: float
    mode_timeout_s: float
    sdo_timeout_s: float
    sdo_retries: int

    @property
    def counts_per_deg(self) -> float:
        return self.counts_per_rev / 360.0

    def to_counts(self, deg: float) -> int:
        """Degrees (angle, speed or acceleration) to whole encoder counts."""
        return round(deg * self.counts_per_deg)

    def to_deg(self, counts: float) -> float:
        return counts / self.counts_per_deg


def default_profile_path() -> Path:
    """The rotary axis drive profile shipped in ``profiles/drives/``."""
    return profiles_dir() / "drives" / "rotary_axis.toml"


def load_drive_profile(path: str | Path) -> DriveProfile:
    """Read and validate a drive profile; raises ``SchemaError`` with one clear line."""
    path = Path(path)
    d = load_toml(path, DRIVE_PROFILE_SCHEMA)
    drive, motion, homing, sup = d["drive"], d["motion"], d["homing"], d["supervision"]
    eds = (path.parent / drive["eds"]).resolve()
    if not eds.is_file():
        raise SchemaError(str(path), "drive.eds", f"file not found: {eds}")
    if sup["heartbeat_timeout_ms"] <= sup["heartbeat_period_ms"]:
        raise SchemaError(str(path), "supervision.heartbeat_timeout_ms",
                          f"must be > heartbeat_period_ms ({sup['heartbeat_period_ms']}),"
                          f" got {sup['heartbeat_timeout_ms']}")
    if sup["master_heartbeat_timeout_ms"] <= sup["master_heartbeat_period_ms"]:
        raise SchemaError(str(path), "supervision.master_heartbeat_timeout_ms",
                          f"must be > master_heartbeat_period_ms ({sup['master_heartbeat_period_ms']}),"
                          f" got {sup['master_heartbeat_timeout_ms']}")
    if sup["master_node_id"] == drive["node_id"]:
        raise SchemaError(str(path), "supervision.master_node_id", "must differ from drive.node_id")
    if motion["in_position_window_deg"] >= motion["following_error_window_deg"]:
        raise SchemaError(str(path), "motion.in_position_window_deg",
                          "must be smaller than following_error_window_deg")
    profile = DriveProfile(
        source=str(path), node_id=drive["node_id"], eds_path=eds,
        counts_per_rev=drive["counts_per_rev"],
        **motion,
        **{f"homing_{k}": v for k, v in homing.items()},
        **sup,
    )
    # The drive's objects are 32 bit: refuse limits that would overflow them.
    for section, values in (("motion", motion), ("homing", homing)):
        for key, value in values.items():
            if ("_deg_s" in key) and profile.to_counts(value) >= 2**32:
                raise SchemaError(str(path), f"{section}.{key}",
                                  f"too large for a 32-bit drive object, got {value}")
    return profile
