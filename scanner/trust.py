"""The trust gate: a result the scan cannot back never leaves the analysis.

Run on every result before it is written (``scanhead analyze``) or published
(the NC): each check below compares what the scan itself says (how many of its
points the cameras agree on, how much stray light was removed, whether the
teeth agree with each other) and, when the tool family is known, what the
family rules out. Any failed check makes the scan a fault with the reasons in
plain words; the recording is kept. Pure functions over the result document
and the cloud's statistics; the bounds are :class:`TrustLimits` (docs/geometry.md,
"The trust gate", says why each is where it is).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ["QUALITY_VALUES", "QualityLimits", "ScanNotTrusted", "TrustLimits", "distrust", "tooth_quality"]


class ScanNotTrusted(ValueError):
    """The scan cannot back a result; ``reasons`` are the failed checks, each one sentence."""

    def __init__(self, reasons: list[str]):
        self.reasons = list(reasons)
        super().__init__("the scan cannot back a result: " + "; ".join(self.reasons))


@dataclass(frozen=True)
class TrustLimits:
    max_contradicted: float = 0.10     # share of compared points the two cameras contradict each other on
    max_stray: float = 0.75            # share of extracted points rejected as stray light
    max_outside_envelope: float = 0.02  # share of the confirmed points beyond the tool's envelope
    max_runout_rel: float = 0.05       # runout / diameter: beyond, the "teeth" are not one tool's edges
    max_helix_dev_deg: float = 3.0     # a tooth's helix from the teeth's median (variable-helix tools: ~2 deg)
    max_pitch_dev_deg: float = 15.0    # a tooth's angular pitch from 360/flutes (variable pitch: up to ~10 deg)
    family_helix_deg: float = 5.0      # measured mean helix from the family's nominal
    family_diameter_rel: float = 0.15  # below the nominal by more than this fraction (regrinds take < 10 %)


# A tooth's quality word (teeth[i].quality in the result, toothN.quality on the NC): bit k says the value
# QUALITY_VALUES[k] was measured, bit 8 + k that its expanded uncertainty (2 u, about 95 %) is within
# its QualityLimits bound. An NC grinds from a tooth only with the bits of every value it uses set.
QUALITY_VALUES = ("edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg", "helix_deg")


@dataclass(frozen=True)
class QualityLimits:
    """Expanded uncertainty (2 u) a value may have and still set its bit (the product's targets)."""

    length_mm: float = 0.010           # edge distance
    angle_deg: float = 0.25            # rake, clearance, wedge
    helix_deg: float = 0.15


def tooth_quality(tooth: Mapping[str, Any], limits: QualityLimits = QualityLimits()) -> int:
    """The quality word (uint16) of one ``teeth`` entry of a result (see ``QUALITY_VALUES``)."""
    bound = {"edge_distance_mm": limits.length_mm, "helix_deg": limits.helix_deg}
    word = 0
    for k, name in enumerate(QUALITY_VALUES):
        if tooth.get(name) is None:
            continue
        word |= 1 << k
        u = tooth.get(f"{name}_u")
        if u is not None and 2.0 * u <= bound.get(name, limits.angle_deg):
            word |= 1 << (8 + k)
    return word


def distrust(doc: Mapping[str, Any], cloud_stats: Mapping[str, Any], family: Any | None = None,
             limits: TrustLimits = TrustLimits()) -> list[str]:
    """Every reason the scan cannot back the ``regrind-result/1`` ``doc``; empty when it can.

    ``cloud_stats`` is the organised cloud's ``stats`` (``fusion``, ``stray``);
    ``family`` a :class:`scanner.wear.Reference` (nominal flutes, diameter,
    helix and their tolerances) or None when the family is not known.
    """
    reasons: list[str] = []
    fusion = cloud_stats.get("fusion") or {}
    compared = fusion.get("averaged", 0) + fusion.get("disagreed", 0)
    if compared and fusion.get("disagreed", 0) > limits.max_contradicted * compared:
        reasons.append(f"the two cameras contradict each other on {100 * fusion['disagreed'] / compared:.0f} % of "
                       f"the points both see (at most {100 * limits.max_contradicted:.0f} %): reflections or a "
                       "calibration that no longer fits the head")
    stray = cloud_stats.get("stray") or {}
    if stray.get("points"):
        dropped = stray.get("unconfirmed", 0) + stray.get("outside_envelope", 0)
        if dropped > limits.max_stray * stray["points"]:
            reasons.append(f"{100 * dropped / stray['points']:.0f} % of the laser-line points were stray light "
                           f"(at most {100 * limits.max_stray:.0f} %): too much to tell the tool from its "
                           "reflections")
        confirmed = stray["points"] - stray.get("unconfirmed", 0)
        beyond = stray.get("outside_envelope", 0)
        if confirmed > 0 and beyond > limits.max_outside_envelope * confirmed:
            reasons.append(f"{100 * beyond / confirmed:.1f} % of the points the scan confirms lie beyond the tool's "
                           f"envelope ({stray.get('envelope_radius_mm') or 0:.3f} mm radius; at most "
                           f"{100 * limits.max_outside_envelope:g} %): something else is in the sheet (holder, "
                           "chips) or the calibration does not fit")
    tool, teeth = doc.get("tool") or {}, doc.get("teeth") or []
    n = int(tool.get("flutes") or 0)
    d, runout = tool.get("diameter_mm"), tool.get("runout_mm")
    if d and runout is not None and runout > limits.max_runout_rel * d:
        reasons.append(f"the teeth's edges lie {runout:.3f} mm apart in radius on a {d:.3f} mm tool "
                       f"(at most {100 * limits.max_runout_rel:.0f} % of the diameter): not the edges of one tool")
    helices = [(t["index"], t["helix_deg"]) for t in teeth if t.get("helix_deg") is not None]
    if len(helices) >= 2:
        med = float(np.median([h for _, h in helices]))
        off = [(i, h) for i, h in helices if abs(h - med) > limits.max_helix_dev_deg]
        if off:
            reasons.append("the teeth disagree on the helix: " + ", ".join(f"tooth {i} {h:.1f} deg" for i, h in off)
                           + f" against their median {med:.1f} deg (at most {limits.max_helix_dev_deg:g} deg apart)")
    angles = sorted(t["edge_angle_deg"] for t in teeth if t.get("edge_angle_deg") is not None)
    if n >= 2 and len(angles) == n:
        pitch = np.diff(np.r_[angles, angles[0] + 360.0])
        worst = float(np.max(np.abs(pitch - 360.0 / n)))
        if worst > limits.max_pitch_dev_deg:
            reasons.append(f"the teeth's pitch varies from {pitch.min():.1f} to {pitch.max():.1f} deg around the "
                           f"tool (equal pitch {360.0 / n:.1f} deg, at most {limits.max_pitch_dev_deg:g} deg off): "
                           "not the teeth of one tool")
    if family is not None:
        analysis = doc.get("analysis") or {}
        full_turn = analysis.get("turn_deg", 0.0) + analysis.get("step_deg", 0.0) >= 360.0 - 1e-6
        reasons += _against_family(tool, n, full_turn, family, limits)
    return reasons


def _against_family(tool: Mapping[str, Any], n: int, full_turn: bool, family: Any, limits: TrustLimits) -> list[str]:
    out = []
    if full_turn and n and family.flutes and n != family.flutes:  # a partial turn may miss teeth (warned)
        out.append(f"{n} flutes measured, the family ({family.source}) has {family.flutes}")
    d, nominal = tool.get("diameter_mm"), family.diameter_mm
    if d is not None and nominal:
        lo = nominal * (1 - limits.family_diameter_rel) - family.diameter_tol_mm
        hi = nominal + family.diameter_tol_mm
        if not lo <= d <= hi:
            out.append(f"diameter {d:.3f} mm measured, the family ({family.source}) allows {lo:.3f} to {hi:.3f} mm "
                       f"(nominal {nominal:g} mm)")
    h, h_nom = tool.get("helix_deg"), family.helix_deg
    if h is not None and h_nom is not None and abs(h - h_nom) > limits.family_helix_deg:
        out.append(f"helix {h:.1f} deg measured, the family ({family.source}) has {h_nom:g} deg "
                   f"(at most {limits.family_helix_deg:g} deg apart)")
    return out
