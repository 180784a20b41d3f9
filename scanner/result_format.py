"""Results: the ``regrind-result/1`` document (``docs/formats.md``).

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

from scanner.toml_schema import one_line, short_repr

__all__ = ["FORMAT", "ResultFormatError", "TOOTH_KEYS", "build_result", "json_safe", "section_summary", "load_result",
           "read_json"]

FORMAT = "regrind-result/1"
TOOTH_KEYS = ("edge_angle_deg", "edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg")


class ResultFormatError(ValueError):
    """A result document breaks the contract: ``file: key: problem``."""

    def __init__(self, file: str | Path, key: str, problem: str):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{file}: {one_line(key)}: {one_line(problem)}")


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
                u = _median(t.get(f"{k}_u") for t in per) if k != "helix_deg" else helix_u_deg.get(i)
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
        tool["helix_deg_u"] = _median(t.get("helix_deg_u") for t in teeth) if helices else None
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
        raise ResultFormatError(file, key, f"must be a finite number or null, got {short_repr(v)}")


#: Longer integers do not fit a double (the contract's numbers are doubles); refused while parsing.
MAX_INT_DIGITS = 300


class _TooLong(ValueError):
    pass


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _TooLong(len(text.lstrip("-")))
    return int(text)


def read_folder_json(folder: str | Path, name: str, error: type, what: str) -> tuple[Path, Path, dict]:
    """``(folder, file, document)`` of a format kept as ``folder/name`` (``folder`` may name the file itself):
    the JSON object read with :func:`read_json`; a missing file or a non-object is ``error``, saying what
    the folder was expected to be (``what``, e.g. "a scan folder")."""
    folder = Path(folder)
    if folder.name == name:
        folder = folder.parent
    file = folder / name
    if not file.exists():
        raise error(file, "<file>", f"{name} not found (is this {what}?)")
    doc = read_json(file, error)
    if not isinstance(doc, dict):
        raise error(file, "<top>", "must be a JSON object")
    return folder, file, doc


def read_json(path: Path, error: type) -> Any:
    """Parse the JSON file ``path``; every failure is ``error(path, key, problem)`` (a format's own error).

    Python's json would raise RecursionError on deep nesting and ValueError on
    an integer past its 4300-digit limit; both are refusals of the file here.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(path, "<file>", "not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(path, "<file>", f"unreadable ({exc})") from None
    try:
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise error(path, "<json>", f"malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except _TooLong as exc:
        raise error(path, "<json>", f"an integer of {exc} digits (at most {MAX_INT_DIGITS}: numbers are doubles)") \
            from None
    except RecursionError:
        raise error(path, "<json>", "nested too deep") from None


def load_result(path: str | Path) -> dict:
    """Read and validate a ``regrind-result/1`` document (e.g. a ``--reference``)."""
    path = Path(path)
    doc = read_json(path, ResultFormatError)
    if not isinstance(doc, dict):
        raise ResultFormatError(path, "<top>", "must be a JSON object")
    if doc.get("format") != FORMAT:
        raise ResultFormatError(path, "format", f"must be {FORMAT!r}, got {short_repr(doc.get('format'))}")
    for k in ("tool", "teeth", "sections"):
        if k not in doc:
            raise ResultFormatError(path, k, "missing")
    tool = _object(doc["tool"], path, "tool", ("diameter_mm", "runout_mm", "helix_deg"))
    if not _is_int(tool.get("flutes")) or tool["flutes"] < 0:
        raise ResultFormatError(path, "tool.flutes", "must be a non-negative integer")
    _teeth(doc["teeth"], path, "teeth", (*TOOTH_KEYS, "helix_deg"))
    for i, s in enumerate(_list(doc["sections"], path, "sections")):
        key = f"sections[{i}]"
        s = _object(s, path, key, ("z_mm", "diameter_mm", "envelope_diameter_mm", "runout_mm"))
        for k in ("z_mm", "teeth"):
            if k not in s:
                raise ResultFormatError(path, f"{key}.{k}", "missing")
        _teeth(s["teeth"], path, f"{key}.teeth", TOOTH_KEYS)
    block = doc.get("stock_removal")
    if block is not None:
        block = _object(block, path, "stock_removal", ())
        strategies = _object(block.get("strategies"), path, "stock_removal.strategies", ())
        for name, strat in strategies.items():
            key = f"stock_removal.strategies.{name}"
            strat = _object(strat, path, key, ("new_diameter_mm", "equalised_diameter_mm"))
            _teeth(strat.get("teeth", []), path, f"{key}.teeth", ("rake_depth_mm", "clearance_depth_mm", "area_mm2"))
    warnings = doc.get("warnings", [])
    if not isinstance(warnings, list) or not all(isinstance(w, str) for w in warnings):
        raise ResultFormatError(path, "warnings", "must be a list of strings")
    return doc


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _list(v: Any, file: Path, key: str) -> list:
    if not isinstance(v, list):
        raise ResultFormatError(file, key, f"must be a list, got {short_repr(v)}")
    return v


def _object(v: Any, file: Path, key: str, numbers: tuple[str, ...]) -> dict:
    """``v`` as an object whose ``numbers`` and every ``NAME_u`` are finite numbers or null."""
    if not isinstance(v, dict):
        raise ResultFormatError(file, key, f"must be an object, got {short_repr(v)}")
    for k in numbers:
        _number_or_null(v.get(k), file, f"{key}.{k}")
    for k, u in v.items():
        if k.endswith("_u"):  # a standard uncertainty: one standard deviation, never negative
            _number_or_null(u, file, f"{key}.{k}")
            if u is not None and u < 0:
                raise ResultFormatError(file, f"{key}.{k}", f"an uncertainty must be >= 0, got {u!r}")
    return v


def _teeth(v: Any, file: Path, key: str, numbers: tuple[str, ...]) -> None:
    for i, t in enumerate(_list(v, file, key)):
        t = _object(t, file, f"{key}[{i}]", numbers)
        if not _is_int(t.get("index")):
            raise ResultFormatError(file, f"{key}[{i}].index", "must be an integer")
