"""Property tests of the readers of files from outside (issue 17, part 5).

Readers: ``scan.json`` and its frames (``scanner.scan_format.open_scan`` and
``Scan.frame``), ``regrind-result/1`` (``scanner.result_format.load_result``,
and ``load_reference`` on what it accepts), station files
(``load_station``), tool-family profiles, head calibrations and corner
responses (all through ``scanner.toml_schema``). Inputs: valid documents,
then mutated ones (a key dropped, a value replaced by one of another type,
NaN, infinity, a huge or 5000-digit number, unicode with NUL and lone
surrogates, deep nesting), and mutated bytes (truncated or garbled text,
invalid UTF-8, truncated or garbled frame files). Every input must end either
accepted (and then usable by the code that reads it next) or in the reader's
documented error: a ``ValueError`` subclass of the format, one line, starting
with the file it names; never another exception.

Quick by default; ``SCANHEAD_FUZZ_EXAMPLES=N`` sets the examples per reader
(the long run: ``SCANHEAD_FUZZ_EXAMPLES=10000 pytest tests/fuzz/test_formats_readers.py
--hypothesis-show-statistics``). A hang would show as this file not finishing;
there is no wall-clock deadline (the machine is shared and loaded).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from firmware_host.profiles.schemas import load_family, load_head_calibration
from scanner.calibration import HeadCalibration
from scanner.controller.station_config import load_station
from scanner.paths import profiles_dir
from scanner.result_format import ResultFormatError, load_result
from scanner.scan_format import ScanFormatError, open_scan
from scanner.toml_schema import SchemaError
from scanner.wear import load_reference
from scanner.wear.corner_response import load_corner_response

EXAMPLES = int(os.environ.get("SCANHEAD_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize="SCANHEAD_FUZZ_EXAMPLES" not in os.environ,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# -- values and mutations, shared by every reader --------------------------------------------------

# 5000-digit numbers (past Python's int-to-str limit) come from garble(): neither json nor hypothesis print one
HUGE = st.sampled_from([10 ** 400, -(10 ** 400), 2 ** 64, 1e308, -1e308, 5e-324])
# Markers the writers expand in the text (neither json, the TOML writer nor hypothesis' printer copes with
# 1e5-deep nesting or an integer past Python's 4300-digit limit).
DEEP = "\x00deep:"
DIGITS = "\x00digits:"
NASTY_TEXT = st.one_of(st.text(max_size=12),
                       st.sampled_from(["", "\x00", "a\x00b", "\ud800", "../../etc/passwd", "/abs.png",
                                        "é/ß.png", "cam0/../../x.png", " ", "\u202e", "𝟙"]))
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), HUGE,
                    st.floats(allow_nan=True, allow_infinity=True), NASTY_TEXT)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(NASTY_TEXT, inner, max_size=4)),
                      max_leaves=12)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into the tree of dicts and lists (the root excluded)."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def mutate(data: st.DataObject, doc: Any) -> Any:
    """One or a few structural mutations of a document tree, in place; returns it."""
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        paths = _paths(doc)
        if not paths:
            return doc
        path = data.draw(st.sampled_from(paths), label="at")
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = data.draw(st.sampled_from(["drop", "replace", "extra", "wrap", "deep"]), label="action")
        if action == "drop":
            del parent[key]
        elif action == "replace":
            parent[key] = data.draw(VALUES, label="value")
        elif action == "extra" and isinstance(parent, dict):
            parent[data.draw(NASTY_TEXT, label="key")] = data.draw(VALUES, label="value")
        elif action == "wrap":
            parent[key] = [parent[key]]
        elif action == "deep":
            parent[key] = DEEP + str(data.draw(st.sampled_from([50, 2000, 100_000]), label="depth"))
    return doc


def garble(data: st.DataObject, raw: bytes) -> bytes:
    """A byte-level mutation: truncated, a span overwritten, invalid UTF-8, a 5000-digit number."""
    # half the inputs keep their bytes, so that the structural mutations reach the checks of the keys
    how = data.draw(st.sampled_from(["truncate", "overwrite", "utf8", "digits"] + ["same"] * 4), label="garble")
    if how == "truncate":
        return raw[:data.draw(st.integers(0, max(len(raw) - 1, 0)), label="keep")]
    if how == "overwrite" and raw:
        at = data.draw(st.integers(0, len(raw) - 1), label="offset")
        return raw[:at] + data.draw(st.binary(min_size=1, max_size=8), label="bytes") + raw[at + 8:]
    if how == "utf8":
        at = data.draw(st.integers(0, len(raw)), label="offset")
        return raw[:at] + b"\xff\xfe\xc3" + raw[at:]
    if how == "digits":  # a number grown past Python's 4300-digit limit
        digit = next((i for i, c in enumerate(raw) if chr(c).isdigit()), None)
        return raw if digit is None else raw[:digit] + b"7" * 5000 + raw[digit:]
    return raw


def _expand(text: str) -> str:
    """Replace the markers (quoted as json quotes them; the TOML writer does too) by what they stand for."""
    for mark, make in ((DEEP, lambda n: "[" * n + "0" + "]" * n), (DIGITS, lambda n: "7" * n)):
        quoted = json.dumps(mark)[:-1]
        while (at := text.find(quoted)) >= 0:
            end = text.index('"', at + len(quoted))
            text = text[:at] + make(int(text[at + len(quoted):end])) + text[end + 1:]
    return text


def dump_json(doc: Any) -> bytes:
    return _expand(json.dumps(doc, indent=1)).encode()


def read_or_refuse(read, kind: type, folder: Path, reader: str) -> None:
    """``read()`` ends accepted or in the documented refusal; the outcome is counted in the statistics."""
    try:
        read()
    except ValueError as exc:
        check_refusal(exc, kind, folder)
        whole_file = getattr(exc, "key", "") in ("", "<file>", "<json>", "<top>")
        event(f"{reader}: refused, {'the file (bytes, syntax)' if whole_file else 'a key'}")
    else:
        event(f"{reader}: accepted")


def check_refusal(exc: ValueError, kind: type, folder: Path) -> None:
    """The documented error: the format's exception, one line, naming a file (in ``folder``) and a key."""
    assert type(exc) is kind, f"{type(exc).__name__}: {exc}"
    msg = str(exc)
    assert "\n" not in msg, msg
    assert msg.startswith(str(folder)), msg
    assert getattr(exc, "key", getattr(exc, "source", None)) is not None


# -- regrind-scan/1 ----------------------------------------------------------------------------------

def _camera(w: int, h: int) -> dict:
    return {"size": [w, h], "K": [[50.0, 0.0, w / 2], [0.0, 50.0, h / 2], [0.0, 0.0, 1.0]],
            "dist": [0.0] * 5, "R": np.eye(3).tolist(), "t": [0.0, 0.0, 100.0]}


@st.composite
def scans(draw) -> tuple[dict, dict[str, np.ndarray]]:
    """A valid scan.json and its frames (path -> image), some recorded as crops."""
    names = draw(st.lists(st.sampled_from(["cam0", "cam1", "c"]), min_size=1, max_size=2, unique=True))
    sizes = {n: (draw(st.integers(1, 9)), draw(st.integers(1, 7))) for n in names}
    depth = draw(st.sampled_from([np.uint8, np.uint16]))
    frames, steps = {}, []
    for i in range(draw(st.integers(1, 3))):
        step = {}
        for n in draw(st.lists(st.sampled_from(names), unique=True)):
            rel = f"{n}/{i:05d}.png"
            w, h = sizes[n]
            if draw(st.booleans()):  # the contract's crop form: a part of the frame and where it lies
                cw, ch = draw(st.integers(1, w)), draw(st.integers(1, h))
                origin = [draw(st.integers(0, w - cw)), draw(st.integers(0, h - ch))]
                w, h, step[n] = cw, ch, {"file": rel, "origin": origin}
            else:
                step[n] = rel
            frames[rel] = (np.arange(w * h).reshape(h, w) * 37 % 250).astype(depth)
        steps.append({"theta_deg": draw(st.floats(-720, 720)), "frames": step})
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0.0, 1.0, 0.0, 0.0]},
           "cameras": {n: _camera(*sizes[n]) for n in names}, "steps": steps}
    if draw(st.booleans()):
        doc["tool_id"] = draw(NASTY_TEXT)
    if draw(st.booleans()):
        n = names[0]
        frames[f"{n}/background.png"] = np.zeros(sizes[n][::-1], depth)
        doc["background"] = {n: f"{n}/background.png"}
    return doc, frames


def _write_scan(folder: Path, doc: dict, frames: dict[str, np.ndarray], data: st.DataObject,
                garble_frames: bool) -> None:
    for rel, img in frames.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        ok, png = cv2.imencode(".png", img)
        assert ok
        raw = png.tobytes()
        if garble_frames and data.draw(st.booleans(), label="garble this frame"):
            raw = garble(data, raw)
        (folder / rel).write_bytes(raw)
    (folder / "scan.json").write_bytes(dump_json(doc) if not garble_frames else garble(data, dump_json(doc)))


def _read_everything(folder: Path) -> None:
    scan = open_scan(folder)
    for s in scan.steps:
        for cam in s.frames:
            img = scan.frame(s.index, cam)
            assert img.shape == scan.cameras[cam].size_px[::-1]
    for cam in scan.background:
        scan.background_frame(cam)


@FUZZ
@given(scans(), st.data())
def test_valid_scans_are_read_whole(scan, data) -> None:
    doc, frames = scan
    with tempfile.TemporaryDirectory() as tmp:
        _write_scan(Path(tmp), doc, frames, data, garble_frames=False)
        _read_everything(Path(tmp))


def _scan_doc(**over: Any) -> tuple[dict, dict]:
    """A one-step scan.json with keys replaced, and a 1x1 frame ``c.png``."""
    doc = {"format": "regrind-scan/1", "laser": {"plane": [0.0, 1.0, 0.0, 0.0]}, "cameras": {"c": _camera(2, 2)},
           "steps": [{"theta_deg": 0.0, "frames": {}}]}
    return {**doc, **over}, {"c.png": np.full((1, 1), 200, np.uint8)}


# Found by this test; each raised what is noted before the fix.
@FUZZ
@given(scans(), st.data())
@example(scan=_scan_doc(format=DEEP + "2000"), data=None)        # RecursionError from json
@example(scan=_scan_doc(format=DIGITS + "5000"), data=None)      # ValueError: Exceeds the limit (4300 digits)
@example(scan=_scan_doc(steps=[{"theta_deg": 10 ** 400, "frames": {}}]), data=None)  # OverflowError
@example(scan=_scan_doc(cameras={"c": {**_camera(2, 2), "t": [0, 0, 10 ** 400]}}), data=None)  # OverflowError
@example(scan=_scan_doc(steps=[{"theta_deg": 0, "frames": {"c": "a\x00.png"}}]), data=None)  # ValueError: NUL
@example(scan=_scan_doc(steps=[{"theta_deg": 0, "frames": {"c": "\ud800.png"}}]), data=None)  # UnicodeEncodeError
@example(scan=_scan_doc(steps=[{"theta_deg": 0, "frames": {"c": {"file": "c.png", "origin": [0, 10 ** 400]}}}]),
         data=None)  # the crop form: an origin beyond any image is refused, not compared
@example(scan=_scan_doc(cameras={"c": _camera(2 ** 40, 2)},
                       steps=[{"theta_deg": 0, "frames": {"c": {"file": "c.png", "origin": [0, 0]}}}]),
         data=None)  # MemoryError: a 1x1 crop placed on a 2 TiB frame
@example(scan=_scan_doc(steps=[{"theta_deg": 0, "frames": {"a\nb": "c.png"}}]), data=None)  # a two-line message
def test_mutated_scans_are_read_or_refused(scan, data) -> None:
    doc, frames = scan
    if data is not None:
        doc = mutate(data, doc)
    with tempfile.TemporaryDirectory() as tmp:
        _write_scan(Path(tmp), doc, frames, data, garble_frames=data is not None and data.draw(st.booleans(),
                                                                                                label="bytes too"))
        read_or_refuse(lambda: _read_everything(Path(tmp)), ScanFormatError, Path(tmp), "scan")


# -- regrind-result/1 --------------------------------------------------------------------------------

MEASURE = st.one_of(st.none(), st.floats(-400, 400, allow_nan=False))


@st.composite
def results(draw) -> dict:
    n = draw(st.integers(0, 4))
    tooth = lambda i: {"index": i, **{k: draw(MEASURE) for k in (  # noqa: E731
        "edge_angle_deg", "edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg")}}
    sections = [{"z_mm": draw(st.floats(0, 100)), "diameter_mm": draw(MEASURE),
                 "envelope_diameter_mm": draw(MEASURE), "runout_mm": draw(MEASURE),
                 "teeth": [tooth(i) for i in range(n)]} for _ in range(draw(st.integers(0, 3)))]
    strategies = {name: {"new_diameter_mm": draw(MEASURE), "equalised_diameter_mm": draw(MEASURE),
                         "teeth": [{"index": i, "rake_depth_mm": draw(MEASURE), "clearance_depth_mm": draw(MEASURE),
                                    "area_mm2": draw(MEASURE)} for i in range(n)]}
                  for name in ("keep_length", "keep_diameter", "min_removal")}
    return {"format": "regrind-result/1",
            "tool": {"flutes": n, "diameter_mm": draw(MEASURE), "runout_mm": draw(MEASURE),
                     "helix_deg": draw(MEASURE)},
            "teeth": [{**tooth(i), "helix_deg": draw(MEASURE)} for i in range(n)],
            "sections": sections,
            "stock_removal": draw(st.sampled_from([None, {"reference": "r", "strategies": strategies}])),
            "warnings": draw(st.lists(st.text(max_size=5), max_size=2))}


def _load_result_and_reference(path: Path) -> None:
    load_result(path)
    load_reference(path)  # what scanhead analyze --reference does with an accepted one


@FUZZ
@given(results())
def test_valid_results_are_read(doc) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "result.json"
        path.write_bytes(dump_json(doc))
        assert load_result(path) == doc
        assert load_reference(path).flutes == doc["tool"]["flutes"]


_RESULT = {"format": "regrind-result/1", "tool": {"flutes": 0}, "teeth": [], "sections": []}


@FUZZ
@given(results(), st.data())
@example(doc={**_RESULT, "tool": {"flutes": 0, "diameter_mm": 10 ** 400}}, data=None)  # OverflowError
@example(doc={**_RESULT, "teeth": DEEP + "100000"}, data=None)                         # RecursionError
@example(doc={**_RESULT, "teeth": [{"index": 0, "rake_deg": DIGITS + "5000"}]}, data=None)  # ValueError: 4300 digits
@example(doc={**_RESULT, "stock_removal": {"strategies": {"a\nb": 1}}}, data=None)  # a two-line message
def test_mutated_results_are_read_or_refused(doc, data) -> None:
    raw = dump_json(doc) if data is None else garble(data, dump_json(mutate(data, doc)))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "result.json"
        path.write_bytes(raw)
        read_or_refuse(lambda: _load_result_and_reference(path), ResultFormatError, Path(tmp), "result")


# -- TOML: stations, families, head calibrations, corner responses --------------------------------

def toml_text(doc: dict) -> str:
    """A minimal TOML writer (tomllib only reads): tables, arrays of tables, inline values."""
    lines: list[str] = []

    def key(k: Any) -> str:
        return json.dumps(str(k))

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):  # not ASCII-escaped: a lone surrogate reaches the file as invalid UTF-8
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + "}"
        return '""'  # None: TOML has no null

    def table(d: dict, name: list[str]) -> None:
        for k, v in d.items():
            if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
                lines.append(f"{key(k)} = {value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append(f"[{'.'.join(key(n) for n in name + [k])}]")
                table(v, name + [k])
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    lines.append(f"[[{'.'.join(key(n) for n in name + [k])}]]")
                    table(x, name + [k])

    table(doc, [])
    return _expand("\n".join(lines) + "\n")


def _shipped(rel: str) -> dict:
    import tomllib

    return tomllib.loads((profiles_dir() / rel).read_text(encoding="utf-8"))


SHIPPED_TOML = {
    "station": "stations/sim.toml", "family": "families/endmill-4f-d12.toml",
    "head": "heads/EMU-0001.toml", "corner_response": "corner_response/default_endmill_4f_12_2deg.toml"}


def _station_loaded(path: Path) -> None:
    cfg = load_station(path)
    for number in cfg.raw["families"]:
        cfg.family_for(int(number))
    cfg.corner_response_for(2.0)


def _head_loaded(path: Path) -> None:
    cfg = load_head_calibration(path)
    HeadCalibration.from_dict(cfg["laser"], cfg["cameras"])  # what the service does next


def _family_loaded(path: Path) -> None:
    load_family(path)
    load_reference(path)  # a family is a reference of scanhead analyze


READERS = {"station": _station_loaded, "family": _family_loaded, "head": _head_loaded,
           "corner_response": load_corner_response}


@pytest.mark.parametrize("change", [
    lambda d: d["sections"].append({"z_mm": 1.0, "teeth": [7]}),
    lambda d: d["sections"].append({"z_mm": 1.0, "runout_mm": "0.1", "teeth": []}),
    lambda d: d.update(stock_removal={"strategies": {"keep_length": {"new_diameter_mm": "x"}}}),
    lambda d: d.update(stock_removal={"strategies": {"keep_length": {"teeth": [{"index": 0, "area_mm2": []}]}}}),
    lambda d: d["tool"].update(diameter_mm_u=-0.1),
    lambda d: d["tool"].update(flutes=True),
    lambda d: d.update(warnings="none"),
])
def test_results_outside_the_contract_are_refused(tmp_path: Path, change) -> None:
    """What the contract does not allow, below the top level too (accepted before; these are not fuzzed)."""
    doc = json.loads(json.dumps(_RESULT))
    change(doc)
    path = tmp_path / "result.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultFormatError) as info:
        load_result(path)
    check_refusal(info.value, ResultFormatError, tmp_path)


def _toml_case(kind: str, doc: dict | None, raw: bytes | None = None) -> None:
    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "profile.toml"
        path.write_bytes(raw if raw is not None else toml_text(doc).encode("utf-8", "surrogatepass"))
        read_or_refuse(lambda: READERS[kind](path), SchemaError, folder, kind)
    finally:
        shutil.rmtree(folder)


@FUZZ
@given(st.sampled_from(sorted(SHIPPED_TOML)))
def test_shipped_profiles_survive_the_writer(kind) -> None:
    """The test's TOML writer itself: every shipped profile, rewritten, still loads."""
    folder = Path(tempfile.mkdtemp())
    try:
        path = folder / "profile.toml"
        path.write_text(toml_text(_shipped(SHIPPED_TOML[kind])), encoding="utf-8")
        READERS[kind](path)
    finally:
        shutil.rmtree(folder)


def _with(kind: str, table: str, key: str, value: Any) -> dict:
    doc = _shipped(SHIPPED_TOML[kind])
    doc[table][key] = value
    return doc


@FUZZ
@given(st.sampled_from(sorted(SHIPPED_TOML)), st.data(), st.none())
@example(kind="station", data=None, doc=_with("station", "families", "²", "x.toml"))  # ValueError from int('²')
@example(kind="family", data=None, doc=_with("family", "nominal", "helix_deg", 10 ** 400))  # OverflowError
@example(kind="family", data=None, doc=_with("family", "nominal", "flutes", DIGITS + "5000"))  # ValueError: digits
@example(kind="head", data=None, doc=_with("head", "head", "serial", "\ud800"))  # UnicodeDecodeError
@example(kind="family", data=None, doc={**_shipped(SHIPPED_TOML["family"]), "\n": ""})  # a two-line message
def test_mutated_profiles_are_read_or_refused(kind, data, doc) -> None:
    if data is not None:
        doc = mutate(data, _shipped(SHIPPED_TOML[kind]))
    text = toml_text(doc).encode("utf-8", "surrogatepass")  # a lone surrogate: invalid UTF-8 in the file
    _toml_case(kind, None, text if data is None else garble(data, text))
