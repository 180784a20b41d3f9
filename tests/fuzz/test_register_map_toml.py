"""Property tests: the register map loader on mutated ``profiles/nc/registers.toml``.

Whatever the file holds, loading ends in a usable map (the server's image,
the result encoding and the documentation all work on it) or in a
SchemaError naming the file and the key: never another exception.
``NC_FUZZ_EXAMPLES`` sets the number of examples.
"""
from __future__ import annotations

import asyncio
import json
import math
import os
import tempfile
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from machine_interface.nc import NcServer, load_nc_config
from machine_interface.nc.docgen import render_markdown
from machine_interface.nc.errors import ResultDoesNotFit
from machine_interface.nc.register_map import load_register_map
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError
from tests.nc.conftest import SAMPLE_RESULT

EXAMPLES = int(os.environ.get("NC_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SOURCE = profiles_dir() / "nc" / "registers.toml"
TEXT = SOURCE.read_text(encoding="utf-8")
DOC = tomllib.loads(TEXT)


def inline(value) -> str:
    """``value`` as an inline TOML value (tables and arrays of tables inline too)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, str)):
        return json.dumps(value) if isinstance(value, str) else str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(inline(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k))} = {inline(v)}" for k, v in value.items()) + "}"


def dump(doc: dict) -> str:
    return "\n".join(f"{json.dumps(str(k))} = {inline(v)}" for k, v in doc.items()) + "\n"


def changed(name: str, top: dict | None = None, **fields) -> str:
    """The shipped map with ``fields`` of register ``name`` (None: left out) and ``top`` keys replaced, as TOML."""
    doc = json.loads(json.dumps(DOC))
    reg = next(r for r in doc["register"] if r["name"] == name)
    reg.update(fields)
    for field in [f for f, v in fields.items() if v is None]:   # None: the field left out
        del reg[field]
    doc.update(top or {})
    return dump(doc)


def outcome(text: str) -> None:
    """Load ``text`` as the map: a usable map or a SchemaError naming the key."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "registers.toml"
        path.write_text(text, encoding="utf-8")
        try:
            m = load_register_map(path)
        except SchemaError as exc:
            assert exc.source == str(path)
            assert exc.key or exc.problem.startswith("not valid TOML"), str(exc)
            return
    taken = []
    server = NcServer(load_nc_config(), m, taken.append)     # the image: status words set, result empty
    render_markdown(m)
    # the NC can command the scanner through it: a start written is taken and counted
    profile = m.by_name["cmd.profile_number"]
    for reg, value in ((profile, max(profile.min, 1)), (m.by_name["cmd.command"], m.code("command", "start"))):
        assert asyncio.run(server.execute(6, reg.address, 1, [value])) is None, f"{reg.name} = {value} refused"
    assert [c.kind for c in taken] == ["start"] and server.image.get("status.command_count") == 1
    try:
        m.encode_result(SAMPLE_RESULT)
    except ResultDoesNotFit:
        pass  # documented: a result the map has no room for


scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.integers(-3, 70000),
                    st.floats(allow_nan=True), st.text(max_size=12),
                    st.sampled_from(("uint16", "int16", "int32", "float32", "r", "rw", "state", "command",
                                     "{i}", "tooth{i}.x", "result.seq", "status.state", "idle",
                                     "teeth[{i}].x", "teeth[x].y", "teeth[{i}", "a..b")))
values = st.recursive(scalars.filter(lambda v: v is not None),
                      lambda inner: st.one_of(st.lists(inner, max_size=3),
                                              st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                      max_leaves=6)


@st.composite
def mutated(draw):
    doc = json.loads(json.dumps(DOC))   # a deep copy with plain types
    for _ in range(draw(st.integers(1, 3))):
        node = doc
        while True:   # walk down to a table or array, then change one of its entries
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            if not keys:
                break
            key = draw(st.sampled_from(keys))
            child = node[key]
            if isinstance(child, (dict, list)) and child and draw(st.booleans()):
                node = child
                continue
            op = draw(st.sampled_from(("replace", "replace", "delete", "duplicate", "rename")))
            if op == "replace":
                node[key] = draw(values)
            elif op == "delete":
                del node[key]
            elif op == "duplicate" and isinstance(node, list):
                node.insert(key, json.loads(json.dumps(child)))
            elif op == "rename" and isinstance(node, dict):
                node[draw(st.text(max_size=10))] = node.pop(key)
            break
    return dump(doc)


@FUZZ
@given(text=mutated())
@example(text=dump(DOC))
# found by this test, each loaded and then failed in use:
@example(text=changed("tooth{i}.edge_distance_mm", source="teeth[x].edge_distance_mm"))   # ValueError encoding
@example(text=changed("tooth{i}.edge_distance_mm", source="teeth[{i}"))                    # TypeError encoding
@example(text=changed("status.map_version", top={"version": 40000}, type="int16"))          # image: does not fit
@example(text=changed("cmd.command", access="r"))               # the NC could not write a command
@example(text=changed("cmd.profile_number", min=10, max=2))     # no profile number writable
@example(text=dump({**DOC, "commands": {**DOC["commands"], "start": ["done", "aborted"]}}))  # no start from idle
@example(text=changed("min_removal.tooth{i}.rake_depth_mm", source=None))   # KeyError encoding a result
def test_a_mutated_map_loads_or_names_the_key(text):
    outcome(text)


@FUZZ
@given(cut=st.integers(0, len(TEXT)), length=st.integers(0, 40), insert=st.text(max_size=30))
def test_a_damaged_file_loads_or_names_the_key(cut, length, insert):
    outcome(TEXT[:cut] + insert + TEXT[cut + length:])
