"""Benchmark: stock removal and wear against the tool model's exact truth.

A 4-flute 12 mm end mill (``endmill_4f_12``) worn differently on every tooth
(two straight chamfers of different sizes, a rounded edge, a chip over a
short z range), compared with its unworn twin as the reference (an earlier
``regrind-result/1`` of the sharp tool). Cases:

- ``exact``: the tool model's exact sections, edges and faces (the algorithm alone);
- ``sampled``: the sections as a laser sheet samples them (one point per axis
  step, offset sheet), with Gaussian noise: what a measured section gives --
  dense (a profile gathered along the helix) and raw (one height alone);
- the tool model's worn presets, exact and dense.

- ``--rendered DIR``: the full chain on twin scans (frames -> vision -> geometry ->
  wear) of the sharp tool and the worn presets: the false wear a sharp tool shows and
  the depth and area errors of worn ones, with the optics' blur at the edges. Scans are
  cached in DIR (rendered there when missing: 3-5 minutes each on ``head_1280`` at
  2 degrees on this machine); each analysis takes about 15 s.

- ``--sharp-suite DIR``: the false wear of the whole chain on ``bench_geometry.py``'s sharp
  twin scans (2-6 flutes, 6-25 mm, both heads), against their own earlier result.

Prints, per case, strategy and tooth, the error of every depth (um) and area
(%) against ``truth_stock_removal``; target depths 5 um, areas 5 %; floor 20 um.

    .venv/bin/python bench/bench_wear.py [--step-deg 0.02] [--raw-step-deg 0.25] [--noise-um 2]
        [--rendered DIR [--rig head_1280] [--scan-step-deg 2] [--corner-response FILE]] [--sharp-suite DIR]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from scanner.tool_model import Wear, load_tool, result_index, truth, truth_stock_removal
from scanner.wear import WearParams, WornSection, load_reference, stock_removal, wear_per_tooth
from scanner.wear.model_inputs import model_sections

Z_MM = [38.0, 42.0, 46.5, 50.0, 54.0]
TARGET_UM, FLOOR_UM, TARGET_PCT = 5.0, 20.0, 5.0
WEAR = (Wear("chamfer", 0, (36.0, 58.0), a_mm=0.10, b_mm=0.15),
        Wear("chamfer", 1, (36.0, 58.0), a_mm=0.04, b_mm=0.12),
        Wear("round", 2, (36.0, 58.0), radius_mm=0.03),
        Wear("chip", 3, (45.0, 48.0), depth_mm=0.08))


def worn_tool():
    sharp = load_tool("endmill_4f_12")
    return sharp, dataclasses.replace(sharp, wear=WEAR)


def sheet_sample(poly: np.ndarray, step_deg: float, sheet_y_mm: float, chunk: int = 512) -> np.ndarray:
    """The section as the laser samples it: at each axis angle the first point the sheet
    ``y = sheet_y_mm`` (shining towards -x, machine frame) lights, back in the tool frame."""
    a, b = poly, np.roll(poly, -1, axis=0)
    out = []
    thetas = np.radians(np.arange(0.0, 360.0, step_deg))
    for k in range(0, len(thetas), chunk):
        th = thetas[k:k + chunk, None]
        c, s = np.cos(th), np.sin(th)
        # tool -> machine is Rz(-theta): x' = c x + s y, y' = -s x + c y
        ya, yb = -s * a[:, 0] + c * a[:, 1], -s * b[:, 0] + c * b[:, 1]
        xa, xb = c * a[:, 0] + s * a[:, 1], c * b[:, 0] + s * b[:, 1]
        cross = (ya - sheet_y_mm) * (yb - sheet_y_mm) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            x = np.where(cross, xa + (sheet_y_mm - ya) / (yb - ya) * (xb - xa), -np.inf)
        first = x.max(axis=1)
        hit = np.isfinite(first)
        cc, ss, xx = c[hit, 0], s[hit, 0], first[hit]
        out.append(np.stack([cc * xx - ss * sheet_y_mm, ss * xx + cc * sheet_y_mm], axis=1))  # machine -> tool
    return np.concatenate(out)


def model_fits(tool, z_list, step_deg=None, noise_mm=0.0, sheet_y_mm=-1.5, seed=0) -> list[WornSection]:
    """The model's exact sections, or as the sheet samples them plus Gaussian noise."""
    rng = np.random.default_rng(seed)

    def sampled(poly):
        pts = sheet_sample(poly, step_deg, sheet_y_mm)
        return pts + rng.normal(0.0, noise_mm, pts.shape)

    return model_sections(tool, z_list, sampled if step_deg else None)


def compare(name: str, block: dict, true: dict, kinds: dict[int, str], seconds: float,
            n_sections: int = len(Z_MM)) -> None:
    """Print one case's table: every depth's and area's error against the truth."""
    print(f"\n== {name}: {seconds:.2f} s for {len(kinds)} teeth x {n_sections} sections ==")
    print(f"{'strategy':14s} {'tooth':>5s} {'wear':8s} {'rake um':>9s} {'err':>7s} {'clear um':>9s} {'err':>7s} "
          f"{'area mm2':>9s} {'err %':>7s}  (+- the depth's 1-sigma, where the result gives one)")
    errs = []
    for strat, entry in block["strategies"].items():
        for got, exp in zip(entry["teeth"], true["strategies"][strat]["teeth"]):
            i = got["index"]
            if got["rake_depth_mm"] is None:
                print(f"{strat:14s} {i:5d} {kinds[i]:8s}  null: {got.get('reason', '')}")
                errs.append(math.inf)
                continue
            er = 1e3 * (got["rake_depth_mm"] - exp["rake_depth_mm"])
            ec = 1e3 * (got["clearance_depth_mm"] - exp["clearance_depth_mm"])
            ea = 100 * (got["area_mm2"] - exp["area_mm2"]) / exp["area_mm2"] if exp["area_mm2"] > 1e-9 else 0.0
            errs += [abs(er), abs(ec)]
            se = [got.get(f"{f}_depth_se_mm") for f in ("rake", "clearance")]
            se = "  " + "  ".join(f"{f} +-{1e3 * v:.1f}" for f, v in zip(("rake", "clear"), se) if v) if any(se) else ""
            print(f"{strat:14s} {i:5d} {kinds[i]:8s} {1e3 * got['rake_depth_mm']:9.1f} {er:+7.1f} "
                  f"{1e3 * got['clearance_depth_mm']:9.1f} {ec:+7.1f} {got['area_mm2']:9.4f} {ea:+7.1f}{se}")
        d_new = entry["new_diameter_mm"]
        d_true = true["strategies"][strat]["new_diameter_mm"]
        if d_new is not None and d_true is not None:
            print(f"{strat:14s} new diameter {d_new:.4f} mm (truth {d_true:.4f}, {1e3 * (d_new - d_true):+.1f} um), "
                  f"equalised {entry['equalised_diameter_mm']:.4f} "
                  f"(truth {true['strategies'][strat]['equalised_diameter_mm']:.4f})")
    finite = [e for e in errs if math.isfinite(e)]
    worst = max(errs) if errs else math.nan
    print(f"-> depths: max |err| {worst:.1f} um, median {np.median(finite) if finite else math.nan:.1f} um; "
          f"within target {TARGET_UM:g} um: {sum(e <= TARGET_UM for e in errs)}/{len(errs)}, "
          f"within floor {FLOOR_UM:g} um: {sum(e <= FLOOR_UM for e in errs)}/{len(errs)}")


def print_wear(wear: dict, tool, order: list[int]) -> None:
    from scanner.tool_model.profile import wear_extent_mm

    print(f"{'tooth':>5s} {'wear':8s} {'rake ext um':>12s} {'(true)':>7s} {'flank ext um':>13s} {'(true)':>7s} "
          f"{'recession um':>13s} {'chipped z':>12s}")
    for t in wear["teeth"]:
        j = order.index(t["index"])
        w = next((w for w in tool.wear if w.tooth == j), None)
        along_r, along_c = wear_extent_mm(tool.frames[j], w)
        print(f"{t['index']:5d} {w.kind if w else 'sharp':8s} {1e3 * t['rake_wear_mm']:12.1f} {1e3 * along_r:7.1f} "
              f"{1e3 * t['flank_wear_mm']:13.1f} {1e3 * along_c:7.1f} {1e3 * t['edge_recession_mm']:13.1f} "
              f"{str(t['chipped_zones_mm']) if t['chipped_zones_mm'] else '-':>12s}"
              + (f"  (chip at z {w.z_mm[0]:g}..{w.z_mm[1]:g})" if w and w.kind == "chip" else ""))


PRESETS = ("endmill_4f_12_worn", "paper_table1_worn")


def run_preset(name: str, noise_mm: float) -> None:
    """A worn tool preset of the tool model (wear on part of the flute only), exact and dense."""
    tool = load_tool(name)
    z0, z1 = tool.fluted_zone_mm
    z_list = [float(z) for z in np.linspace(z0 + 1.0, z1 - 1.0, 6)]
    order = result_index(tool, z_list[0])
    kinds = {i: "sharp" for i in range(tool.flutes)}
    for w in tool.wear:
        kinds[order[w.tooth]] = "+".join(k for k in (kinds[order[w.tooth]], w.kind) if k != "sharp")
    true = truth_stock_removal(tool, z_list)
    for label, fits, params in (
            ("exact", model_fits(tool, z_list), WearParams(tol_mm=1e-4)),
            ("dense 0.02 deg", model_fits(tool, z_list, step_deg=0.02, noise_mm=noise_mm), WearParams(noise_mm=noise_mm))):
        t0 = time.perf_counter()
        block = stock_removal(fits, None, params)
        compare(f"{name} ({label}) at z = {', '.join(f'{z:.1f}' for z in z_list)}", block, true, kinds,
                time.perf_counter() - t0, len(z_list))


# (tool preset, sections): one height where every tooth is still sharp (the optics' own blur
# is measured there), the others across the wear
RENDERED = (("endmill_4f_12", [40.0, 46.0, 52.0]),
            ("endmill_4f_12_chamfered", [40.0, 50.0, 54.0]),
            ("endmill_4f_12_worn", [38.0, 53.0, 56.0]),
            ("paper_table1_worn", [45.0, 62.0, 66.0]))


def run_rendered(folder: Path, rig: str, step_deg: float, params: WearParams = WearParams()) -> None:
    """The full chain on twin scans: what the sharp tool reads as wear, the worn presets' errors
    (``params``: the wear analysis's, e.g. with a corner response)."""
    from scanner.geometry import analyse_geometry
    from scanner.scan_format import open_scan
    from scanner.twin import load_rig
    from scanner.twin.scan import render_scan
    from scanner.vision import build_cloud

    for name, z_list in RENDERED:
        tool = load_tool(name)
        scan_dir = folder / f"{name}_{rig}_{step_deg:g}deg"
        if not (scan_dir / "scan.json").exists():
            t0 = time.perf_counter()
            render_scan(tool, load_rig(rig), scan_dir, step_deg=step_deg, seed=0)
            print(f"(rendered {scan_dir} in {time.perf_counter() - t0:.0f} s)")
        t0 = time.perf_counter()
        _, fits = analyse_geometry(build_cloud(open_scan(scan_dir), None), z_list)
        t1 = time.perf_counter()
        block = stock_removal(fits, None, params)
        t2 = time.perf_counter()
        order = result_index(tool, z_list[0])
        kinds = {i: "sharp" for i in range(tool.flutes)}
        for w in tool.wear:
            kinds[order[w.tooth]] = "+".join(k for k in (kinds[order[w.tooth]], w.kind) if k != "sharp")
        true = truth_stock_removal(tool, z_list) or _zero_removal(tool.flutes)
        res = block["resolution"]
        compare(f"rendered {name} on {rig} at {step_deg:g} deg, z = {', '.join(f'{z:g}' for z in z_list)} "
                f"(vision + geometry {t1 - t0:.1f} s not counted); edge blur {1e3 * res['edge_blur_mm']:.1f} um, "
                f"smallest chamfer told from sharp {1e3 * res['smallest_chamfer_mm']:.1f} um",
                block, true, kinds, t2 - t1, len(z_list))


def run_sharp_suite(folder: Path) -> None:
    """False wear on sharp tools: ``scanhead analyze`` with the stock removal against an
    earlier result of the tool (its twin's truth) on every scan ``bench_geometry.py`` cached
    in ``folder``; every depth should be 0."""
    from scanner.analysis import analyse_scan

    print(f"\n== sharp tools of {folder} against their own earlier result: largest depth per strategy (um) ==")
    for scan in sorted(p for p in folder.iterdir() if (p / "truth.json").exists() and "worn" not in p.name):
        truth_doc = json.loads((scan / "truth.json").read_text())
        t0 = time.perf_counter()
        block = analyse_scan(scan, [s["z_mm"] for s in truth_doc["sections"]], reference=scan / "truth.json")[
            "stock_removal"]
        cells = []
        for name, entry in block["strategies"].items():
            depths = [max(t["rake_depth_mm"], t["clearance_depth_mm"]) for t in entry["teeth"]
                      if t["rake_depth_mm"] is not None]
            nulls = len(entry["teeth"]) - len(depths)
            cells.append(f"{name} {1e3 * max(depths, default=0.0):7.1f}" + (f" ({nulls} null)" if nulls else ""))
        print(f"{scan.name:48s} " + "  ".join(cells) + f"  blur {1e3 * block['resolution']['edge_blur_mm']:.1f} um"
              f"  {time.perf_counter() - t0:.0f} s", flush=True)


def _zero_removal(flutes: int) -> dict:
    """The truth of a sharp tool: nothing to take off."""
    teeth = [{"index": i, "rake_depth_mm": 0.0, "clearance_depth_mm": 0.0, "area_mm2": 0.0} for i in range(flutes)]
    return {"strategies": {s: {"teeth": teeth, "new_diameter_mm": None, "equalised_diameter_mm": None}
                           for s in ("keep_length", "keep_diameter", "min_removal")}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step-deg", type=float, default=0.02,
                    help="effective step of the sampled case (a 0.5 deg scan carried along the helix over "
                         "+-12 lines gives ~0.02 deg)")
    ap.add_argument("--raw-step-deg", type=float, default=0.25,
                    help="step of the raw case: one height's section alone")
    ap.add_argument("--noise-um", type=float, default=2.0, help="profile noise of the sampled case")
    ap.add_argument("--rendered", type=Path, help="also run the full chain on twin scans cached in this folder")
    ap.add_argument("--rig", default="head_1280", help="rig of the rendered scans")
    ap.add_argument("--sharp-suite", type=Path, metavar="DIR",
                    help="also the false wear on bench_geometry.py's sharp twin scans cached in DIR")
    ap.add_argument("--scan-step-deg", type=float, default=2.0, help="axis step of the rendered scans")
    ap.add_argument("--corner-response", type=Path, metavar="RESPONSE.toml",
                    help="the rendered cases' corner response (scanhead calibrate-corners; its step must be the scans')")
    args = ap.parse_args(argv)

    sharp, tool = worn_tool()
    order = result_index(tool, Z_MM[0])
    kinds = {order[w.tooth]: w.kind for w in tool.wear}
    kinds.update({i: kinds.get(i, "sharp") for i in range(tool.flutes)})
    true = truth_stock_removal(tool, Z_MM)
    with tempfile.TemporaryDirectory() as tmp:
        ref_path = Path(tmp) / "unworn.json"
        ref_path.write_text(json.dumps(truth(sharp, Z_MM)))
        reference = load_reference(ref_path)

    fine = WearParams(tol_mm=1e-4)  # exact polygons: only the arcs' 2 um chords to absorb
    t0 = time.perf_counter()
    fits = model_fits(tool, Z_MM)
    block = stock_removal(fits, reference, fine)
    compare("exact sections (tol 0.1 um)", block, true, kinds, time.perf_counter() - t0)
    print_wear(wear_per_tooth(fits, reference, fine), tool, order)

    tol = WearParams(noise_mm=args.noise_um * 1e-3)
    for step, what in ((args.step_deg, "dense profile"), (args.raw_step_deg, "raw one-height section")):
        t0 = time.perf_counter()
        fits = model_fits(tool, Z_MM, step_deg=step, noise_mm=args.noise_um * 1e-3)
        t1 = time.perf_counter()
        block = stock_removal(fits, reference, tol)
        compare(f"sheet-sampled {what}: {step:g} deg, noise {args.noise_um:g} um "
                f"(sampling {t1 - t0:.1f} s not counted)", block, true, kinds, time.perf_counter() - t1)
        print_wear(wear_per_tooth(fits, reference, tol), tool, order)

    for name in PRESETS:
        run_preset(name, args.noise_um * 1e-3)
    if args.rendered is not None:
        params = WearParams()
        if args.corner_response is not None:
            from scanner.wear.corner_response import load_corner_response
            response = load_corner_response(args.corner_response)
            why = response.not_for_scan(step_deg=args.scan_step_deg)
            if why:
                raise SystemExit(f"bench_wear: {args.corner_response}: {why}")
            params = WearParams(corner_response=response)
        run_rendered(args.rendered, args.rig, args.scan_step_deg, params)
    if args.sharp_suite is not None:
        run_sharp_suite(args.sharp_suite)
    return 0


if __name__ == "__main__":
    sys.exit(main())
