"""The user docs stay in step with the product: every key the result writer emits, every key a
station or corner-response file may hold, and every command and option are documented.

Not a fuzz test; it lives beside the readers' fuzzing because it guards the same files'
documentation (docs/formats.md, docs/cli.md).
"""
from __future__ import annotations

import contextlib
import io
import json
import re
import sys
from pathlib import Path

import pytest

from scanner.cli import build_parser
from scanner.toml_schema import ListOf, Table

DOCS = Path(__file__).resolve().parents[2] / "docs"
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "geometry"))


def documented_names(page: str) -> set[str]:
    """Every identifier inside a backtick span of the page's prose and tables (`a.b[].c` gives a, b, c);
    examples in code blocks do not count."""
    text = re.sub(r"^```.*?^```", "", (DOCS / page).read_text(encoding="utf-8"), flags=re.M | re.S)
    return {name for span in re.findall(r"`([^`]+)`", text) for name in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", span)}


def key_names(doc, dynamic=("points", "strategies", "empty_lines")) -> set[str]:
    """Every key of the document tree, except the names under tables keyed by data (cameras, strategies)."""
    names, stack = set(), [doc]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            for k, x in v.items():
                names.add(k)
                if k in dynamic and isinstance(x, dict):
                    stack += list(x.values())
                else:
                    stack.append(x)
        elif isinstance(v, list):
            stack += v
    return names


def missing_from(page: str, names: set[str]) -> list[str]:
    known = documented_names(page)
    rule_u = "NAME_u" in known
    return sorted(n for n in names if n not in known and not (rule_u and n.endswith("_u") and n[:-2] in known))


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> dict:
    """A result with everything the writer emits: geometry, trust gate, wear and stock removal,
    from exact analytic end mills (no rendering: about 4 s)."""
    from synthetic import AnalyticMill, cast_cloud

    from scanner.analysis import analyse_scan

    sharp = analyse_scan(None, [2.0, 4.0], cloud=cast_cloud(AnalyticMill(), (0.0, 6.0), dz_mm=0.03))
    ref = tmp_path_factory.mktemp("ref") / "sharp.json"
    ref.write_text(json.dumps(sharp))
    worn = AnalyticMill(chamfer={1: (0.10, 0.15)}, chamfer_z_mm=(3.5, 4.5))
    doc = analyse_scan(None, [2.0, 4.0], reference=ref, cloud=cast_cloud(worn, (0.0, 6.0), dz_mm=0.03))
    assert doc["stock_removal"] is not None and doc["wear"] is not None
    return doc


def test_every_key_the_result_writer_emits_is_documented(analysed) -> None:
    assert missing_from("formats.md", key_names(analysed)) == []


def test_the_check_sees_an_undocumented_key(analysed) -> None:
    assert missing_from("formats.md", key_names({**analysed, "surprise_mm": 1.0})) == ["surprise_mm"]
    assert missing_from("formats.md", key_names({"rake_deg_u": 0.1, "surprise_u": 0.1})) == ["surprise_u"]


def _schema_keys(schema) -> set[str]:
    out, stack = set(), [schema]
    while stack:
        s = stack.pop()
        if isinstance(s, ListOf):
            s = s.table
        if isinstance(s, Table):
            out |= set(s.fields)
            stack += list(s.fields.values())
    return out


def test_every_station_and_corner_response_key_is_documented() -> None:
    from scanner.controller import station_config
    from scanner.wear import corner_response

    keys = _schema_keys(station_config._SCHEMA) | _schema_keys(station_config._CAMERA) | \
        _schema_keys(corner_response._SCHEMA)
    assert missing_from("formats.md", keys) == []


def _help(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return out.getvalue()


def _commands(argv: list[str] = []) -> list[list[str]]:
    """Every command path, from the help texts (``scanhead COMMAND ACTION``)."""
    text = _help(argv)
    positional = text.split("positional arguments:")[1].split("\n\n")[0] if "positional arguments:" in text else ""
    subs = re.findall(r"^    ([a-z][a-z-]*)\s", positional, re.M)
    paths = [argv] if argv else []
    for name in subs:
        paths += _commands([*argv, name])
    return paths


def test_every_command_and_option_is_documented() -> None:
    page = (DOCS / "cli.md").read_text(encoding="utf-8")
    commands = _commands()
    assert ["analyze"] in commands and ["profile", "flash"] in commands and ["sim", "render"] in commands
    missing = []
    for argv in commands:
        if "scanhead " + " ".join(argv) not in page:
            missing.append("scanhead " + " ".join(argv))
        missing += [f"scanhead {' '.join(argv)} {opt}" for opt in set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", _help(argv)))
                    if opt != "--help" and opt not in page]
    assert missing == []
