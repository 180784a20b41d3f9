"""References: nominal tool families and earlier results; refusal of one that is not this tool's."""
import json
import math

import pytest

from scanner.paths import profiles_dir
from scanner.result_format import ResultFormatError, build_result, section_summary
from scanner.toml_schema import SchemaError
from scanner.wear import ReferenceMismatchError, WearError, load_reference, stock_removal


def test_family_profile(tooth):
    ref = load_reference(profiles_dir() / "families" / "endmill-4f-d12.toml")
    assert (ref.kind, ref.flutes, ref.diameter_mm, ref.rake_deg) == ("nominal", 4, 12.0, -4.0)
    assert ref.tooth_value(3, "clearance_deg") == 40.0
    assert ref.tooth_value(3, "edge_distance_mm") == 6.0
    assert load_reference("endmill-4f-d12") == ref  # a family name finds profiles/families/
    with pytest.raises(ReferenceMismatchError, match="4 flutes, the scanned tool 1"):
        stock_removal([tooth().section()], ref)


def _result(path, flutes, edge_distance, rake=5.0):
    teeth = [{"index": i, "edge_angle_deg": 90.0 * i, "edge_distance_mm": edge_distance, "rake_deg": rake + i,
              "clearance_deg": 12.0, "wedge_deg": 73.0 - i} for i in range(flutes)]
    doc = build_result([section_summary(10.0, teeth, 2 * edge_distance)], {i: 30.0 for i in range(flutes)})
    path.write_text(json.dumps(doc))
    return path


def test_earlier_result(tmp_path, tooth):
    ref = load_reference(_result(tmp_path / "old.json", 1, 6.02))
    assert (ref.kind, ref.flutes, ref.source) == ("result", 1, "result old.json")
    assert ref.tooth_value(0, "rake_deg") == 5.0
    block = stock_removal([tooth(chamfer=(0.1, 0.1)).section()], ref)
    assert block["reference"] == "result old.json"
    # 12.00 measured vs 12.04 before: within the 5 % refusal, beyond nothing else
    assert block["strategies"]["keep_length"]["teeth"][0]["clearance_depth_mm"] > 0


def test_far_off_diameter_is_refused(tmp_path, tooth):
    ref = load_reference(_result(tmp_path / "old.json", 1, 7.0))
    with pytest.raises(ReferenceMismatchError, match=r"diameter 14.000 mm, the scanned tool 12.000 mm"):
        stock_removal([tooth().section()], ref)
    near = load_reference(_result(tmp_path / "near.json", 1, 6.1))
    block = stock_removal([tooth().section()], near)
    assert any("differs from the reference 12.200 mm" in w for w in block["warnings"])


def test_angle_departure_warns(tmp_path, tooth):
    ref = load_reference(_result(tmp_path / "old.json", 1, 6.0, rake=8.0))
    block = stock_removal([tooth(rake_deg=5.0).section()], ref)
    assert any("tooth 0: rake_deg 5.00 differs from the reference 8.00" in w for w in block["warnings"])


def test_bad_references(tmp_path):
    with pytest.raises(WearError, match="reference must be"):
        load_reference(tmp_path / "notes.txt")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "regrind-result/1", "tool": {"flutes": 2}}')
    with pytest.raises(ResultFormatError, match="teeth: missing"):
        load_reference(bad)
    fam = tmp_path / "fam.toml"
    text = (profiles_dir() / "families" / "endmill-4f-d12.toml").read_text()
    fam.write_text(text.replace("flutes = 4", 'flutes = "four"'))
    with pytest.raises(SchemaError, match="nominal.flutes: must be an integer"):
        load_reference(fam)


def test_reference_needs_sections():
    ref = load_reference("endmill-4f-d12")
    with pytest.raises(WearError, match="no analysed section"):
        ref.check([])
    assert math.isclose(ref.diameter_tol_mm, 0.03)
