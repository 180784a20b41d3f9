"""The station configuration: which devices this machine has and where they are.

A station file (``profiles/stations/*.toml``) names the drive profile, the CAN
interface, the head's serial port, the cameras, the head calibration, the NC
link, the tool families the NC can select by number and the head's corner
responses (``scanhead calibrate-corners``, one per scan step). Paths are relative to
the profiles folder. A ``[sim]`` table makes it a simulated station: the twins
are started and the same device classes are opened against them.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from scanner.paths import profiles_dir
from scanner.toml_schema import Field, SchemaError, Table, load_toml

__all__ = ["StationConfig", "load_station"]

_SCHEMA = Table({
    "name": Field(str, doc="shown in logs"),
    "axis": Table({
        "drive_profile": Field(str, doc="drive profile TOML, relative to the profiles folder"),
        "interface": Field(str, choices=("socketcan", "virtual"), doc="python-can interface"),
        "channel": Field(str, doc="CAN channel, e.g. can0"),
    }),
    "head": Table({
        "port": Field(str, doc="serial device or pyserial URL of the head MCU; 'sim' in a simulated station"),
        "baudrate": Field(int, default=115200, min=9600, max=4_000_000),
    }),
    "cameras": Table({}, allow_extra=True, doc="one table per camera: device, trigger_bit"),
    "calibration": Field(str, doc="head calibration profile (cameras + laser plane)"),
    "nc": Field(str, doc="NC link configuration TOML"),
    "scan": Table({
        "exposure_us": Field(int, min=10, max=1_000_000),
        "laser_power_pct": Field(float, gt=0, max=100),
        "frame_timeout_s": Field(float, gt=0, max=60),
        "data_dir": Field(str, doc="where scans and results are kept (relative: to the working directory)"),
        "record_frames": Field(bool, default=True, doc="keep raw frames as a regrind-scan/1 folder"),
        "record_full_frames": Field(bool, default=False,
                                    doc="record whole frames, not the crop of the band each line was found in"),
    }),
    "families": Table({}, allow_extra=True, doc="NC profile number -> tool family profile"),
    "corner_responses": Field(list, item=str, default=[],
                              doc="the head's corner responses, at most one per scan step: the one of a "
                                  "scan's step is applied to its stock removal"),
    "sim": Table({
        "tool": Field(str, doc="twin tool preset or file"),
        "rig": Field(str, doc="twin rig preset"),
        "seed": Field(int, default=0),
    }, required=False),
})

_CAMERA = Table({"device": Field(str), "trigger_bit": Field(int, min=0, max=7)})


@dataclass(frozen=True)
class StationConfig:
    source: Path
    raw: dict
    corner_responses: tuple[tuple[Path, Any], ...] = ()  # (file, CornerResponse), loaded and checked at start

    def path(self, rel: str) -> Path:
        """A profile path of this station, relative to the profiles folder."""
        p = Path(rel)
        return p if p.is_absolute() else profiles_dir() / p

    @property
    def simulated(self) -> bool:
        return "sim" in self.raw

    def corner_response_for(self, step_deg: float) -> Path | None:
        """The head's corner response calibrated at this scan step; None if the station has none."""
        return next((file for file, response in self.corner_responses
                     if response.not_for_scan(step_deg=step_deg) is None), None)

    def family_for(self, profile_number: int) -> Path | None:
        """The tool-family profile the NC selects by number; None if the station has none."""
        rel = self.raw["families"].get(str(profile_number))
        return None if rel is None else self.path(rel)


def load_station(path: str | Path) -> StationConfig:
    path = Path(path)
    if not path.exists() and not path.is_absolute():
        alt = profiles_dir() / "stations" / path.with_suffix(".toml").name
        path = alt if alt.exists() else path
    raw = load_toml(path, _SCHEMA)
    if not raw["cameras"]:
        raise SchemaError(str(path), "cameras", "at least one camera is needed")
    raw["cameras"] = {name: _CAMERA.check(c, str(path), f"cameras.{name}") for name, c in raw["cameras"].items()}
    bits = [c["trigger_bit"] for c in raw["cameras"].values()]
    if len(set(bits)) != len(bits):
        raise SchemaError(str(path), "cameras", "two cameras share a trigger_bit")
    for number, rel in raw["families"].items():
        if not (number.isascii() and number.isdigit()) or not 1 <= int(number) <= 65535 or not isinstance(rel, str):
            raise SchemaError(str(path), f"families.{number}", "keys are profile numbers 1..65535, values paths")
    config = StationConfig(path, raw)
    return replace(config, corner_responses=_corner_responses(config))


def _corner_responses(config: StationConfig) -> tuple[tuple[Path, Any], ...]:
    """Every corner response, loaded (a bad one fails at start, not after a scan), one per step."""
    from scanner.wear.corner_response import load_corner_response

    out, steps = [], {}
    for k, rel in enumerate(config.raw["corner_responses"]):
        try:
            response = load_corner_response(config.path(rel))
        except ValueError as exc:  # SchemaError is one
            raise SchemaError(str(config.source), f"corner_responses[{k}]", str(exc)) from None
        if response.step_deg in steps:
            raise SchemaError(str(config.source), f"corner_responses[{k}]",
                              f"{rel} and {steps[response.step_deg]} are both for a {response.step_deg:g} deg "
                              "step: one response per step")
        steps[response.step_deg] = rel
        out.append((config.path(rel), response))
    return tuple(out)
