"""Vision parameters: one frozen dataclass, loaded from the ``[vision]`` table of a profile.

The values are data (a scan profile picks the line method and tolerances);
:data:`VISION_SCHEMA` validates them with the project's TOML schema checker so
that a bad profile is refused with one line naming the key.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Mapping

from scanner.toml_schema import Field, SchemaError, Table, load_toml, validate

__all__ = ["VisionError", "VisionParams", "VISION_SCHEMA", "vision_params", "load_vision_params"]


class VisionError(ValueError):
    """Input the vision chain cannot work with (wrong frame size, non-finite calibration)."""


@dataclass(frozen=True)
class VisionParams:
    """Knobs of line extraction, fusion and cloud building (units in the names)."""

    method: str = "gaussian"            # "gaussian" (sub-pixel, along the normal) or "thinning"
    min_contrast: float = 0.03          # line peak above background, fraction of full scale
    min_snr: float = 5.0                # line peak / background noise sigma for a point to count
    saturation: float = 0.0             # sensor clip level in DN (full scale); 0 = the dtype's maximum
    half_window_px: int = 10            # half length of the profile across the line
    fit_floor: float = 0.02             # profile samples below this fraction of the peak are not fitted
    sigma_px_range: tuple[float, float] = (0.3, 8.0)   # accepted Gaussian widths of a line profile
    resample_above_deg: float = 10.0    # sample along the line normal when it is this far from a pixel axis
    continuity_px: float = 1.0          # max jump of a centre from the running median of its neighbours
    min_chain_px: int = 16              # shorter isolated pieces are rejected (speckle, glints)
    conflict_px: float = 30.0           # two pieces this close across the scan direction: keep the stronger
    median_px: int = 3                  # median filter before thresholding (thinning route); 0 = off
    fuse_tol_mm: float = 0.03           # two cameras disagreeing by more than this: neither point is kept
    fuse_cover_mm: float = 0.05         # along-sheet (z) distance within which the other camera "sees" a point
    workers: int = 2                    # processes decoding and extracting frames (1 = in-process)
    band_px: int = 0                    # > 0: search first within this of the step before's line (docs/vision.md)

    def replace(self, **changes: Any) -> "VisionParams":
        return VisionParams(**{**asdict(self), **changes})


_D = VisionParams()
VISION_SCHEMA = Table({
    "method": Field(str, required=False, default=_D.method, choices=("gaussian", "thinning")),
    "min_contrast": Field(float, required=False, default=_D.min_contrast, gt=0, lt=1),
    "min_snr": Field(float, required=False, default=_D.min_snr, gt=0),
    "saturation": Field(float, required=False, default=_D.saturation, min=0),
    "half_window_px": Field(int, required=False, default=_D.half_window_px, min=3, max=40),
    "fit_floor": Field(float, required=False, default=_D.fit_floor, gt=0, lt=0.9),
    "sigma_px_range": Field(list, required=False, default=list(_D.sigma_px_range), item=Field(float, gt=0), length=2),
    "resample_above_deg": Field(float, required=False, default=_D.resample_above_deg, min=0, max=90),
    "continuity_px": Field(float, required=False, default=_D.continuity_px, gt=0),
    "min_chain_px": Field(int, required=False, default=_D.min_chain_px, min=1),
    "conflict_px": Field(float, required=False, default=_D.conflict_px, min=0),
    "median_px": Field(int, required=False, default=_D.median_px, choices=(0, 3, 5)),
    "fuse_tol_mm": Field(float, required=False, default=_D.fuse_tol_mm, gt=0),
    "fuse_cover_mm": Field(float, required=False, default=_D.fuse_cover_mm, gt=0),
    "workers": Field(int, required=False, default=_D.workers, min=1, max=8),
    # 0, or wider than the band's guard (conflict_px + half_window_px + 8): else every band falls back
    "band_px": Field(int, required=False, default=_D.band_px, min=0, max=2000),
}, doc="[vision] table of a scan profile")


def vision_params(data: Mapping[str, Any] | None = None, source: str = "<vision>") -> VisionParams:
    """Validated :class:`VisionParams` from a ``[vision]`` table (missing keys take defaults)."""
    d = validate(dict(data or {}), VISION_SCHEMA, source)
    lo, hi = d["sigma_px_range"]
    if not lo < hi:
        raise SchemaError(source, "sigma_px_range", f"must be [low, high] with low < high, got {[lo, hi]}")
    d["sigma_px_range"] = (lo, hi)
    guard = d["conflict_px"] + d["half_window_px"] + 8
    if 0 < d["band_px"] <= guard:
        raise SchemaError(source, "band_px", f"must be 0 or more than conflict_px + half_window_px + 8 = {guard:g} "
                                             f"(the band's guard), got {d['band_px']}")
    return VisionParams(**{f.name: d[f.name] for f in fields(VisionParams)})


def load_vision_params(path: str | Path) -> VisionParams:
    """The ``[vision]`` table of a TOML profile file (other tables are not ours to check)."""
    raw = load_toml(path, Table({"vision": Table(VISION_SCHEMA.fields, required=False)}, allow_extra=True))
    return vision_params(raw.get("vision"), str(path))
