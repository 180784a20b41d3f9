"""The signed distance: sign agrees with point-in-polygon, exact near the surface, safe to sphere-trace."""
import numpy as np
import pytest
from matplotlib.path import Path
from scipy.spatial import cKDTree

from scanner.tool_model import list_tools, load_tool, section_mm, signed_distance_mm


def _segment_distance(q, poly):
    a, b = poly, np.roll(poly, -1, axis=0)
    d = b - a
    t = np.clip(np.einsum("nmk,mk->nm", q[:, None, :] - a[None], d) / np.einsum("mk,mk->m", d, d), 0, 1)
    c = a[None] + t[..., None] * d[None]
    return np.linalg.norm(q[:, None, :] - c, axis=2).min(axis=1)


@pytest.mark.parametrize("name", list_tools())
def test_sign_agrees_with_point_in_polygon(name):
    tool = load_tool(name)
    rng = np.random.default_rng(1)
    r_max = tool.bounds_mm[0]
    z0, z1 = tool.fluted_zone_mm
    for z in np.linspace(z0 + 0.2, z1 - 0.2, 4):
        poly = section_mm(tool, z)
        q = rng.uniform(-r_max - 0.3, r_max + 0.3, (20000, 2))
        d = signed_distance_mm(tool, np.column_stack([q, np.full(len(q), z)]))
        inside = Path(poly).contains_points(q)
        # circles (cylinder) are exact in the SDF and inscribed polygons in the section: 2 um chord error
        clear = np.abs(d) > 0.0021
        assert clear.sum() > 15000
        assert np.array_equal(d[clear] < 0, inside[clear])


@pytest.mark.parametrize("name", ["endmill_4f_12", "paper_table1"])
def test_distance_exact_near_the_surface(name):
    tool = load_tool(name)
    rng = np.random.default_rng(2)
    z = float(np.mean(tool.fluted_zone_mm))
    poly = section_mm(tool, z)
    idx = rng.integers(0, len(poly), 3000)
    q = poly[idx] + rng.normal(0.0, 0.04, (3000, 2))
    d = signed_distance_mm(tool, np.column_stack([q, np.full(len(q), z)]))
    # exact (to the section polygon at the same height) within 0.1 mm of
    # the surface, a lower bound farther away
    exact = _segment_distance(q, poly)
    near = exact < 0.1
    assert near.sum() > 2500
    assert np.allclose(np.abs(d[near]), exact[near], atol=1e-9)
    assert np.all(np.abs(d[~near]) <= exact[~near] + 1e-12)
    assert np.all(np.abs(d[~near]) >= exact[~near] - 0.15)


@pytest.mark.parametrize("name, z_mm", [("endmill_6f_25", 60.0), ("paper_table1", 50.0),
                                       ("endmill_4f_12_worn", 52.0)])   # the last: a chip's end face
def test_lipschitz_bound_never_overshoots(name, z_mm):
    """d / lipschitz <= distance to densely sampled surface points (+ their spacing), near an edge."""
    tool = load_tool(name)
    rng = np.random.default_rng(3)
    j = next((w.tooth for w in tool.wear if w.kind == "chip"), 0)
    edge = tool.place_in_section(tool.frames[j].edge_xy_mm[None, :], z_mm)[0][0]
    step = 0.004
    pts = []
    for z in np.arange(z_mm - 0.6, z_mm + 0.6, step):
        poly = section_mm(tool, z)
        seg = np.roll(poly, -1, axis=0) - poly
        near = np.linalg.norm(poly - edge, axis=1) < 1.5
        n = np.where(near, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int), 0)
        f = np.concatenate([np.arange(k) / k for k in n if k])
        base = np.repeat(np.arange(len(poly)), n)
        xy = poly[base] + f[:, None] * seg[base]
        pts.append(np.column_stack([xy, np.full(len(xy), z)]))
    tree = cKDTree(np.vstack(pts))
    q = np.column_stack([edge + rng.uniform(-0.3, 0.3, (4000, 2)), rng.uniform(z_mm - 0.3, z_mm + 0.3, 4000)])
    d = signed_distance_mm(tool, q)
    out = d > 0
    assert out.sum() > 1000
    true_upper, _ = tree.query(q[out])
    spacing = step * np.sqrt(2)          # a surface point is within this of a sample
    assert np.all(d[out] / tool.lipschitz <= true_upper + spacing)
    # and the bound is useful: not far below the true distance
    assert np.median(d[out] / tool.lipschitz / true_upper) > 0.6


def test_vectorised_speed_is_reasonable():
    """Correctness of a big batch (the throughput itself is measured in bench/tool_model.py)."""
    tool = load_tool("endmill_4f_12")
    rng = np.random.default_rng(4)
    p = np.column_stack([rng.uniform(-7, 7, (200000, 2)), rng.uniform(30, 62, 200000)])
    d = signed_distance_mm(tool, p)
    assert d.shape == (200000,) and np.all(np.isfinite(d))
    # above the tip and outside the bounding cylinder: positive
    assert np.all(d[p[:, 2] > 60.0 + 1e-9] > 0)
    assert np.all(d[np.hypot(p[:, 0], p[:, 1]) > 6.0 + 1e-9] > 0)
