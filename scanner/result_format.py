"""Results: the ``regrind-result/1`` document (``shared/spec/formats.md``).

One place builds the document from per-section tooth values, so the analysis
and the twin's ``truth.json`` aggregate exactly alike (per-tooth medians over
sections, edge angle of the first section, diameter and runout of the first
section, tool helix the mean over the teeth).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = ["FORMAT", "ResultFormatError", "TOOTH_KEYS", "build_result", "json_safe", "section_summary", "load_result"]

FORMAT = "regrind-result/1"
TOOTH_KEYS = ("edge_angle_deg", "edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg")


class ResultFormatError(ValueError):
    """A result document breaks the contract: ``file: key: problem``."""

    def __init__(self, file: str | Path, key: str, problem: str):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{file}: {key}: {problem}")


def json_safe(x: Any) -> Any:
    """JSON-safe copy: numpy scalars and arrays to Python, NaN to null."""
    if isinstance(x, Mapping):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def section_summary(z_mm: float, teeth: list[dict], envelope_diameter_mm: float | None,
                    envelope_diameter_mm_u: float | None = None, **extra: Any) -> dict:
    """One entry of ``sections``: diameter and runout from the teeth's edge distances.

    Where the teeth carry ``edge_distance_mm_u`` (a measurement, not the
    twin's truth), the diameter's and runout's uncertainties follow from the
    teeth that set them; ``envelope_diameter_mm_u`` is the caller's.
    """
    have = [t for t in teeth if t.get("edge_distance_mm") is not None]
    hi = max(have, key=lambda t: t["edge_distance_mm"]) if have else None
    lo = min(have, key=lambda t: t["edge_distance_mm"]) if have else None
    out = {"z_mm": float(z_mm),
           "diameter_mm": 2.0 * hi["edge_distance_mm"] if hi else None,
           "envelope_diameter_mm": envelope_diameter_mm,
           "runout_mm": (hi["edge_distance_mm"] - lo["edge_distance_mm"]) if len(have) >= 2 else None,
           "teeth": sorted(teeth, key=lambda t: t["index"]),
           **extra}
    if any("edge_distance_mm_u" in t for t in teeth) or envelope_diameter_mm_u is not None:
        u_hi, u_lo = (None if t is None else t.get("edge_distance_mm_u") for t in (hi, lo))
        out["diameter_mm_u"] = 2.0 * u_hi if u_hi is not None else None
        out["envelope_diameter_mm_u"] = envelope_diameter_mm_u if envelope_diameter_mm is not None else None
        out["runout_mm_u"] = (math.hypot(u_hi, u_lo) if out["runout_mm"] is not None and None not in (u_hi, u_lo)
                              else None)
    return out


def _median(values: Iterable[Any]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(vals)) if vals else None


def build_result(sections: list[dict], helix_deg: Mapping[int, float | None],
                 warnings: list[str] | None = None, stock_removal: dict | None = None,
                 helix_u_deg: Mapping[int, float | None] | None = None, **extra: Any) -> dict:
    """Assemble a ``regrind-result/1`` document.

    ``sections`` are :func:`section_summary` entries in the order asked;
    ``helix_deg`` maps tooth index to its helix (None when not measurable).
    ``helix_u_deg``: the helices' standard uncertainties, for a measurement:
    then every value gets its ``NAME_u`` (:mod:`scanner.geometry.uncertainty`:
    an aggregate keeps the median of its parts'), null where the value is.
    """
    from scanner.geometry.uncertainty import median_u
    measured = helix_u_deg is not None
    indices = sorted({t["index"] for s in sections for t in s["teeth"]})
    teeth = []
    for i in indices:
        per = [t for s in sections for t in s["teeth"] if t["index"] == i]
        first = next((t for t in sections[0]["teeth"] if t["index"] == i), None) if sections else None
        tooth = {"index": i,
                 "edge_angle_deg": first.get("edge_angle_deg") if first else None}
        for k in TOOTH_KEYS[1:]:
            tooth[k] = _median(t.get(k) for t in per)
        tooth["helix_deg"] = helix_deg.get(i)
        if measured:
            tooth["edge_angle_deg_u"] = first.get("edge_angle_deg_u") if first else None
            for k in (*TOOTH_KEYS[1:], "helix_deg"):
                u = median_u(t.get(f"{k}_u") for t in per) if k != "helix_deg" else helix_u_deg.get(i)
                tooth[f"{k}_u"] = u if tooth[k] is not None else None
        teeth.append(tooth)
    helices = [t["helix_deg"] for t in teeth if t["helix_deg"] is not None]
    first_sec = sections[0] if sections else {}
    tool = {"flutes": len(indices),
            "diameter_mm": first_sec.get("diameter_mm"),
            "runout_mm": first_sec.get("runout_mm"),
            "helix_deg": float(np.mean(helices)) if helices else None}
    if measured:
        tool["diameter_mm_u"] = first_sec.get("diameter_mm_u")
        tool["runout_mm_u"] = first_sec.get("runout_mm_u")
        tool["helix_deg_u"] = median_u(t.get("helix_deg_u") for t in teeth) if helices else None
    doc = {"format": FORMAT,
           "tool": tool,
           "teeth": teeth,
           "sections": list(sections),
           "stock_removal": stock_removal,
           "warnings": list(warnings or [])}
    doc.update(extra)
    return json_safe(doc)


def _number_or_null(v: Any, file: Path, key: str) -> None:
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
        raise ResultFormatError(file, key, f"must be a finite number or null, got {v!r}")


def load_result(path: str | Path) -> dict:
    """Read and validate a ``regrind-result/1`` document (e.g. a ``--reference``)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResultFormatError(path, "<file>", "not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultFormatError(path, "<file>", f"unreadable ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ResultFormatError(path, "<json>", f"malformed JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(doc, dict):
        raise ResultFormatError(path, "<top>", "must be a JSON object")
    if doc.get("format") != FORMAT:
        raise ResultFormatError(path, "format", f"must be {FORMAT!r}, got {doc.get('format')!r}")
    for k in ("tool", "teeth", "sections"):
        if k not in doc:
            raise ResultFormatError(path, k, "missing")
    tool = doc["tool"]
    if not isinstance(tool, dict):
        raise ResultFormatError(path, "tool", "must be an object")
    if not isinstance(tool.get("flutes"), int) or tool["flutes"] < 0:
        raise ResultFormatError(path, "tool.flutes", "must be a non-negative integer")
    for k in ("diameter_mm", "runout_mm", "helix_deg"):
        _number_or_null(tool.get(k), path, f"tool.{k}")
    if not isinstance(doc["teeth"], list):
        raise ResultFormatError(path, "teeth", "must be a list")
    for i, t in enumerate(doc["teeth"]):
        if not isinstance(t, dict) or not isinstance(t.get("index"), int):
            raise ResultFormatError(path, f"teeth[{i}].index", "must be an integer")
        for k in (*TOOTH_KEYS, "helix_deg"):
            _number_or_null(t.get(k), path, f"teeth[{i}].{k}")
    if not isinstance(doc["sections"], list):
        raise ResultFormatError(path, "sections", "must be a list")
    for i, s in enumerate(doc["sections"]):
        if not isinstance(s, dict) or "z_mm" not in s or not isinstance(s.get("teeth"), list):
            raise ResultFormatError(path, f"sections[{i}]", "must have z_mm and teeth")
        _number_or_null(s["z_mm"], path, f"sections[{i}].z_mm")
    return doc
