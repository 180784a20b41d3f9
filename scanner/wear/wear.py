"""Wear of each tooth in each section, measured against its own unworn faces.

Per section and tooth (all mm, distances from the recovered sharp edge E):

- ``rake_wear_mm``: along the rake face, where the face is intact again (the
  start of its last inside stretch in the window; chips on the face count);
- ``flank_wear_mm``: the same along the land: the flank wear land width VB;
- ``edge_recession_mm``: from E along the wedge bisector to the worn surface;
- ``equivalent_radius_mm``: the edge radius a round edge of that recession
  would have (``recession / (1 / sin(beta / 2) - 1)``), the extent of rounding;
- ``edge_distance_loss_mm``: ``|E|`` minus the largest radius of the worn
  tooth in its window: the cutting radius the wear has taken;
- ``edge_distance_vs_reference_mm``: ``|E|`` minus the reference's edge
  distance (what earlier regrinds and runout have changed), if a reference.

Per tooth: the largest of each over the sections, and ``chipped_zones_mm``:
``[z_from, z_to]`` runs of sections where the tooth departs from its own
trend -- its wear (largest of the three extents) exceeds the tooth's median
over the sections by more than ``WearParams.chip_mm``.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from scanner.wear.frame import ToothSection
from scanner.wear.inputs import WornSection
from scanner.wear.reference import Reference
from scanner.wear.stock_removal import MeasuredTeeth, WearParams, measured_teeth

__all__ = ["section_wear", "wear_per_tooth", "wear_of", "WEAR_KEYS"]

WEAR_KEYS = ("rake_wear_mm", "flank_wear_mm", "edge_recession_mm", "equivalent_radius_mm",
             "edge_distance_loss_mm")


def section_wear(ts: ToothSection) -> dict:
    """The wear values of one tooth in one section (see the module docstring)."""
    out = {"rake_wear_mm": ts.intact_from_mm("rake"), "flank_wear_mm": ts.intact_from_mm("clearance")}
    out["edge_recession_mm"] = ts.edge_recession_mm()
    out["equivalent_radius_mm"] = ts.equivalent_radius_mm()
    body = ts.edge + ts.window_xy @ np.stack([ts.r_f, ts.c_f])
    r_worn = float(np.hypot(body[:, 0], body[:, 1]).max()) if len(body) else 0.0
    out["edge_distance_loss_mm"] = max(float(np.linalg.norm(ts.edge)) - r_worn, 0.0)
    return out


def _zones(z: list[float], flagged: list[bool]) -> list[list[float]]:
    order = np.argsort(z)
    zones, run = [], []
    for k in order:
        if flagged[k]:
            run.append(z[k])
        elif run:
            zones.append([run[0], run[-1]])
            run = []
    if run:
        zones.append([run[0], run[-1]])
    return zones


def wear_per_tooth(fits: Sequence[WornSection], reference: Reference | None = None,
                   params: WearParams = WearParams()) -> dict:
    """The ``wear`` block (an extra key of ``regrind-result/1``):
    ``{"teeth": [...], "sections": [{"z_mm", "teeth": [...]}], "warnings": [...]}``."""
    return wear_of(measured_teeth(fits, reference, params), reference, params)


def wear_of(measured: MeasuredTeeth, reference: Reference | None = None, params: WearParams = WearParams()) -> dict:
    """:func:`wear_per_tooth` from teeth already framed."""
    per_tooth, warnings = measured.per_tooth, list(measured.warnings)
    by_z: dict[float, list[dict]] = {z: [] for z in measured.z_mm}
    teeth = []
    for i in sorted(per_tooth):
        ts = per_tooth[i]
        if isinstance(ts, str):
            teeth.append({"index": i, **{k: None for k in WEAR_KEYS}, "chipped_zones_mm": [], "reason": ts})
            continue
        ref_d = reference.tooth_value(i, "edge_distance_mm") if reference is not None else None
        rows = []
        for t in ts:
            row = {"index": i, **section_wear(t)}
            row["edge_distance_vs_reference_mm"] = (None if ref_d is None
                                                    else float(np.linalg.norm(t.edge)) - ref_d)
            rows.append(row)
            by_z[float(t.z_mm)].append(row)
        severity = [max(r["rake_wear_mm"], r["flank_wear_mm"], r["edge_recession_mm"]) for r in rows]
        base = float(np.median(severity))
        flagged = [s - base > params.chip_mm for s in severity]
        for r, f in zip(rows, flagged):
            r["chipped"] = bool(f)
        tooth = {"index": i, **{k: max(r[k] for r in rows) for k in WEAR_KEYS},
                 "edge_distance_vs_reference_mm": (None if ref_d is None else
                                                   float(np.median([r["edge_distance_vs_reference_mm"]
                                                                    for r in rows]))),
                 "chipped_zones_mm": _zones([t.z_mm for t in ts], flagged)}
        teeth.append(tooth)
    return {"teeth": teeth,
            "sections": [{"z_mm": z, "teeth": rows} for z, rows in by_z.items()],
            "warnings": warnings}
