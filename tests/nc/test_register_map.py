"""The register map file, its encodings, the generated documentation and the link configuration."""
from __future__ import annotations

import struct
import tomllib
from pathlib import Path

import pytest

from machine_interface.nc import load_nc_config, load_push_config, load_register_map
from machine_interface.nc.docgen import main as docgen_main, render_markdown
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

REPO = Path(__file__).resolve().parents[2]
MAP = profiles_dir() / "nc" / "registers.toml"


def test_map_expands_teeth_and_int_copies(register_map):
    m = register_map
    assert m.max_teeth == 8 and m.word_order == "big"
    assert [m.by_name[f"tooth{i}.rake_deg"].address for i in range(8)] == [112 + 10 * i for i in range(8)]
    for r in m.registers:
        if r.type == "float32":
            copy = m.by_name[r.name + ".int"]
            assert copy.address == r.address + m.scaled_offset and copy.type == "int32" and copy.scale
    names = {r.name for r in m.registers}
    for s in ("keep_length", "keep_diameter", "min_removal"):
        assert {f"{s}.new_diameter_mm", f"{s}.equalised_diameter_mm", f"{s}.tooth7.rake_depth_mm",
                f"{s}.tooth7.clearance_depth_mm"} <= names
    assert set(m.enums["state"]) == {"idle", "homing", "scanning", "analysing", "publishing", "done",
                                     "fault", "aborted"}
    assert all(r.type == "uint16" for r in m.writable())


def load_register_map_with(edit, tmp_path):
    p = tmp_path / "registers.toml"
    p.write_text(edit(MAP.read_text(encoding="utf-8")), encoding="utf-8")
    return load_register_map(p)


def test_encodings(register_map, tmp_path):
    m = register_map
    f, i = m.by_name["tool.runout_mm"], m.by_name["tool.runout_mm.int"]
    words = m.encode(f, -1.5)
    assert words == [0xBFC0, 0x0000]
    assert m.decode(f, words) == -1.5 and m.decode(f, m.encode(f, None)) is None
    assert m.encode(i, -1.5) == list(struct.unpack(">HH", struct.pack(">i", -1500)))
    assert m.decode(i, m.encode(i, 0.0123)) == pytest.approx(0.012)  # 1 um resolution
    assert m.decode(i, m.encode(i, None)) is None
    progress = m.by_name["status.progress"]
    assert m.encode(progress, 37.56) == [376]
    little = load_register_map_with(lambda t: t.replace('word_order = "big"', 'word_order = "little"'), tmp_path)
    assert little.encode(little.by_name["tool.runout_mm"], -1.5) == [0x0000, 0xBFC0]


def test_encode_result_reads_teeth_by_index(register_map, sample_result):
    m = register_map
    sample_result["teeth"].reverse()  # order in the list does not matter, the index does
    words = m.encode_result(sample_result)
    values = m.decode_words(words, m.result_registers())
    assert values["tooth0.edge_distance_mm.int"] == pytest.approx(9.650)
    assert values["tooth2.edge_distance_mm.int"] == pytest.approx(9.638)
    assert values["result.flutes"] == 3
    empty = m.decode_words(m.encode_result({}), m.result_registers())
    assert empty["result.flutes"] == 0xFFFF and empty["result.teeth_count"] == 0
    assert all(v is None for k, v in empty.items() if not k.startswith("result.") and not k.endswith(".quality"))
    # a quality word reads 0 when nothing is measured, never 65535 (every bit "measured and within target")
    assert all(v == 0 for k, v in empty.items() if k.endswith(".quality"))


def test_quality_words_carry_each_tooth_s_bits(register_map, sample_result):
    m = register_map
    for t in sample_result["teeth"]:
        t["quality"] = 0x0100 * t["index"] + 0x1F
    values = m.decode_words(m.encode_result(sample_result), m.result_registers())
    assert [values[f"tooth{i}.quality"] for i in range(m.max_teeth)] == \
        [0x1F, 0x11F, 0x21F] + [0] * (m.max_teeth - 3)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("address = 112\n", "address = 111\n", 1), "overlaps"),
    (lambda t: t.replace("aborted = 7\n", "", 1), "enums.state.aborted: missing"),
    (lambda t: t.replace('ack = ["done"]', 'ack = ["finished"]'), "commands.ack: unknown state 'finished'"),
    (lambda t: t.replace('name = "status.alive"', 'name = "status.heartbeat"'), "missing register 'status.alive'"),
    (lambda t: t.replace('access = "rw"\nenum = "strategy"', 'access = "write"\nenum = "strategy"'),
     "access: must be one of"),
    (lambda t: t.replace("max_teeth = 8", "max_teeth = 0"), "max_teeth: must be >= 1"),
    (lambda t: t.replace("scale = 0.001\nsource = \"tool.helix_deg\"", "source = \"tool.helix_deg\""),
     "scale: float32 results need"),
    (lambda t: t.replace("stride = 10\n", "", 1), "stride: missing"),
    (lambda t: t.replace('enum = "strategy"', 'enum = "strategies"', 1), "unknown enum 'strategies'"),
    (lambda t: t + "\n[[register]]\naddress = 65535\nname = \"x\"\ntype = \"float32\"\naccess = \"r\"\n"
                   "scale = 1.0\nsource = \"tool.diameter_mm\"\ndescription = \"x\"\n", "past address 65535"),
    (lambda t: t.replace("address = 31\n", "address = 36\n"), "result.seq must directly follow"),
])
def test_bad_map_is_refused_with_one_line(edit, message, tmp_path):
    with pytest.raises(SchemaError, match=message) as err:
        load_register_map_with(edit, tmp_path)
    assert str(tmp_path / "registers.toml") in str(err.value) and "\n" not in str(err.value)


def test_generated_register_doc_is_current(register_map):
    doc = REPO / "docs" / "nc_registers.md"
    assert doc.read_text(encoding="utf-8") == render_markdown(register_map), \
        "regenerate: python -m machine_interface.nc.docgen > docs/nc_registers.md"
    assert docgen_main(["--check", str(doc)]) == 0
    text = doc.read_text(encoding="utf-8")
    for r in register_map.registers:
        assert f"| {r.address} | {40001 + r.address} | `{r.name}` |" in text


def test_config_loads_and_refuses_bad_values(tmp_path):
    cfg, push = load_nc_config(), load_push_config()
    assert cfg.transport == "tcp" and cfg.host == "127.0.0.1" and cfg.allow == ()
    assert push.retries >= 0 and push.timeout_s > 0
    src = (profiles_dir() / "nc" / "server.toml").read_text(encoding="utf-8")
    assert tomllib.loads(src)["server"]["rtu"]["parity"] in ("N", "E", "O")
    for old, new, message in [('parity = "E"', 'parity = "X"', "server.rtu.parity: must be one of"),
                              ("allow = []", 'allow = ["plc.local"]', "server.tcp.allow[0]: must be an IP address"),
                              ("unit_id = 1 ", "unit_id = 300 ", "server.unit_id: must be <= 247"),
                              ("timeout_s = 0.5", "timeout_s = 0", "push.timeout_s: must be > 0")]:
        assert old in src, old
        p = tmp_path / "server.toml"
        p.write_text(src.replace(old, new, 1), encoding="utf-8")
        with pytest.raises(SchemaError, match=message.replace("[", r"\[").replace("]", r"\]")):
            load_nc_config(p)


def test_result_values_that_cannot_be_encoded(register_map, sample_result):
    from machine_interface.nc import ResultDoesNotFit

    with pytest.raises(ResultDoesNotFit, match=r"tool.diameter_mm: 1e\+40 is out of float32 range"):
        register_map.encode_result(dict(sample_result, tool=dict(sample_result["tool"], diameter_mm=1e40)))
    with pytest.raises(ResultDoesNotFit, match="tool.runout_mm.int: 3000000.0 does not fit the int32 copy"):
        register_map.encode_result(dict(sample_result, tool=dict(sample_result["tool"], runout_mm=3e6)))
    with pytest.raises(ResultDoesNotFit, match="without an integer index"):
        register_map.encode_result(dict(sample_result, teeth=[{"rake_deg": 1.0}]))
