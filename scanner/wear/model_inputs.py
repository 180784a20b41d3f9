"""Exact wear inputs from the tool model: ground truth for tests and benchmarks only.

The analysis never calls this; it lets the wear algorithm be checked on the
model's exact sections, edges and faces, apart from vision and geometry.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from scanner.tool_model import result_index, section_mm, truth
from scanner.wear.frame import clearance_dir_from_deg, rake_dir_from_deg
from scanner.wear.inputs import WornSection, WornTooth

__all__ = ["model_sections"]


def model_sections(tool, z_list_mm: list[float],
                   profile: Callable[[np.ndarray], np.ndarray] | None = None) -> list[WornSection]:
    """One :class:`WornSection` per height: the model's edges and face directions (from
    ``truth``), windows from its tooth specs (rake face; land + secondary), and its exact
    section polygon, or ``profile(polygon)`` of it (e.g. as a laser samples it)."""
    doc = truth(tool, z_list_mm)
    order = result_index(tool, float(z_list_mm[0]))
    out = []
    for z, sec in zip(z_list_mm, doc["sections"]):
        poly = section_mm(tool, float(z))
        teeth = []
        for t in sec["teeth"]:
            spec = tool.teeth[order.index(t["index"])]
            phi = math.radians(t["edge_angle_deg"])
            e = t["edge_distance_mm"] * np.array([math.cos(phi), math.sin(phi)])
            teeth.append(WornTooth(t["index"], e, rake_dir_from_deg(e, t["rake_deg"]),
                                   clearance_dir_from_deg(e, t["clearance_deg"]), spec.rake_face_mm,
                                   spec.land_mm + spec.secondary_mm))
        out.append(WornSection(float(z), poly if profile is None else profile(poly), teeth))
    return out
