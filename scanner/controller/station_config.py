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
    "cameras": Table({}, allow_extra=True, doc="one table per camera: device, trigger_bit[, genicam]"),
    "calibration": Field(str, doc="head calibration profile (cameras + laser plane)"),
    "nc": Field(str, doc="NC link configuration TOML"),
    "scan": Table({
        "exposure_us": Field(int, min=10, max=1_000_000),
        "laser_power_pct": Field(float, gt=0, max=100),
        "frame_timeout_s": Field(float, gt=0, max=60),
        "data_dir": Field(str, doc="where scans and results are kept (relative: to the working directory)"),
        "record_frames": Field(bool, default=True, doc="keep raw frames as a regrind-scan/1 folder"),
        "plots": Field(bool, default=True, doc="write the result's plots (PNG) and point cloud (PLY) beside it, "
                                              "for the web pages"),
        "record_full_frames": Field(bool, default=False,
                                    doc="record whole frames, not the crop of the band each line was found in"),
    }),
    "families": Table({}, allow_extra=True, doc="NC profile number -> tool family profile"),
    "corner_responses": Field(list, item=str, default=[],
                              doc="the head's corner responses, at most one per scan step: the one of a "
                                  "scan's step is applied to its stock removal"),
    "history": Table({
        "url": Field(str, default="", doc="SQLAlchemy URL of the scan history (postgresql+psycopg://...); "
                                          "empty: the SQLite file history.sqlite in data_dir"),
    }, required=False),
    "retention": Table({
        "recordings_days": Field(float, default=0.0, min=0, unit="d",
                                 doc="delete recordings older than this after each scan; 0: no age limit"),
        "recordings_max_gb": Field(float, default=0.0, min=0, unit="GB",
                                   doc="delete the oldest recordings while they take more; 0: no size limit"),
        "reserve_gb": Field(float, default=1.0, min=0, unit="GB",
                            doc="a scan does not start unless the disk keeps this free beyond its recording"),
    }, required=False),
    "web": Table({
        "enabled": Field(bool, default=True, doc="serve the web pages (scanhead serve)"),
        "host": Field(str, default="127.0.0.1", doc="address the pages are served on (loopback unless named)"),
        "port": Field(int, default=8080, min=0, max=65535, doc="TCP port; 0: any free port"),
        "credentials": Field(str, default="", doc="service users file (scanhead web-user), relative to the "
                                                  "profiles folder; empty: the service pages are closed"),
        "session_min": Field(float, default=30.0, gt=0, max=24 * 60, unit="min",
                             doc="a service login lasts this long"),
        "login_attempts_per_min": Field(int, default=5, min=1, max=1000,
                                        doc="failed logins allowed per client address and minute"),
        "behind_tls": Field(bool, default=False, doc="served through a TLS proxy (deploy/nginx): the session "
                                                     "cookie is sent over HTTPS only"),
    }, required=False),
    "sim": Table({
        "tool": Field(str, doc="twin tool preset or file"),
        "rig": Field(str, doc="twin rig preset"),
        "seed": Field(int, default=0),
    }, required=False),
})

_OPTIONAL_WITH_DEFAULTS = ("history", "retention", "web")
# [cameras.NAME.genicam]: a GenICam camera through Aravis (docs/cameras.md); omitted keys keep the camera's value.
_GENICAM = Table({
    "id": Field(str, doc="serial number or user-defined name (DeviceUserID) of the camera"),
    "address": Field(str, default="", doc="GigE: the camera's fixed IP, opened without discovery"),
    "pixel_format": Field(str, default="Mono8", choices=("Mono8", "Mono10", "Mono12", "Mono16")),
    "exposure_us": Field(float, required=False, gt=0, max=1_000_000, doc="default: scan.exposure_us"),
    "gain_db": Field(float, required=False, min=0, max=48),
    "trigger_source": Field(str, default="Line0", doc="the input the head's trigger wire is on; 'Software' "
                                                      "only for a simulated camera"),
    "trigger_activation": Field(str, default="RisingEdge",
                                choices=("RisingEdge", "FallingEdge", "AnyEdge", "LevelHigh", "LevelLow")),
    "roi_px": Field(list, item=int, length=4, required=False, doc="x, y, width, height; default: the "
                                                                  "calibrated size at 0, 0"),
    "packet_size_bytes": Field(int, required=False, min=576, max=16_384, doc="GigE: 9000 with jumbo frames"),
    "packet_delay_ns": Field(int, required=False, min=0, max=1_000_000, doc="GigE inter-packet delay"),
    "packet_resend": Field(bool, default=True),
    "buffers": Field(int, default=8, min=2, max=64),
}, required=False)
_CAMERA = Table({
    "device": Field(str, doc="'genicam' ([cameras.NAME.genicam] then says which), a V4L2 device path, or "
                             "'twin' (simulated station)"),
    "trigger_bit": Field(int, min=0, max=7),
    "genicam": _GENICAM,
})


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

    def genicam_settings(self, camera: str):
        """The GenicamSettings of a ``device = "genicam"`` camera (exposure: the scan's unless given)."""
        from firmware_host.cameras.genicam_camera import GenicamSettings

        g = dict(self.raw["cameras"][camera]["genicam"])
        g.setdefault("exposure_us", float(self.raw["scan"]["exposure_us"]))
        if "roi_px" in g:
            g["roi_px"] = tuple(g["roi_px"])
        return GenicamSettings(**g)

    def corner_response_for(self, step_deg: float) -> Path | None:
        """The head's corner response calibrated at this scan step; None if the station has none."""
        return next((file for file, response in self.corner_responses
                     if response.not_for_scan(step_deg=step_deg) is None), None)

    @property
    def history_url(self) -> str:
        """The history's database URL: the station's, else SQLite in the data folder."""
        url = self.raw["history"]["url"]
        return url or f"sqlite:///{Path(self.raw['scan']['data_dir']).absolute() / 'history.sqlite'}"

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
    for name, c in raw["cameras"].items():
        if (c["device"] == "genicam") != ("genicam" in c):
            raise SchemaError(str(path), f"cameras.{name}", "device = 'genicam' and a [genicam] table go together")
    bits = [c["trigger_bit"] for c in raw["cameras"].values()]
    if len(set(bits)) != len(bits):
        raise SchemaError(str(path), "cameras", "two cameras share a trigger_bit")
    for number, rel in raw["families"].items():
        if not (number.isascii() and number.isdigit()) or not 1 <= int(number) <= 65535 or not isinstance(rel, str):
            raise SchemaError(str(path), f"families.{number}", "keys are profile numbers 1..65535, values paths")
    for name in _OPTIONAL_WITH_DEFAULTS:  # absent: every key's default
        raw[name] = _SCHEMA.fields[name].check(raw.get(name, {}), str(path), name)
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
