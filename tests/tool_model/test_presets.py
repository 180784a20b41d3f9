"""Tool files: presets load, bad files are refused with one line naming file, key and problem."""
import pytest

from scanner.toml_schema import SchemaError
from scanner.tool_model import list_tools, load_tool

GOOD = """
radius_mm = 6.0
flutes = 3
helix_deg = 30.0
core_radius_mm = 3.6
length_mm = 50.0
flute_length_mm = 20.0
[tooth]
rake_deg = 6.0
clearance_deg = 8.0
land_mm = 0.5
secondary_clearance_deg = 20.0
secondary_mm = 2.5
rake_face_mm = 1.2
"""


def test_required_presets_exist():
    names = list_tools()
    assert {"cylinder_10", "paper_table1", "endmill_4f_12"} <= set(names)
    for n in names:
        assert load_tool(n).name == n


def test_load_by_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    tool = load_tool(p)
    assert tool.name == "mine" and tool.flutes == 3
    assert [t.index_deg for t in tool.teeth] == pytest.approx([0.0, 120.0, 240.0])


@pytest.mark.parametrize("change, key, problem", [
    (("radius_mm = 6.0", "radius_mm = -6.0"), "radius_mm", "must be >= 1.0"),
    (("flutes = 3", "flutes = 3.5"), "flutes", "must be an integer"),
    (("land_mm = 0.5", "lnd_mm = 0.5"), "tooth.lnd_mm", "unknown key"),
    (("core_radius_mm = 3.6", "core_radius_mm = 7.0"), "core_radius_mm", "must be > 0 and < radius_mm"),
    (("secondary_clearance_deg = 20.0", "secondary_clearance_deg = 5.0"), "teeth[0].secondary_clearance_deg",
     "steeper"),
    (("rake_face_mm = 1.2", ""), "teeth[0].rake_face_mm", "missing"),
    (("secondary_mm = 2.5", "secondary_mm = 9.0"), "", "secondary_mm too long"),
    (("rake_face_mm = 1.2", "rake_face_mm = 3.0"), "", "rake face ends inside the core"),
])
def test_bad_tool_files_refused_with_one_line(tmp_path, change, key, problem):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(*change))
    with pytest.raises(SchemaError) as exc:
        load_tool(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg and problem in msg
    assert exc.value.key == key


def test_bad_wear_refused(tmp_path):
    p = tmp_path / "worn.toml"
    p.write_text(GOOD + '[[wear]]\nkind = "chamfer"\ntooth = 5\nz_mm = [35.0, 40.0]\na_mm = 0.1\nb_mm = 0.1\n')
    with pytest.raises(SchemaError, match="no such tooth"):
        load_tool(p)
    p.write_text(GOOD + '[[wear]]\nkind = "chamfer"\ntooth = 0\nz_mm = [35.0, 40.0]\na_mm = 0.1\nb_mm = 0.8\n')
    with pytest.raises(SchemaError, match="inside rake_face_mm"):
        load_tool(p)


def test_unknown_preset_lists_known_ones():
    with pytest.raises(SchemaError, match="cylinder_10"):
        load_tool("no_such_tool")


def test_worn_variant_names_its_base(tmp_path):
    worn = load_tool("endmill_4f_12_chamfered")
    sharp = load_tool("endmill_4f_12")
    assert worn.teeth == sharp.teeth and worn.radius_mm == sharp.radius_mm and worn.helix_deg == sharp.helix_deg
    assert len(worn.wear) == 4 and not sharp.wear
    (tmp_path / "a.toml").write_text('base = "b.toml"\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(SchemaError, match="leads back"):
        load_tool(tmp_path / "a.toml")


def test_not_toml_refused(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("radius_mm = = 3\n")
    with pytest.raises(SchemaError, match="not valid TOML"):
        load_tool(p)
