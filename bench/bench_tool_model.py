"""Benchmark of the tool model: signed-distance accuracy and throughput, truth timings.

    .venv/bin/python bench/bench_tool_model.py [--points N] [--tools a,b,...]

Per tool: build time of the distance fields, throughput of ``signed_distance_mm``
on points spread over the bounding cylinder and on points within ~0.1 mm of the
surface (the ray caster's load near hits), the largest error of the distance
against the exact distance to the section polygon (brute force over all
segments) and sign disagreements with matplotlib's point-in-polygon; then the
time of ``truth`` and ``truth_stock_removal`` for 5 sections, and the paper's
Table 1 against the truth of ``paper_table1``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from matplotlib.path import Path

from scanner.tool_model import list_tools, load_tool, section_mm, signed_distance_mm, truth, truth_stock_removal

TABLE1 = {0: (9.65, -5.1, 45.7, 49.4), 1: (9.15, -7.6, 46.1, 51.5)}


def _exact_distance(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, d = poly, np.roll(poly, -1, axis=0) - poly
    out = np.empty(len(q))
    for s in range(0, len(q), 500):
        qq = q[s:s + 500, None, :]
        t = np.clip(np.einsum("nmk,mk->nm", qq - a, d) / np.einsum("mk,mk->m", d, d), 0, 1)
        out[s:s + 500] = np.linalg.norm(qq - (a + t[..., None] * d), axis=2).min(axis=1)
    return out


def bench_tool(name: str, n_points: int, rng: np.random.Generator) -> None:
    t0 = time.perf_counter()
    tool = load_tool(name)
    z0, z1 = tool.fluted_zone_mm
    zc = 0.5 * (z0 + z1)
    signed_distance_mm(tool, np.array([[0.0, 0.0, zc]]))   # builds the fields of the pieces it meets
    for p in tool._pieces:
        _ = p.profile.field
    t_build = time.perf_counter() - t0

    r_max, zmin, zmax = tool.bounds_mm
    u = rng.uniform(0, 1, (n_points, 3))
    rr = (r_max + 1.0) * np.sqrt(u[:, 0])
    spread = np.column_stack([rr * np.cos(2 * np.pi * u[:, 1]), rr * np.sin(2 * np.pi * u[:, 1]),
                              zmin - 1.0 + (zmax - zmin + 2.0) * u[:, 2]])
    t0 = time.perf_counter()
    signed_distance_mm(tool, spread)
    rate_spread = n_points / (time.perf_counter() - t0)

    poly = section_mm(tool, zc)
    idx = rng.integers(0, len(poly), n_points)
    near = np.column_stack([poly[idx] + rng.normal(0.0, 0.05, (n_points, 2)), np.full(n_points, zc)])
    t0 = time.perf_counter()
    d = signed_distance_mm(tool, near)
    rate_near = n_points / (time.perf_counter() - t0)

    k = min(20000, n_points)
    exact = _exact_distance(near[:k, :2], poly)
    close = exact < 0.1
    err = np.abs(np.abs(d[:k][close]) - exact[close]).max()
    inside = Path(poly).contains_points(near[:k, :2])
    clear = np.abs(d[:k]) > 0.0021     # circles: analytic in the SDF, inscribed polygons in the section
    flips = int(np.sum((d[:k][clear] < 0) != inside[clear]))

    zs = np.linspace(z0 + 0.1 * (z1 - z0), z1 - 0.1 * (z1 - z0), 5)
    t0 = time.perf_counter()
    doc = truth(tool, zs)
    t_truth = time.perf_counter() - t0
    t0 = time.perf_counter()
    truth_stock_removal(tool, zs)
    t_stock = time.perf_counter() - t0
    print(f"{name:26s} flutes={tool.flutes} D={2 * tool.radius_mm:5.1f} L={tool.lipschitz:.3f} "
          f"vertices={len(poly):4d} build={t_build:5.2f}s  sdf spread={rate_spread / 1e6:5.2f} Mpt/s "
          f"near={rate_near / 1e6:5.2f} Mpt/s  max|err|(<0.1mm)={err:.1e} mm  sign flips={flips}/{clear.sum()}  "
          f"truth={t_truth:.2f}s stock={t_stock:.2f}s  diameter={doc['tool']['diameter_mm']}")


def bench_table1() -> None:
    tool = load_tool("paper_table1")
    z0, z1 = tool.fluted_zone_mm
    doc = truth(tool, np.linspace(z0 + 2, z1 - 2, 5))
    print(f"paper Table 1 vs truth: diameter 19.29 vs {doc['tool']['diameter_mm']:.3f} mm, "
          f"helix 20.1 vs {doc['tool']['helix_deg']:.3f} deg")
    for t in doc["teeth"]:
        dist, rake, clear, wedge = TABLE1[t["index"]]
        print(f"  edge {t['index'] + 1}: distance {dist} vs {t['edge_distance_mm']:.3f} mm, rake {rake} vs "
              f"{t['rake_deg']:.3f}, clearance {clear} vs {t['clearance_deg']:.3f}, wedge {wedge} vs "
              f"{t['wedge_deg']:.3f} deg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--tools", default=",".join(list_tools()))
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for name in args.tools.split(","):
        bench_tool(name, args.points, rng)
    bench_table1()


if __name__ == "__main__":
    main()
