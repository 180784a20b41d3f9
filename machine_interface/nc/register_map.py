"""The NC register map: loaded from ``profiles/nc/registers.toml``, encodes and decodes words.

The map is data; this module turns it into :class:`Register` entries (per-tooth
entries expanded, every float32 result given its scaled int32 copy) and
converts values to and from 16-bit register words. It does no I/O beyond
loading the file, so the server, the push client, the reference NC reader and
the documentation generator all share one definition of every word.
"""
from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from scanner.paths import profiles_dir
from scanner.toml_schema import Field, ListOf, SchemaError, Table, load_toml

from .errors import ResultDoesNotFit

__all__ = ["Register", "RegisterMap", "load_register_map", "STATES"]

#: Names of the controller states the map must define (the controller reports these).
STATES = ("idle", "homing", "scanning", "analysing", "publishing", "done", "fault", "aborted")
COMMANDS = ("start", "abort", "reset", "ack", "select_strategy")
STRATEGIES = ("keep_length", "keep_diameter", "min_removal")
#: States each command must be accepted in, or the NC could not run the scanner's cycle
#: (start it, abort a running scan, take a result over, clear a fault).
NEEDED_IN = {"start": ("idle",), "abort": ("homing", "scanning", "analysing", "publishing"), "reset": ("fault",),
             "ack": ("done",)}
COMMAND_ERRORS = ("ok", "not_allowed_in_state", "unknown_profile", "no_result", "stale_ack",
                  "strategy_not_available", "missing_parameter", "controller_failure")

#: Registers the code fills by name (not from a result path).
REQUIRED_NAMES = (
    "cmd.command", "cmd.profile_number", "cmd.strategy", "cmd.ack_seq",
    "status.state", "status.error_code", "status.progress", "status.alive", "status.scan_seq",
    "status.command_count", "status.command_echo", "status.command_error", "status.strategy",
    "status.map_version",
    "result.valid", "result.seq", "result.teeth_count", "result.strategy_mask",
    "result.warning_count",
)

NULL_UINT16 = 0xFFFF
NULL_INT32 = -(2**31)
_WORDS = {"uint16": 1, "int16": 1, "int32": 2, "float32": 2}

_REGISTER = Table({
    "address": Field(int, min=0, max=65535),
    "name": Field(str),
    "type": Field(str, choices=("uint16", "int16", "float32")),
    "access": Field(str, choices=("r", "rw")),
    "description": Field(str),
    "unit": Field(str, default=""),
    "scale": Field(float, required=False, gt=0),
    "min": Field(int, required=False),
    "max": Field(int, required=False),
    "enum": Field(str, required=False),
    "source": Field(str, required=False),
    "per_tooth": Field(bool, default=False),
    "stride": Field(int, required=False, min=1),
    "null": Field(int, required=False, min=0, max=65535),
})

_MAP = Table({
    "format": Field(str, choices=("scanhead-nc-map/1",)),
    "version": Field(int, min=1, max=65535),
    "word_order": Field(str, choices=("big", "little")),
    "max_teeth": Field(int, min=1, max=64),
    "scaled_offset": Field(int, min=1, max=65535),
    "enums": Table({}, allow_extra=True),
    "commands": Table({c: Field(list, item=str) for c in COMMANDS}),
    "register": ListOf(_REGISTER, min_length=1),
})


@dataclass(frozen=True)
class Register:
    """One value of the map: ``words`` registers from ``address``.

    ``scale`` is the value of one LSB for integer encodings (a uint16 progress
    in 0.1 % steps, the int32 copies of float results); ``source`` is the path
    into a ``regrind-result/1`` document the value comes from.
    """

    address: int
    name: str
    type: str
    access: str
    description: str
    unit: str = ""
    scale: float | None = None
    min: int | None = None
    max: int | None = None
    enum: str | None = None
    source: str | None = None
    scaled_copy_of: str | None = None
    null: int | None = None       # a uint16 result's encoding of null, where not NULL_UINT16 (a bit set
    #                               whose every bit means "measured" must read 0 when nothing is)

    @property
    def words(self) -> int:
        return _WORDS[self.type]


@dataclass(frozen=True)
class RegisterMap:
    """The validated, expanded register map (build with :func:`load_register_map`)."""

    version: int
    word_order: str
    max_teeth: int
    scaled_offset: int
    enums: Mapping[str, Mapping[str, int]]
    allowed_in: Mapping[str, frozenset[str]]
    registers: tuple[Register, ...]
    source: str = "<map>"
    by_name: Mapping[str, Register] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "by_name", {r.name: r for r in self.registers})

    # ------------------------------------------------------------ layout
    @property
    def end(self) -> int:
        """One past the last used address."""
        return max(r.address + r.words for r in self.registers)

    def writable(self) -> tuple[Register, ...]:
        return tuple(r for r in self.registers if r.access == "rw")

    def result_registers(self) -> tuple[Register, ...]:
        """Everything published with a result except the handshake words valid and seq."""
        return tuple(r for r in self.registers if r.source or r.scaled_copy_of
                     or r.name in ("result.teeth_count", "result.strategy_mask", "result.warning_count"))

    def span(self, registers: Iterable[Register]) -> tuple[int, int]:
        """``(first address, one past the last)`` covering ``registers``."""
        regs = list(registers)
        return min(r.address for r in regs), max(r.address + r.words for r in regs)

    def code(self, enum: str, name: str) -> int:
        """Numeric code of ``name`` in enum ``enum``; KeyError names both."""
        try:
            return self.enums[enum][name]
        except KeyError:
            raise KeyError(f"{name!r} is not in enum {enum!r} of {self.source}") from None

    def name_of(self, enum: str, code: int) -> str | None:
        return next((n for n, c in self.enums[enum].items() if c == code), None)

    # ---------------------------------------------------------- encoding
    def encode(self, reg: Register, value: Any) -> list[int]:
        """Words of ``value`` for ``reg`` (``None`` gives the null encoding)."""
        if reg.type == "float32":
            try:
                raw = struct.pack(">f", math.nan if value is None else float(value))
            except OverflowError:
                raise ResultDoesNotFit(f"{reg.name}: {value} is out of float32 range") from None
        elif reg.type == "int32":
            if value is None:
                iv = NULL_INT32
            else:
                iv = round(float(value) / reg.scale)
                if not NULL_INT32 < iv < 2**31:
                    raise ResultDoesNotFit(f"{reg.name}: {value} does not fit the int32 copy (scale {reg.scale})")
            raw = struct.pack(">i", iv)
        else:
            if value is None:
                iv = (NULL_UINT16 if reg.null is None else reg.null) if reg.type == "uint16" else -32768
            else:
                iv = round(float(value) / reg.scale) if reg.scale else int(value)
            lo, hi = (0, 0xFFFF) if reg.type == "uint16" else (-32768, 32767)
            if not lo <= iv <= hi:
                raise ResultDoesNotFit(f"{reg.name}: {value} does not fit {reg.type}")
            return [iv & 0xFFFF]
        words = [int.from_bytes(raw[0:2], "big"), int.from_bytes(raw[2:4], "big")]
        return words if self.word_order == "big" else words[::-1]

    def decode(self, reg: Register, words: list[int]) -> Any:
        """Value of ``reg`` from its words; the null encodings give ``None``."""
        if reg.type in ("uint16", "int16"):
            w = words[0]
            if reg.type == "int16":
                w = w - 0x10000 if w & 0x8000 else w
            return w * reg.scale if reg.scale else w
        ws = list(words) if self.word_order == "big" else list(words)[::-1]
        raw = ws[0].to_bytes(2, "big") + ws[1].to_bytes(2, "big")
        if reg.type == "float32":
            v = struct.unpack(">f", raw)[0]
            return None if math.isnan(v) else v
        iv = struct.unpack(">i", raw)[0]
        return None if iv == NULL_INT32 else iv * reg.scale

    def encode_result(self, result: Mapping[str, Any]) -> dict[int, int]:
        """Words (address -> word) of a ``regrind-result/1`` document.

        Raises :class:`ResultDoesNotFit` when the document has a tooth the map
        has no slot for: truncating a tool silently would hand the NC a wrong
        setup.
        """
        teeth = result.get("teeth") or []
        for tooth in teeth:
            if not isinstance(tooth.get("index"), int):
                raise ResultDoesNotFit(f"a tooth without an integer index: {tooth!r:.60}")
            if not 0 <= tooth["index"] < self.max_teeth:
                raise ResultDoesNotFit(
                    f"tooth index {tooth['index']} has no registers: the map holds {self.max_teeth} teeth "
                    f"(max_teeth in {self.source})")
        strategies = ((result.get("stock_removal") or {}).get("strategies")) or {}
        values: dict[str, Any] = {
            "result.teeth_count": len(teeth),
            "result.strategy_mask": sum(1 << i for i, s in enumerate(STRATEGIES) if s in strategies),
            "result.warning_count": len(result.get("warnings") or []),
        }
        for reg in self.registers:
            if reg.source:
                values[reg.name] = _lookup(result, reg.source)
        words: dict[int, int] = {}
        for reg in self.result_registers():
            value = values[reg.scaled_copy_of or reg.name]
            for i, w in enumerate(self.encode(reg, value)):
                words[reg.address + i] = w
        return words

    def decode_words(self, words: Mapping[int, int], registers: Iterable[Register]) -> dict[str, Any]:
        """Values by register name from an address -> word mapping."""
        return {r.name: self.decode(r, [words[r.address + i] for i in range(r.words)]) for r in registers}


def _lookup(doc: Mapping[str, Any], path: str) -> Any:
    """Value at ``path`` (``a.b.teeth[3].c``; ``teeth[3]`` is the tooth whose index is 3), or None."""
    node: Any = doc
    for part in path.split("."):
        name, _, idx = part.partition("[")
        node = node.get(name) if isinstance(node, Mapping) else None
        if idx and node is not None:
            want = int(idx.rstrip("]"))
            node = next((t for t in node if t.get("index") == want), None)
        if node is None:
            return None
    return node


def load_register_map(path: str | Path | None = None) -> RegisterMap:
    """Load and check the register map (default ``profiles/nc/registers.toml``).

    Errors are :class:`SchemaError` naming the file, the key and the problem.
    """
    path = Path(path) if path is not None else profiles_dir() / "nc" / "registers.toml"
    src = str(path)
    doc = load_toml(path, _MAP)
    enums = _check_enums(doc["enums"], src)
    allowed = {}
    for cmd, states in doc["commands"].items():
        bad = [s for s in states if s not in enums["state"]]
        if bad:
            raise SchemaError(src, f"commands.{cmd}", f"unknown state {bad[0]!r}")
        missing = [s for s in NEEDED_IN.get(cmd, ()) if s not in states]
        if missing:
            raise SchemaError(src, f"commands.{cmd}", f"must include {missing[0]!r} (the NC could not run a scan)")
        allowed[cmd] = frozenset(states)

    regs: list[Register] = []
    for n, entry in enumerate(doc["register"]):
        regs.extend(_expand(entry, doc, enums, src, f"register[{n}]"))
    regs.sort(key=lambda r: r.address)
    used: dict[int, str] = {}
    for r in regs:
        for a in range(r.address, r.address + r.words):
            if a in used:
                raise SchemaError(src, "register", f"{r.name} overlaps {used[a]} at address {a}")
            if a > 65535:
                raise SchemaError(src, "register", f"{r.name} ends past address 65535")
            used[a] = r.name
    names = [r.name for r in regs]
    dup = next((x for x in names if names.count(x) > 1), None)
    if dup:
        raise SchemaError(src, "register", f"name {dup!r} used twice")
    missing = [x for x in REQUIRED_NAMES if x not in names]
    if missing:
        raise SchemaError(src, "register", f"missing register {missing[0]!r}")
    by_name = {r.name: r for r in regs}
    for name in REQUIRED_NAMES:
        # the code writes these words itself (codes, counters, the version): one uint16 each, and the
        # NC writes exactly the cmd.* ones
        reg, access = by_name[name], "rw" if name.startswith("cmd.") else "r"
        if reg.type != "uint16" or reg.access != access:
            raise SchemaError(src, f"register {name}", f"must be uint16 with access {access!r} "
                                                       f"(is {reg.type}, {reg.access!r})")
    if by_name["result.seq"].address != by_name["result.valid"].address + 1:
        raise SchemaError(src, "register", "result.seq must directly follow result.valid (one read takes both)")
    return RegisterMap(version=doc["version"], word_order=doc["word_order"], max_teeth=doc["max_teeth"],
                       scaled_offset=doc["scaled_offset"], enums=enums, allowed_in=allowed,
                       registers=tuple(regs), source=src)


def _check_enums(raw: Mapping[str, Any], src: str) -> dict[str, dict[str, int]]:
    required = {"state": STATES, "command": ("none", *COMMANDS), "strategy": ("none", *STRATEGIES),
                "command_error": COMMAND_ERRORS}
    enums: dict[str, dict[str, int]] = {}
    for ename, table in raw.items():
        if not isinstance(table, Mapping):
            raise SchemaError(src, f"enums.{ename}", "must be a table of name = code")
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 65535:
                raise SchemaError(src, f"enums.{ename}.{k}", f"must be an integer 0..65535, got {v!r}")
        if len(set(table.values())) != len(table):
            raise SchemaError(src, f"enums.{ename}", "two names share a code")
        enums[ename] = dict(table)
    for ename, names in required.items():
        for name in names:
            if name not in enums.get(ename, {}):
                raise SchemaError(src, f"enums.{ename}.{name}", "missing")
    if enums["command"]["none"] != 0:
        raise SchemaError(src, "enums.command.none", "must be 0 (the command register reads 0 once taken)")
    return enums


_SOURCE_PART = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[\d+\])?")
_RANGE = {"uint16": (0, 0xFFFF), "int16": (-0x8000, 0x7FFF)}


def _expand(entry: dict, doc: dict, enums: Mapping, src: str, key: str) -> list[Register]:
    if entry.get("enum") is not None and entry["enum"] not in enums:
        raise SchemaError(src, f"{key}.enum", f"unknown enum {entry['enum']!r}")
    lo, hi = entry.get("min"), entry.get("max")
    type_lo, type_hi = _RANGE.get(entry["type"], (None, None))
    for bound in ("min", "max"):
        value = entry.get(bound)
        if value is not None and type_lo is not None and not type_lo <= value <= type_hi:
            raise SchemaError(src, f"{key}.{bound}", f"{value} is outside {entry['type']} ({type_lo}..{type_hi})")
    if lo is not None and hi is not None and lo > hi:
        raise SchemaError(src, f"{key}.min", f"{lo} is above max {hi}")
    source = entry.get("source")
    if source is not None and not all(_SOURCE_PART.fullmatch(part.replace("{i}", "0")) for part in source.split(".")):
        raise SchemaError(src, f"{key}.source", f"{source!r} is not a path like a.b.teeth[{{i}}].c")
    if entry["type"] == "float32" and entry.get("scale") is None:
        raise SchemaError(src, f"{key}.scale", "float32 results need the scale of their int32 copy")
    if entry["type"] == "float32" and not entry.get("source"):
        raise SchemaError(src, f"{key}.source", "missing (a float32 result is a value of the result document)")
    if entry["access"] == "rw" and entry["type"] != "uint16":
        raise SchemaError(src, f"{key}.type", "command registers are uint16")
    if entry.get("null") is not None and (entry["type"] != "uint16" or entry["access"] != "r"):
        raise SchemaError(src, f"{key}.null", "only uint16 result registers take their own null encoding")
    if entry["access"] == "rw" and entry.get("enum") is None and (entry.get("min") is None or entry.get("max") is None):
        raise SchemaError(src, key, "a command register needs an enum or min and max")
    count = doc["max_teeth"] if entry["per_tooth"] else 1
    if entry["per_tooth"]:
        if entry.get("stride") is None:
            raise SchemaError(src, f"{key}.stride", "missing (per_tooth entries repeat every stride registers)")
        if "{i}" not in entry["name"]:
            raise SchemaError(src, f"{key}.name", "per_tooth names must contain {i}")
    out: list[Register] = []
    for i in range(count):
        address = entry["address"] + i * (entry.get("stride") or 0)
        def fmt(text: str) -> str:
            return text.replace("{i}", str(i))

        base = Register(address=address, name=fmt(entry["name"]), type=entry["type"], access=entry["access"],
                        description=fmt(entry["description"]), unit=entry["unit"],
                        scale=None if entry["type"] == "float32" else entry.get("scale"),
                        min=entry.get("min"), max=entry.get("max"), enum=entry.get("enum"),
                        source=fmt(entry["source"]) if entry.get("source") else None, null=entry.get("null"))
        out.append(base)
        if entry["type"] == "float32":
            out.append(Register(address=address + doc["scaled_offset"], name=base.name + ".int",
                                type="int32", access="r", unit=entry["unit"], scale=entry["scale"],
                                description=f"{base.description} Scaled int32 copy.",
                                scaled_copy_of=base.name))
    return out
