"""References the worn tool is compared with: a nominal tool family or an earlier result.

A reference gives what the scan may lack (the angle of a face it cannot
see, the edge distance the tool had) and is refused when it is not this
tool's: another flute count, or a diameter far off (more than
``REFUSE_DIAMETER_FRACTION`` of the reference's; regrinds take off tenths of a
millimetre, a 10 mm tool is not a 12 mm one). Smaller departures beyond the
reference's tolerance are warnings.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from firmware_host.profiles.schemas import load_family
from scanner.paths import profiles_dir
from scanner.result_format import load_result
from scanner.wear.inputs import WornSection

__all__ = ["WearError", "ReferenceMismatchError", "Reference", "load_reference",
           "REFUSE_DIAMETER_FRACTION", "RESULT_DIAMETER_TOL_MM", "RESULT_ANGLE_TOL_DEG"]

REFUSE_DIAMETER_FRACTION = 0.05
# An earlier result carries no tolerances: these are the measurement's own
# (the reference paper's floor: ~50 um on diameter, +-1 deg on angles).
RESULT_DIAMETER_TOL_MM = 0.05
RESULT_ANGLE_TOL_DEG = 1.0

_ANGLES = ("rake_deg", "clearance_deg", "wedge_deg")


class WearError(ValueError):
    """The wear analysis cannot run on this input (one clear line)."""


class ReferenceMismatchError(WearError):
    """The reference does not fit the measured tool; the message says what differs."""


@dataclass(frozen=True)
class Reference:
    """Reference geometry. ``teeth`` maps tooth index to per-tooth values (earlier
    results); tool-level values apply where a tooth has none (nominal profiles)."""

    source: str
    kind: str  # "nominal" or "result"
    flutes: int
    diameter_mm: float | None
    rake_deg: float | None
    clearance_deg: float | None
    wedge_deg: float | None
    helix_deg: float | None
    diameter_tol_mm: float
    angle_tol_deg: float
    teeth: dict[int, dict] = field(default_factory=dict)

    def tooth_value(self, index: int, key: str) -> float | None:
        """``key`` (a geometry.md tooth value) for tooth ``index``, falling back to the tool's."""
        v = self.teeth.get(index, {}).get(key)
        if v is not None:
            return float(v)
        if key == "edge_distance_mm":
            return None if self.diameter_mm is None else self.diameter_mm / 2.0
        tool = getattr(self, key, None) if key in _ANGLES + ("helix_deg",) else None
        return None if tool is None else float(tool)

    def check(self, sections: Sequence[WornSection]) -> list[str]:
        """Refuse (``ReferenceMismatchError``) a reference that is not this tool's;
        return warnings for departures beyond its tolerances."""
        if not sections:
            raise WearError("no analysed section to compare with the reference")
        first = sections[0]
        flutes = len(first.teeth)
        if flutes != self.flutes:
            raise ReferenceMismatchError(
                f"reference {self.source} has {self.flutes} flutes, the scanned tool {flutes}")
        dists = [float(np.hypot(*t.edge_xy_mm)) for t in first.teeth if t.edge_xy_mm is not None]
        warnings = []
        if self.diameter_mm is not None and dists:
            d = 2.0 * max(dists)
            diff = d - self.diameter_mm
            if abs(diff) > REFUSE_DIAMETER_FRACTION * self.diameter_mm:
                raise ReferenceMismatchError(
                    f"reference {self.source} has diameter {self.diameter_mm:.3f} mm, the scanned tool "
                    f"{d:.3f} mm at z = {first.z_mm:g} mm ({diff:+.3f} mm, more than "
                    f"{100 * REFUSE_DIAMETER_FRACTION:g} %)")
            if abs(diff) > self.diameter_tol_mm:
                warnings.append(f"diameter {d:.3f} mm at z = {first.z_mm:g} mm differs from the reference "
                                f"{self.diameter_mm:.3f} mm by {diff:+.3f} mm (tolerance {self.diameter_tol_mm:g})")
        return warnings


def _from_result(doc: dict, source: str) -> Reference:
    tool = doc["tool"]
    teeth = {t["index"]: t for t in doc["teeth"]}

    def median(key: str) -> float | None:
        vals = [t[key] for t in doc["teeth"] if t.get(key) is not None]
        return float(np.median(vals)) if vals else None

    return Reference(source=source, kind="result", flutes=int(tool["flutes"]),
                     diameter_mm=tool.get("diameter_mm"), rake_deg=median("rake_deg"),
                     clearance_deg=median("clearance_deg"), wedge_deg=median("wedge_deg"),
                     helix_deg=tool.get("helix_deg"), diameter_tol_mm=RESULT_DIAMETER_TOL_MM,
                     angle_tol_deg=RESULT_ANGLE_TOL_DEG, teeth=teeth)


def _from_family(cfg: dict, source: str) -> Reference:
    n, tol = cfg["nominal"], cfg["tolerance"]
    return Reference(source=source, kind="nominal", flutes=n["flutes"], diameter_mm=n["diameter_mm"],
                     rake_deg=n["rake_deg"], clearance_deg=n["clearance_deg"], wedge_deg=n["wedge_deg"],
                     helix_deg=n["helix_deg"], diameter_tol_mm=tol["diameter_mm"],
                     angle_tol_deg=tol["angle_deg"])


def load_reference(path: str | Path) -> Reference:
    """A ``regrind-result/1`` JSON, a tool-family TOML with ``[nominal]``, or the name
    of a family in ``profiles/families/``. Bad files raise the loaders' one-line errors
    (``ResultFormatError``, ``SchemaError``)."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and (profiles_dir() / "families" / f"{p}.toml").exists():
        p = profiles_dir() / "families" / f"{p}.toml"
    if p.suffix.lower() == ".json":
        return _from_result(load_result(p), f"result {p.name}")
    if p.suffix.lower() == ".toml":
        return _from_family(load_family(p), f"family {p.stem}")
    raise WearError(f"{path}: reference must be a regrind-result/1 .json, a tool-family .toml "
                    f"or a family name in {profiles_dir() / 'families'}")
