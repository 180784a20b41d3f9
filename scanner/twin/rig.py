"""Rigs: a head calibration (in ``scan.json`` terms) plus the twin's optics.

A rig is data, ``profiles/rigs/<name>.toml``::

    description = "..."
    [laser]
    plane = [nx, ny, nz, d]              # the sheet's centre plane, scan.json terms
    [cameras.cam0]                       # one table per camera, scan.json terms
    size = [w, h]; K = [[..]]; dist = [..]; R = [[..]]; t = [..]
    [optics]                             # what only the twin needs
    projector_mm = [x, y, z]             # laser line generator origin (in the sheet)
    sheet_sigma_mm = 0.015 ...

Validated on load with :mod:`scanner.toml_schema`; a bad file is refused with
one line naming the file, the key and the problem.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scanner.calibration import CalibrationError, HeadCalibration
from scanner.paths import profiles_dir
from scanner.toml_schema import Field, SchemaError, Table, load_toml

__all__ = ["Optics", "Rig", "load_rig", "list_rigs", "rigs_dir", "offset_rig", "DEFAULT_RIG"]

#: The product's rig: the paper's head with the sheet offset so that positive
#: rake faces are lit (``docs/twin.md``, "Choosing the sheet offset").
DEFAULT_RIG = "default"

_MAT3 = Field(list, length=3, item=Field(list, length=3, item=float))
_CAMERA = Table({
    "size": Field(list, length=2, item=Field(int, gt=0), doc="[width, height] px"),
    "K": _MAT3,
    "dist": Field(list, length=5, item=float, doc="k1 k2 p1 p2 k3"),
    "R": _MAT3,
    "t": Field(list, length=3, item=float, unit="mm"),
})
_OPTICS = Table({
    "projector_mm": Field(list, length=3, item=float, unit="mm",
                          doc="laser line generator origin, machine frame; must lie in the sheet"),
    "sheet_sigma_mm": Field(float, gt=0, max=1.0, unit="mm",
                            doc="Gaussian sigma of the sheet's irradiance across its centre plane"),
    "psf_sigma_px": Field(float, min=0.3, max=5.0, unit="px", doc="Gaussian lens blur"),
    "laser_e": Field(float, gt=0, doc="electrons a pixel fully inside the sheet centre, facing the laser, collects"),
    "ambient_e": Field(float, min=0, doc="ambient light, electrons per pixel at the image centre"),
    "vignetting": Field(float, min=0, max=0.9, doc="relative ambient fall-off at the image corners"),
    "full_well_e": Field(float, gt=0, doc="saturation level (flat tops)"),
    "read_noise_e": Field(float, min=0),
    "bit_depth": Field(int, choices=(8, 16)),
    "speckle_contrast": Field(float, min=0, max=1.0, doc="std/mean of the multiplicative speckle"),
    "false_reflection_gain": Field(float, min=0, max=1.0, default=0.0,
                                   doc="strength of a displaced ghost copy of the line (0 = none)"),
    "false_reflection_offset_px": Field(list, length=2, item=float, default=[0.0, 0.0], unit="px"),
    # Stray light: secondary reflections of the laser off flutes and holder, at random places in
    # every laser-on frame (not the ghost above, which follows the line).
    "stray_streaks_per_frame": Field(float, min=0, max=100, default=0.0,
                                     doc="mean number of straight streaks per frame (Poisson)"),
    "stray_glints_per_frame": Field(float, min=0, max=100, default=0.0,
                                    doc="mean number of round glints per frame (Poisson)"),
    "stray_peak_e": Field(float, min=0, default=0.0,
                          doc="peak of a streak, electrons (each streak 0.3-1x, each glint 0.5-2x this)"),
    "stray_length_px": Field(list, length=2, item=Field(float, gt=0), default=[20.0, 300.0], unit="px",
                             doc="[shortest, longest] streak"),
    "stray_width_px": Field(float, gt=0, max=20, default=1.5, unit="px", doc="Gaussian sigma across a streak"),
})
_SCHEMA = Table({
    "description": Field(str),
    "laser": Table({"plane": Field(list, length=4, item=float)}),
    "cameras": Table({}, allow_extra=True, doc="one table per camera"),
    "optics": _OPTICS,
})


@dataclass(frozen=True)
class Optics:
    """The twin's optical and sensor model (units in the names)."""

    projector_mm: np.ndarray
    sheet_sigma_mm: float
    psf_sigma_px: float
    laser_e: float
    ambient_e: float
    vignetting: float
    full_well_e: float
    read_noise_e: float
    bit_depth: int
    speckle_contrast: float
    false_reflection_gain: float = 0.0
    false_reflection_offset_px: tuple[float, float] = (0.0, 0.0)
    stray_streaks_per_frame: float = 0.0
    stray_glints_per_frame: float = 0.0
    stray_peak_e: float = 0.0
    stray_length_px: tuple[float, float] = (20.0, 300.0)
    stray_width_px: float = 1.5

    @property
    def max_dn(self) -> int:
        return (1 << self.bit_depth) - 1


@dataclass(frozen=True)
class Rig:
    """A head: its calibration (what a scan records) and the optics the twin renders with."""

    name: str
    description: str
    calibration: HeadCalibration
    optics: Optics

    def with_optics(self, **changes) -> "Rig":
        """A copy with some optics changed (e.g. noise off for a geometric proof)."""
        return dataclasses.replace(self, optics=dataclasses.replace(self.optics, **changes))


def rigs_dir() -> Path:
    return profiles_dir() / "rigs"


def list_rigs() -> list[str]:
    """Names of the rig presets in ``profiles/rigs``."""
    return sorted(p.stem for p in rigs_dir().glob("*.toml"))


def load_rig(name_or_path: str | Path = DEFAULT_RIG) -> Rig:
    """A rig preset by name, or a rig TOML file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = rigs_dir() / f"{name_or_path}.toml"
        if not path.exists():
            raise SchemaError(str(path), "", f"no rig {str(name_or_path)!r}; presets: {', '.join(list_rigs())}")
    raw = load_toml(path, _SCHEMA)
    src = str(path)
    if not raw["cameras"]:
        raise SchemaError(src, "cameras", "at least one camera is needed")
    cams = {n: _CAMERA.check(c, src, f"cameras.{n}") for n, c in raw["cameras"].items()}
    try:
        calib = HeadCalibration.from_dict(raw["laser"], cams)
    except CalibrationError as exc:
        raise SchemaError(src, exc.key, exc.problem) from None
    o = raw["optics"]
    optics = Optics(**{**o, "projector_mm": np.array(o["projector_mm"]),
                       "false_reflection_offset_px": tuple(o["false_reflection_offset_px"]),
                       "stray_length_px": tuple(o["stray_length_px"])})
    off = float(calib.laser.normal @ optics.projector_mm - calib.laser.d_mm)
    if abs(off) > 1e-3:
        raise SchemaError(src, "optics.projector_mm", f"must lie in the laser plane, is {off:.4g} mm off it")
    return Rig(path.stem, raw["description"], calib, optics)


def offset_rig(rig: Rig, d_mm: float) -> Rig:
    """The same head with sheet, projector and cameras moved so the sheet is ``y = d_mm``.

    The head is translated rigidly along the machine ``y`` axis (what moving
    the scanner head sideways on its slide does), from the rig's own sheet
    offset to ``d_mm``; used to study the sheet offset.
    """
    n = rig.calibration.laser.normal
    if abs(abs(n[1]) - 1.0) > 1e-9:
        raise ValueError(f"rig {rig.name}: offset_rig needs a sheet normal along y, got {n}")
    shift = np.array([0.0, d_mm - rig.calibration.laser.d_mm * n[1], 0.0])
    cams = {}
    for name, cam in rig.calibration.cameras.items():
        cams[name] = dataclasses.replace(cam, t=cam.t - cam.R @ shift)
    laser = dataclasses.replace(rig.calibration.laser, normal=np.array([0.0, 1.0, 0.0]), d_mm=float(d_mm))
    return dataclasses.replace(rig, name=f"{rig.name}@d={d_mm:+.2f}",
                               calibration=HeadCalibration(cams, laser),
                               optics=dataclasses.replace(rig.optics, projector_mm=rig.optics.projector_mm + shift))
