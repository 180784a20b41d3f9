"""Schemas of the profiles this package owns: tool families and head calibration.

Tool families (``profiles/families/*.toml``) say how to scan and analyse a
kind of tool and what its nominal geometry is; head calibrations
(``profiles/heads/*.toml``) hold the cameras and the laser plane exactly in
the terms of ``regrind-scan/1`` (``docs/formats.md``): ``K``, ``dist``, ``R``,
``t`` per camera (machine to camera) and ``plane = [nx, ny, nz, d]`` with
``n . X = d`` in the machine frame. Drive profiles (``profiles/drives/``)
belong to ``machine_interface.axis``; :func:`parse_profile` runs its loader
on them when it exists. Keys are documented in ``docs/profiles.md``.
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from scanner.calibration import CalibrationError, HeadCalibration
from scanner.vision.params import VISION_SCHEMA
from scanner.toml_schema import Field, SchemaError, Table, load_toml, validate

__all__ = [
    "FAMILY_SCHEMA", "HEAD_SCHEMA", "PROFILE_FOLDERS", "load_family", "load_head_calibration",
    "parse_profile", "kind_of_path",
]

STRATEGIES = ("keep_length", "keep_diameter", "min_removal")

_num = Field(float)
FAMILY_SCHEMA = Table({
    "family": Table({
        "name": Field(str, doc="identifier, e.g. endmill-2f-d20"),
        "description": Field(str, required=False, default=""),
    }),
    "scan": Table({
        "step_deg": Field(float, gt=0, max=30, unit="deg", doc="axis step between frames"),
        "start_deg": Field(float, required=False, default=0.0, unit="deg"),
        "sweep_deg": Field(float, required=False, default=360.0, gt=0, max=720, unit="deg"),
        "exposure_us": Field(int, min=1, max=1_000_000, unit="us"),
        "laser_power_pct": Field(float, min=0, max=100, unit="%"),
    }),
    "sections": Table({
        "z_mm": Field(list, item=Field(float, gt=0), unit="mm", doc="section heights, analysed in this order"),
    }),
    # line extraction: method and its thresholds, the vision chain's own schema (all keys optional)
    "vision": Table(VISION_SCHEMA.fields, required=False),
    "strategy": Table({
        "default": Field(str, choices=STRATEGIES),
    }),
    "nominal": Table({
        "flutes": Field(int, min=1, max=64),
        "diameter_mm": Field(float, gt=0, unit="mm"),
        "rake_deg": Field(float, gt=-90, lt=90, unit="deg"),
        "clearance_deg": Field(float, gt=0, lt=90, unit="deg"),
        "wedge_deg": Field(float, gt=0, lt=180, unit="deg"),
        "helix_deg": Field(float, gt=-90, lt=90, unit="deg"),
    }),
    "tolerance": Table({
        "diameter_mm": Field(float, gt=0, unit="mm"),
        "angle_deg": Field(float, gt=0, unit="deg"),
    }),
})

_row3 = Field(list, item=_num, length=3)
_CAMERA = Table({
    "size": Field(list, item=Field(int, min=1), length=2, unit="px", doc="[width, height]"),
    "K": Field(list, item=_row3, length=3, doc="OpenCV camera matrix"),
    "dist": Field(list, item=_num, length=5, doc="[k1, k2, p1, p2, k3]"),
    "R": Field(list, item=_row3, length=3, doc="rotation machine -> camera"),
    "t": Field(list, item=_num, length=3, unit="mm", doc="translation machine -> camera"),
})
HEAD_SCHEMA = Table({
    "head": Table({
        "serial": Field(str, doc="head serial number this calibration belongs to"),
        "date": Field(str, required=False, default=""),
    }),
    "laser": Table({
        "plane": Field(list, item=_num, length=4, doc="[nx, ny, nz, d]: n . X = d, |n| = 1, mm"),
    }),
    # [cameras.<name>] tables, named as in regrind-scan/1; each checked by _CAMERA
    "cameras": Table({}, allow_extra=True),
})

#: Profile kind by folder under ``profiles/``.
PROFILE_FOLDERS = {"families": "family", "heads": "head", "drives": "drive"}


def _check_family(cfg: dict, source: str) -> dict:
    if not cfg["sections"]["z_mm"]:
        raise SchemaError(source, "sections.z_mm", "needs at least one height")
    n, tol = cfg["nominal"], cfg["tolerance"]["angle_deg"]
    total = n["rake_deg"] + n["clearance_deg"] + n["wedge_deg"]
    if abs(total - 90.0) > tol:  # geometry.md: alpha + beta + gamma = 90
        raise SchemaError(source, "nominal.wedge_deg",
                          f"rake + clearance + wedge must be 90 deg within {tol}, got {total:g}")
    return cfg


def _check_head(cfg: dict, source: str) -> dict:
    if not cfg["cameras"]:
        raise SchemaError(source, "cameras", "needs at least one [cameras.<name>] table")
    for name, raw in cfg["cameras"].items():
        cfg["cameras"][name] = _CAMERA.check(raw, source, f"cameras.{name}")
    try:  # the same checks (unit normal, K form, proper rotation) as a scan's calibration
        HeadCalibration.from_dict(cfg["laser"], cfg["cameras"])
    except CalibrationError as exc:
        raise SchemaError(source, exc.key, exc.problem) from None
    return cfg


_KINDS = {"family": (FAMILY_SCHEMA, _check_family), "head": (HEAD_SCHEMA, _check_head)}


def load_family(path: str | Path) -> dict:
    """Read and check a tool-family profile (signature line, if any, is a comment)."""
    return _check_family(load_toml(path, FAMILY_SCHEMA), str(path))


def load_head_calibration(path: str | Path) -> dict:
    """Read and check a head calibration profile."""
    return _check_head(load_toml(path, HEAD_SCHEMA), str(path))


def parse_profile(kind: str, data: bytes, source: str) -> dict[str, Any]:
    """Check profile bytes of ``kind`` (``family``, ``head`` or ``drive``);
    raise :class:`SchemaError` naming ``source``, the key and the problem."""
    if kind == "drive":
        return _parse_drive(data, source)
    if kind not in _KINDS:
        raise SchemaError(source, "", f"unknown profile kind {kind!r}")
    schema, check = _KINDS[kind]
    return check(validate(_toml(data, source), schema, source), source)


def kind_of_path(path: str | Path) -> str:
    """Profile kind from the folder it sits in (``families``, ``heads``, ``drives``)."""
    folder = Path(path).resolve().parent.name
    if folder not in PROFILE_FOLDERS:
        raise SchemaError(str(path), "", f"cannot tell the profile kind: not in one of {sorted(PROFILE_FOLDERS)}/")
    return PROFILE_FOLDERS[folder]


def _toml(data: bytes, source: str) -> dict:
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SchemaError(source, "", f"not valid TOML ({exc})") from None


def _parse_drive(data: bytes, source: str) -> dict:
    # The drive schema is the axis engineer's; their loader reads the file
    # itself (it resolves the EDS beside it), so it runs when the bytes are
    # that file's. Bytes from elsewhere (pulled from the head) get TOML syntax.
    raw = _toml(data, source)
    try:
        from machine_interface.axis import load_drive_profile
    except ImportError:
        return raw
    path = Path(source)
    if path.is_file() and path.read_bytes() == data:
        load_drive_profile(path)
    return raw
