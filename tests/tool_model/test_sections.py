"""Sections of the parametric end mill: closed, CCW, simple, and the spec's angles on the polygon."""
import math

import numpy as np
import pytest

from scanner.tool_model import list_tools, load_tool, section_mm
from scanner.tool_model.profile import check_simple, signed_area
from scanner.tool_model.truth import tooth_values


def _heights(tool, n=5):
    z0, z1 = tool.fluted_zone_mm
    return np.linspace(z0 + 0.1, z1 - 0.1, n)


@pytest.mark.parametrize("name", list_tools())
def test_sections_closed_ccw_simple(name):
    tool = load_tool(name)
    r_max, z_min, z_max = tool.bounds_mm
    for z in [*_heights(tool), 0.5 * tool.fluted_zone_mm[0]]:
        poly = section_mm(tool, z)
        assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) >= 3
        assert signed_area(poly) > 0, "counter-clockwise"
        check_simple(poly, f"{name} at z={z}")
        assert np.hypot(*poly.T).max() <= r_max + 1e-9
    assert section_mm(tool, z_max + 0.5).shape == (0, 2)
    assert section_mm(tool, -0.5).shape == (0, 2)


def _corner_index(poly, point):
    k = int(np.argmin(np.linalg.norm(poly - point, axis=1)))
    assert np.linalg.norm(poly[k] - point) < 1e-9, "the edge is a vertex of the polygon"
    return k


def test_angles_on_polygon_equal_spec_values():
    """Rake/clearance/wedge measured from the polygon's own vertices at the edge."""
    tool = load_tool("paper_table1")
    k_twist = tool.twist_rad_per_mm
    for z in _heights(tool, 3):
        poly = section_mm(tool, z)
        rot = np.array([[math.cos(k_twist * z), -math.sin(k_twist * z)],
                        [math.sin(k_twist * z), math.cos(k_twist * z)]])
        for spec, tf in zip(tool.teeth, tool.frames):
            k = _corner_index(poly, rot @ tf.edge_xy_mm)
            e = poly[k]
            r_f = poly[(k + 1) % len(poly)] - e      # CCW: the rake face follows the edge
            c_f = poly[k - 1] - e                    # ... and the land precedes it
            v = tooth_values(e, r_f / np.linalg.norm(r_f), c_f / np.linalg.norm(c_f))
            assert v["rake_deg"] == pytest.approx(spec.rake_deg, abs=1e-9)
            assert v["clearance_deg"] == pytest.approx(spec.clearance_deg, abs=1e-9)
            assert v["wedge_deg"] == pytest.approx(90.0 - spec.rake_deg - spec.clearance_deg, abs=1e-9)
            assert v["edge_distance_mm"] == pytest.approx(tool.radius_mm + spec.edge_distance_dev_mm, abs=1e-12)
            assert np.linalg.norm(r_f) == pytest.approx(spec.rake_face_mm, abs=1e-9)
            assert np.linalg.norm(c_f) == pytest.approx(spec.land_mm, abs=1e-9)


def test_cylinder_section_is_the_circle():
    tool = load_tool("cylinder_10")
    poly = section_mm(tool, 30.0)
    r = np.hypot(*poly.T)
    assert np.allclose(r, 5.0, atol=1e-12)
    # chord error <= 2 um: the midpoint of every edge is within 2 um of the circle
    mid = 0.5 * (poly + np.roll(poly, -1, axis=0))
    assert 5.0 - np.hypot(*mid.T).min() <= 0.002


def test_runout_offset_shifts_the_section_and_tilt_moves_it_with_height():
    from dataclasses import replace

    from scanner.tool_model import Runout
    base = load_tool("endmill_4f_12")
    shifted = replace(base, runout=Runout(offset_mm=0.05, offset_angle_deg=90.0))
    a, b = section_mm(base, 45.0), section_mm(shifted, 45.0)
    assert np.allclose(b - a, [0.0, 0.05], atol=1e-12)
    tilted = replace(base, runout=Runout(offset_mm=0.02, tilt_deg=0.1, tilt_angle_deg=30.0))
    z = 50.0
    c = section_mm(tilted, z)
    own = tilted.to_own(np.column_stack([c, np.full(len(c), z)]))
    k = tilted.twist_rad_per_mm
    cs, sn = np.cos(k * own[:, 2]), np.sin(k * own[:, 2])
    untwisted = np.column_stack([cs * own[:, 0] + sn * own[:, 1], -sn * own[:, 0] + cs * own[:, 1]])
    assert np.allclose(untwisted, tilted.profile_own_mm(z), atol=1e-9)
    assert np.ptp(own[:, 2]) > 0.01, "a tilted section is oblique to the tool axis"


def test_parameter_ranges_are_supported():
    """2..6 flutes, 6..25 mm, rake -10..+15, clearance 5..50, helix 0..45 all make valid tools
    (the constructor checks closed, CCW, simple), and the truth returns the spec angles."""
    import itertools

    from scanner.tool_model import EndMill, ToothSpec, truth
    for flutes, dia, rake, clearance, helix in itertools.product(
            [2, 3, 4, 5, 6], [6.0, 12.0, 25.0], [-10.0, 0.0, 15.0], [5.0, 20.0, 50.0], [0.0, 45.0]):
        r = dia / 2
        teeth = tuple(ToothSpec(360.0 * i / flutes, rake, clearance, 0.06 * r, min(clearance + 12.0, 75.0),
                                0.25 * r, 0.2 * r) for i in range(flutes))
        tool = EndMill("sweep", r, flutes, helix, 0.6 * r, 5 * r, 2.5 * r, r, teeth)
        if rake == 0.0 and dia == 12.0:
            doc = truth(tool, [4.0 * r])
            for t in doc["teeth"]:
                assert t["rake_deg"] == pytest.approx(rake, abs=1e-6)
                assert t["clearance_deg"] == pytest.approx(clearance, abs=1e-6)
                assert t["helix_deg"] == pytest.approx(helix, abs=1e-6)


def test_tilt_leans_the_tip_towards_its_azimuth():
    from dataclasses import replace

    from scanner.tool_model import Runout
    tool = replace(load_tool("endmill_4f_12"),
                   runout=Runout(offset_mm=0.02, offset_angle_deg=0.0, tilt_deg=0.5, tilt_angle_deg=90.0))
    tip = tool.to_tool(np.array([[0.0, 0.0, tool.length_mm]]))[0]
    t = math.radians(0.5)
    assert tip == pytest.approx([0.02, tool.length_mm * math.sin(t), tool.length_mm * math.cos(t)], abs=1e-12)
    r_max, z_min, z_max = tool.bounds_mm
    poly = section_mm(tool, tool.fluted_zone_mm[1])
    assert np.hypot(*poly.T).max() <= r_max and z_max >= tip[2]
