"""Tool files: TOML in ``profiles/tools/`` (one tool per file, the stem is its name).

Layout (all lengths mm, angles deg)::

    description = "4-flute 12 mm end mill"
    radius_mm = 6.0
    flutes = 4
    helix_deg = 30.0
    core_radius_mm = 3.6
    length_mm = 60.0            # own-frame z of the flat end
    flute_length_mm = 26.0      # fluted zone [length - flute_length, length]
    shank_radius_mm = 6.0       # optional, default radius_mm

    [tooth]                     # every tooth (not needed when flutes = 0)
    rake_deg = 8.0
    clearance_deg = 8.0
    land_mm = 0.5
    secondary_clearance_deg = 20.0
    secondary_mm = 2.0
    rake_face_mm = 1.2

    [[teeth]]                   # optional: exactly `flutes` entries overriding [tooth]
    index_deg = 0.0             # default: evenly spaced from 0
    edge_distance_dev_mm = 0.01

    [runout]                    # optional
    offset_mm = 0.01
    offset_angle_deg = 30.0
    tilt_deg = 0.02
    tilt_angle_deg = 0.0

A worn variant names its unworn tool and adds only what differs (tables and
lists it gives replace the base's)::

    base = "endmill_4f_12"
    description = "endmill_4f_12 with chamfered edges"

    [[wear]]                    # optional, any number
    kind = "chamfer"            # chamfer (a_mm, b_mm) | round (radius_mm) | chip (depth_mm)
    tooth = 0
    z_mm = [40.0, 52.0]         # own-frame heights along the tool axis
    a_mm = 0.10
    b_mm = 0.15
"""
from __future__ import annotations

from pathlib import Path

from ..paths import profiles_dir
from ..toml_schema import Field, ListOf, SchemaError, Table, load_toml, validate
from .model import WEAR_KINDS, EndMill, Runout, ToolModelError, ToothSpec, Wear

__all__ = ["load_tool", "list_tools", "tool_from_dict", "TOOL_SCHEMA"]

# Every key optional here: a tooth takes [tooth] and overrides it with its [[teeth]] entry.
_TOOTH = Table({
    "rake_deg": Field(float, required=False, min=-30.0, max=30.0),
    "clearance_deg": Field(float, required=False, gt=0.0, lt=80.0),
    "land_mm": Field(float, required=False, gt=0.0),
    "secondary_clearance_deg": Field(float, required=False, gt=0.0, lt=85.0),
    "secondary_mm": Field(float, required=False, gt=0.0),
    "rake_face_mm": Field(float, required=False, gt=0.0),
    "edge_distance_dev_mm": Field(float, required=False, min=-2.0, max=2.0),
    "index_deg": Field(float, required=False, min=0.0, lt=360.0),
}, required=False)

TOOL_SCHEMA = Table({
    "description": Field(str, default=""),
    "radius_mm": Field(float, min=1.0, max=50.0),
    "flutes": Field(int, min=0, max=12),
    "helix_deg": Field(float, default=0.0, min=-60.0, max=60.0),
    "core_radius_mm": Field(float, default=0.0, min=0.0),
    "length_mm": Field(float, gt=0.0),
    "flute_length_mm": Field(float, gt=0.0),
    "shank_radius_mm": Field(float, required=False, gt=0.0),
    "tooth": _TOOTH,
    "teeth": ListOf(_TOOTH, required=False),
    "runout": Table({"offset_mm": Field(float, default=0.0, min=0.0),
                     "offset_angle_deg": Field(float, default=0.0),
                     "tilt_deg": Field(float, default=0.0, min=-2.0, max=2.0),
                     "tilt_angle_deg": Field(float, default=0.0)}, required=False),
    "wear": ListOf(Table({"kind": Field(str, choices=WEAR_KINDS),
                          "tooth": Field(int, min=0),
                          "z_mm": Field(list, item=float, length=2),
                          "a_mm": Field(float, default=0.0, min=0.0),
                          "b_mm": Field(float, default=0.0, min=0.0),
                          "radius_mm": Field(float, default=0.0, min=0.0),
                          "depth_mm": Field(float, default=0.0, min=0.0)}), required=False),
})


def tool_from_dict(doc: dict, name: str, source: str) -> EndMill:
    """Build an :class:`EndMill` from a validated document; semantic errors as SchemaError."""
    flutes = doc["flutes"]
    teeth_doc = doc.get("teeth")
    if teeth_doc is not None and len(teeth_doc) != flutes:
        raise SchemaError(source, "teeth", f"needs exactly {flutes} entries (flutes), got {len(teeth_doc)}")
    if doc["flute_length_mm"] > doc["length_mm"]:
        raise SchemaError(source, "flute_length_mm", f"must be <= length_mm {doc['length_mm']}")
    if flutes and not 0 < doc["core_radius_mm"] < doc["radius_mm"]:
        raise SchemaError(source, "core_radius_mm", f"must be > 0 and < radius_mm {doc['radius_mm']}")
    teeth = []
    for i in range(flutes):
        merged = {**doc.get("tooth", {}), **(teeth_doc[i] if teeth_doc else {})}
        merged.setdefault("index_deg", 360.0 * i / flutes)
        merged.setdefault("edge_distance_dev_mm", 0.0)
        missing = [k for k in _TOOTH.fields if k not in merged]
        if missing:
            raise SchemaError(source, f"teeth[{i}].{missing[0]}", "missing (give it in [tooth] or [[teeth]])")
        if merged["secondary_clearance_deg"] <= merged["clearance_deg"]:
            raise SchemaError(source, f"teeth[{i}].secondary_clearance_deg",
                              f"must be steeper than clearance_deg {merged['clearance_deg']}")
        teeth.append(ToothSpec(**merged))
    wear = tuple(Wear(**{**w, "z_mm": tuple(w["z_mm"])}) for w in doc.get("wear", []))
    try:
        return EndMill(name=name, radius_mm=doc["radius_mm"], flutes=flutes, helix_deg=doc["helix_deg"],
                       core_radius_mm=doc["core_radius_mm"], length_mm=doc["length_mm"],
                       flute_length_mm=doc["flute_length_mm"],
                       shank_radius_mm=doc.get("shank_radius_mm", doc["radius_mm"]),
                       teeth=tuple(teeth), runout=Runout(**doc.get("runout", {})), wear=wear,
                       description=doc["description"])
    except ToolModelError as exc:
        raise SchemaError(source, "", str(exc)) from None


# Reads a file as it is (TOML errors reported as load_toml does); the base merge comes first.
_ANY = Table({}, allow_extra=True)


def _tools_dir() -> Path:
    return profiles_dir() / "tools"


def list_tools() -> list[str]:
    """Names of the tool presets in ``profiles/tools/``."""
    return sorted(p.stem for p in _tools_dir().glob("*.toml"))


def _resolve(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path
    path = _tools_dir() / f"{name_or_path}.toml"
    if not path.exists():
        raise SchemaError(str(path), "", f"no tool preset {str(name_or_path)!r}; known: {', '.join(list_tools())}")
    return path


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """The file's TOML with its ``base`` merged in (not validated yet)."""
    raw = load_toml(path, _ANY)
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise SchemaError(str(path), "base", f"must be a tool name or file, got {base!r}")
    base_path = _resolve(path.parent / base if base.endswith(".toml") else base)
    if base_path.resolve() in chain:
        raise SchemaError(str(path), "base", f"{base!r} leads back to this file")
    return {**_read(base_path, (*chain, path.resolve())), **raw}


def load_tool(name_or_path: str | Path) -> EndMill:
    """A preset by name (``profiles/tools/NAME.toml``) or a TOML file by path."""
    path = _resolve(name_or_path)
    doc = validate(_read(path), TOOL_SCHEMA, str(path))
    return tool_from_dict(doc, path.stem, str(path))
