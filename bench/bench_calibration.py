"""Benchmark: calibrations recovered from twin captures against the rigs' truth, and what they measure.

    .venv/bin/python bench/bench_calibration.py [--cache DIR] [--only LABEL ...] [--no-suite] [--budget]

Per case (rig x target): a ``regrind-calib/1`` capture rendered by the twin
(``scanner.twin.calib_render``; 12 free views, the target clamped with a
0.3 deg tilt, 0.2 deg skew and 40 um offset, 13 axis readings -45..45 deg,
cached in ``--cache``, default ``$SCANHEAD_BENCH_DIR/calibration`` or
``/tmp/scanhead_calib_bench``), calibrated by ``scanhead calibrate``, judged
through the pixels (:mod:`scanner.calibrate.compare`: true points imaged by
the true cameras, measured with the recovered calibration). Then the suite:
a twin scan of a tool on the same rig (from the geometry bench's cache when
it is there, else rendered), analysed twice, with the true calibration (in
the contract's frame) and with the recovered one; the largest difference per
value. Targets (issue 22): reprojection <= 0.1 px; sheet <= 2 um; axis
0.005 deg, 2 um; plane 0.01 deg, 2 um; suite within 2 um and 0.05 deg;
a calibration in under a minute. ``--budget``: the error budget instead, the
first case's scan analysed with the true calibration and with one quantity
of it off at a time (focal length, principal point, k1, axis tilt and
offset, plane tilt and offset), the largest change per value.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHESS = {"type": "chessboard", "inner_corners": [11, 8], "square_mm": 2.0}
CHARUCO = {"type": "charuco", "squares": [12, 9], "square_mm": 2.0, "marker_mm": 1.4, "dictionary": "DICT_4X4_100"}
# (label, rig, target, tool of the suite, the geometry bench's scan of it)
CASES = [
    ("tilted-chess", "head_1280_tilted", CHESS, "endmill_3f_8_h35", "endmill_3f_8_h35__head_1280_tilted__2deg__seed1"),
    ("tilted-charuco", "head_1280_tilted", CHARUCO, "endmill_3f_8_h35",
     "endmill_3f_8_h35__head_1280_tilted__2deg__seed1"),
    ("head1280-charuco", "head_1280", CHARUCO, "endmill_4f_12", "endmill_4f_12__head_1280__2deg__seed1"),
    ("head1280-chess", "head_1280", CHESS, "endmill_4f_12", "endmill_4f_12__head_1280__2deg__seed1"),
]
Z_FIELD_MM = (32.0, 62.0)       # along the axis: where the target and the tools' fluted zones are
ACROSS_MM = (-2.0, 10.0)       # across the axis in the sheet: the radii the tools reach


def _capture(cache: Path, label: str, rig_name: str, target_doc: dict) -> Path:
    from scanner.calibrate.target import target_from_doc
    from scanner.twin.calib_render import render_capture
    from scanner.twin.rig import load_rig

    out = cache / label
    if (out / "capture.json").exists():
        return out

    def fail(key, problem):
        raise ValueError(f"{key}: {problem}")

    t0 = time.perf_counter()
    render_capture(load_rig(rig_name), target_from_doc(target_doc, fail), target_doc, out, n_free=12,
                   thetas_deg=np.arange(-45.0, 45.1, 7.5), ss=2, seed=11)
    print(f"{label}: capture rendered in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return out


def _scanhead(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scanner.cli", *args], cwd=ROOT, capture_output=True, text=True)


def _scan(cache: Path, tool_name: str, rig_name: str, bench_name: str) -> Path:
    shared = Path(os.environ.get("SCANHEAD_BENCH_DIR", "/tmp/scanhead_bench")) / bench_name
    if (shared / "scan.json").exists():
        return shared
    from scanner.tool_model import load_tool
    from scanner.twin.rig import load_rig
    from scanner.twin.scan import render_scan

    out = cache / bench_name
    if not (out / "scan.json").exists():
        render_scan(load_tool(tool_name), load_rig(rig_name), out, step_deg=2.0, seed=1)
    return out


def _flat(doc: dict) -> dict[str, float]:
    """Every measured value of a result by a name: tool.x, teeth[i].x, sections[k].teeth[i].x."""
    out = {}
    for k, v in doc["tool"].items():
        if isinstance(v, (int, float)) and not k.endswith("_u"):
            out[f"tool.{k}"] = float(v)
    for k, sec in enumerate(doc["sections"]):
        for key in ("diameter_mm", "runout_mm"):
            if sec.get(key) is not None:
                out[f"sections[{k}].{key}"] = float(sec[key])
        for t in sec["teeth"]:
            for key, v in t.items():
                if isinstance(v, (int, float)) and key != "index" and not key.endswith("_u") and key != "quality":
                    out[f"sections[{k}].teeth[{t['index']}].{key}"] = float(v)
    return out


def _suite(cache: Path, label: str, scan: Path, capture: Path, cal: Path) -> dict:
    truth = json.loads((capture / "truth.json").read_text())
    true_cal = cache / f"{label}.true.json"
    true_cal.write_text(json.dumps({"format": "regrind-calibration/1", **truth["calibration"], "residuals": {}}))
    # the truth's heights, so that both analyses cut the same sections
    sections = ",".join(str(s["z_mm"]) for s in json.loads((scan / "truth.json").read_text())["sections"])
    docs = {}
    for name, c in (("true", true_cal), ("recovered", cal)):
        out = cache / f"{label}.{name}.result.json"
        if name == "recovered" or not out.exists():  # the recovered calibration is new every run
            run = _scanhead("analyze", str(scan), "--sections", sections, "--calibration", str(c), "--out", str(out))
            if run.returncode != 0:
                return {"error": f"{name}: {run.stderr.strip()}"}
        docs[name] = _flat(json.loads(out.read_text()))
    a, b = docs["true"], docs["recovered"]
    worst_mm, worst_deg = 0.0, 0.0
    for k in set(a) & set(b):
        d = abs(a[k] - b[k])
        if k.endswith("_mm"):
            worst_mm = max(worst_mm, d)
        elif k.endswith("_deg"):
            worst_deg = max(worst_deg, d)
    return {"values": len(set(a) & set(b)), "worst_um": 1000 * worst_mm, "worst_deg": worst_deg}


def _budget(cache: Path, rig_name: str, tool: str, bench_name: str) -> list[dict]:
    """Error budget: the suite's scan analysed with the true calibration and with one quantity of it off."""
    import dataclasses

    from scanner.calibrate.compare import compare_calibrations
    from scanner.calibrate.frame import contract_frame
    from scanner.calibrate.model import rotation
    from scanner.calibration import HeadCalibration, LaserPlane
    from scanner.twin.rig import load_rig

    true, _ = contract_frame(load_rig(rig_name).calibration)
    scan = _scan(cache, tool, rig_name, bench_name)

    def moved(R, t):  # the machine frame moved (X' = R X + t): what a wrong axis does
        return HeadCalibration({n: dataclasses.replace(c, R=c.R @ R.T, t=c.t - c.R @ R.T @ t)
                                for n, c in true.cameras.items()}, true.laser)

    def cams(f):
        return HeadCalibration({n: f(c) for n, c in true.cameras.items()}, true.laser)

    cases = {
        # (0.1 % of focal length already makes the two cameras contradict each other: the trust gate refuses)
        "focal length +0.01 %": cams(lambda c: dataclasses.replace(c, K=np.diag([1.0001, 1.0001, 1.0]) @ c.K)),
        "principal point +0.2 px (u)": cams(
            lambda c: dataclasses.replace(c, K=c.K + [[0, 0, 0.2], [0, 0, 0], [0, 0, 0]])),
        "k1 +0.001": cams(lambda c: dataclasses.replace(c, dist=c.dist + [0.001, 0, 0, 0, 0])),
        "axis tilt 0.01 deg (about x)": moved(rotation(np.radians([0.01, 0.0, 0.0])), np.zeros(3)),
        "axis offset 10 um (along y)": moved(np.eye(3), np.array([0.0, 0.01, 0.0])),
        "plane tilt 0.01 deg (about z)": HeadCalibration(true.cameras, LaserPlane(
            rotation(np.radians([0.0, 0.0, 0.01])) @ true.laser.normal, true.laser.d_mm)),
        "plane offset 10 um": HeadCalibration(true.cameras, LaserPlane(true.laser.normal, true.laser.d_mm + 0.01)),
    }
    sections = ",".join(str(s["z_mm"]) for s in json.loads((scan / "truth.json").read_text())["sections"])

    def analysed(name: str, calib: HeadCalibration) -> dict:
        cal = cache / f"budget.{rig_name}.{name}.cal.json"
        out = cache / f"budget.{rig_name}.{name}.result.json"
        cal.write_text(json.dumps({"format": "regrind-calibration/1", **calib.to_dict(), "residuals": {}}))
        if not out.exists():
            run = _scanhead("analyze", str(scan), "--sections", sections, "--calibration", str(cal), "--out", str(out))
            if run.returncode != 0:
                raise RuntimeError(run.stderr.strip())
        return json.loads(out.read_text())

    base = analysed("true", true)
    rows = []
    for k, (label, calib) in enumerate(cases.items()):
        row = {"error": label, "sheet_um": compare_calibrations(calib, true, Z_FIELD_MM, ACROSS_MM)["sheet_um"]}
        try:
            doc = analysed(f"case{k}", calib)
        except RuntimeError as exc:
            rows.append({**row, "refused": str(exc)})
            print(json.dumps(rows[-1]), flush=True)
            continue
        for key in ("diameter_mm", "edge_distance_mm", "rake_deg", "clearance_deg", "wedge_deg", "helix_deg"):
            worst = 0.0
            for sa, sb in zip(base["sections"], doc["sections"]):
                if key == "diameter_mm":
                    if sa.get(key) is not None and sb.get(key) is not None:
                        worst = max(worst, abs(sa[key] - sb[key]))
                    continue
                for ta, tb in zip(sa["teeth"], sb["teeth"]):
                    if ta.get(key) is not None and tb.get(key) is not None:
                        worst = max(worst, abs(ta[key] - tb[key]))
            if key == "helix_deg":
                worst = max([abs(a.get(key, 0) - b.get(key, 0)) for a, b in zip(base["teeth"], doc["teeth"])
                             if a.get(key) is not None and b.get(key) is not None], default=0.0)
            row[key] = worst
        rows.append(row)
        print(json.dumps(row), flush=True)
    print()
    print("| error | sheet um | diameter um | edge distance um | rake deg | clearance deg | wedge deg | helix deg |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        if "refused" in r:
            print(f"| {r['error']} | {r['sheet_um']:.1f} | refused: {r['refused']} |")
            continue
        print(f"| {r['error']} | {r['sheet_um']:.1f} | {1000 * r['diameter_mm']:.1f} | "
              f"{1000 * r['edge_distance_mm']:.1f} | {r['rake_deg']:.3f} | {r['clearance_deg']:.3f} | "
              f"{r['wedge_deg']:.3f} | {r['helix_deg']:.3f} |")
    return rows


def main() -> int:
    from scanner.calibrate.compare import compare_calibrations
    from scanner.calibration import HeadCalibration, load_calibration

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, default=Path(os.environ.get("SCANHEAD_BENCH_DIR", "/tmp")) /
                    ("calibration" if "SCANHEAD_BENCH_DIR" in os.environ else "scanhead_calib_bench"))
    ap.add_argument("--only", nargs="*", help="case labels to run")
    ap.add_argument("--no-suite", action="store_true", help="skip the analyses with both calibrations")
    ap.add_argument("--budget", action="store_true",
                    help="instead: the error budget (the first case's scan analysed with single errors)")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    if args.budget:
        label, rig, target, tool, bench_scan = CASES[0]
        _budget(args.cache, rig, tool, bench_scan)
        return 0
    rows = []
    for label, rig, target, tool, bench_scan in CASES:
        if args.only and label not in args.only:
            continue
        capture = _capture(args.cache, label, rig, target)
        cal = args.cache / f"{label}.cal.json"
        t0 = time.perf_counter()
        run = _scanhead("calibrate", str(capture), "--out", str(cal))
        seconds = time.perf_counter() - t0
        if run.returncode != 0:
            rows.append({"case": label, "error": run.stderr.strip()})
            continue
        doc = json.loads(cal.read_text())
        t = json.loads((capture / "truth.json").read_text())["calibration"]
        true = HeadCalibration.from_dict(t["laser"], t["cameras"])
        row = {"case": label, "calibrate_s": round(seconds, 1),
               **{f"{c}_px": doc["residuals"][c]["reprojection_px"] for c in doc["cameras"]},
               "plane_rms_um": 1000 * doc["residuals"]["laser_plane_mm"],
               **compare_calibrations(load_calibration(cal), true, Z_FIELD_MM, ACROSS_MM)}
        if not args.no_suite:
            row["suite"] = _suite(args.cache, label, _scan(args.cache, tool, rig, bench_scan), capture, cal)
        rows.append(row)
        print(json.dumps(row), flush=True)
    print()
    print("| case | calibrate s | reproj px (cam0/cam1) | sheet um | axis um | axis deg | plane um | plane deg | "
          "suite um | suite deg |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        if "error" in r:
            print(f"| {r['case']} | refused: {r['error']} |")
            continue
        s = r.get("suite", {})
        print(f"| {r['case']} | {r['calibrate_s']} | {r['cam0_px']:.3f}/{r['cam1_px']:.3f} | {r['sheet_um']:.1f} | "
              f"{r['axis_um']:.1f} | {r['axis_deg']:.4f} | {r['plane_um']:.1f} | {r['plane_deg']:.4f} | "
              f"{s.get('worst_um', float('nan')):.1f} | {s.get('worst_deg', float('nan')):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
