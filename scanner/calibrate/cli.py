"""``scanhead calibrate`` (a capture in, a head calibration out) and ``scanhead capture-calibration``.

    scanhead calibrate CAPTURE --out CAL.json
    scanhead capture-calibration --station FILE --out CAPTURE [--intrinsics-from CAL.json]

``calibrate`` prints the residuals and exits 0; a capture it cannot
calibrate from exits 2 with one line on standard error and writes nothing
(``../shared/spec/formats.md``, Command line).
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

__all__ = ["add_commands"]

#: The sim station's target when none is given: a 11 x 8 inner-corner chessboard of 2 mm squares.
SIM_TARGET = {"type": "chessboard", "inner_corners": [11, 8], "square_mm": 2.0}


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="calibrate the head from a regrind-calib/1 capture: cameras, rotary axis, laser plane",
        description="Read a regrind-calib/1 capture (a target on the rotary axis and held free), fit every "
                    "camera's intrinsics, distortion and pose and the laser plane in the machine frame, write "
                    "a regrind-calibration/1 file and print its residuals (docs/calibration.md).")
    p.add_argument("capture", type=Path, help="the capture folder (or its capture.json)")
    p.add_argument("--out", type=Path, required=True, metavar="CAL.json", help="the calibration file to write")
    p.set_defaults(func=_calibrate)

    c = subparsers.add_parser(
        "capture-calibration", help="record a regrind-calib/1 capture on the station (sim: from the twin)",
        description="Home the axis, record the free views the engineer presents (asked on the terminal; on "
                    "the sim station a simulated engineer), then step the target clamped on the axis, one "
                    "frame with the head's illumination and one with the laser per step (docs/calibration.md).")
    c.add_argument("--station", required=True, help="station configuration (name in profiles/stations or TOML)")
    c.add_argument("--out", type=Path, required=True, metavar="CAPTURE", help="capture folder to write (new)")
    c.add_argument("--target", type=Path, metavar="TARGET.json",
                   help="the target as capture.json's 'target' object (default on the sim station: "
                        f"{json.dumps(SIM_TARGET)})")
    c.add_argument("--target-origin-z-mm", type=float,
                   help="z of the target's origin from the holder's face, from its fixture (sim: the twin's)")
    c.add_argument("--free-views", type=int, help="free views to record (default 10, 0 with --intrinsics-from)")
    c.add_argument("--intrinsics-from", type=Path, metavar="CAL.json",
                   help="take every camera's K and dist from this earlier regrind-calibration/1 file (held "
                        "fixed by calibrate): no free views needed")
    c.add_argument("--steps-deg", default="-45:45:7.5", metavar="FIRST:LAST:STEP",
                   help="axis readings of the clamped target (default -45:45:7.5)")
    c.add_argument("--exposure-us", type=int, help="exposure (default: the station's scan exposure)")
    c.add_argument("--rig", help="twin rig preset (simulated station only)")
    c.set_defaults(func=_capture)

    v = subparsers.add_parser(
        "verify", help="check the head's calibration on a scan of a gauge pin (a calibrated cylinder)",
        description="Fit circles to slabs of a gauge pin's scan: diameter error, roundness, taper along z (an "
                    "axis or plane tilt shows there) and straightness, each against its tolerance. Exit 0 when "
                    "all hold, 4 when one does not (docs/calibration.md).")
    v.add_argument("scan", type=Path, help="the scan folder of the gauge pin")
    v.add_argument("--gauge-diameter", type=float, required=True, metavar="MM", help="the pin's certified diameter")
    v.add_argument("--calibration", type=Path, metavar="CAL.json",
                   help="check this regrind-calibration/1 file instead of the scan's own calibration")
    v.add_argument("--tolerance-um", type=float, default=5.0,
                   help="tolerance of every check, um (default 5)")
    v.add_argument("--out", type=Path, metavar="REPORT.json", help="also write the report as JSON")
    v.set_defaults(func=_verify)


def _fail(command: str, message: str, code: int = 2) -> int:
    print(f"scanhead {command}: {message}", file=sys.stderr)
    return code


def _write_json(doc: dict, out: Path) -> None:
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, out)  # a reader never sees half a calibration


def residual_lines(doc: dict) -> list[str]:
    """The residuals of a calibration document as the lines ``scanhead calibrate`` prints."""
    res = doc["residuals"]
    lines = [f"{c}: reprojection {res[c]['reprojection_px']:.3f} px rms over {res[c]['views']} views"
             for c in doc["cameras"]]
    lines.append(f"laser plane: {1000 * res['laser_plane_mm']:.1f} um rms over {res.get('laser_points', '?')} points")
    lines.append(f"axis: {1000 * res['axis_mm']:.1f} um rms (target origin per frame against the fitted axis)")
    for item in res.get("left_out", []):
        lines.append(f"left out: {item['camera']} {item['kind']}[{item['index']}]: {item['reason']}")
    return lines


def _calibrate(args) -> int:
    from scanner.calibrate.capture import CaptureFormatError, open_capture
    from scanner.calibrate.solve import CalibrationRefused, calibrate_capture
    from scanner.vision import VisionError

    if not args.out.parent.is_dir():
        return _fail("calibrate", f"{args.out}: the folder for --out does not exist")
    try:
        capture = open_capture(args.capture)
        say = (lambda msg: print(f"scanhead calibrate: {msg}", file=sys.stderr)) if sys.stderr.isatty() else None
        doc = calibrate_capture(capture, say=say)  # progress on a terminal only: a log gets the outcome
    except CalibrationRefused as exc:
        return _fail("calibrate", f"{args.capture}: {exc}")
    except (CaptureFormatError, VisionError) as exc:
        return _fail("calibrate", str(exc))
    except OSError as exc:
        return _fail("calibrate", f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
    _write_json(doc, args.out)
    for line in residual_lines(doc):
        print(line)
    return 0


def _readings(text: str) -> list[float]:
    import numpy as np

    try:
        first, last, step = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--steps-deg must be FIRST:LAST:STEP in degrees, got {text!r}") from None
    if step <= 0 or last < first:
        raise ValueError(f"--steps-deg {text!r}: the step must be > 0 and LAST >= FIRST")
    return [float(v) for v in np.arange(first, last + 0.5 * step, step)]


def _capture(args) -> int:
    import contextlib

    from scanner.calibrate.acquire import record_capture
    from scanner.calibrate.capture import CaptureFormatError
    from scanner.calibrate.target import target_from_doc
    from scanner.controller.cli import _run_reporting
    from scanner.controller.service import open_station
    from scanner.controller.station_config import load_station
    from scanner.toml_schema import SchemaError

    try:
        cfg = load_station(args.station)
        if args.rig is not None:
            if not cfg.simulated:
                raise ValueError("--rig needs a simulated station")
            cfg.raw["sim"]["rig"] = args.rig
        thetas = _readings(args.steps_deg)
        if args.target is not None:
            target_doc = json.loads(args.target.read_text(encoding="utf-8"))
        elif cfg.simulated:
            target_doc = SIM_TARGET
        else:
            raise ValueError("--target is needed on a real station (the printed target's description)")

        def fail(key, problem):
            raise CaptureFormatError(args.target or "target", key, problem)

        target_from_doc(target_doc, fail)
        if args.out.exists() and any(args.out.iterdir()):
            raise ValueError(f"{args.out}: the capture folder must not exist or be empty")
        intrinsics = None
        if args.intrinsics_from is not None:
            from scanner.calibration import load_calibration

            known = load_calibration(args.intrinsics_from)
            missing = sorted(set(cfg.raw["cameras"]) - set(known.cameras))
            if missing:
                raise ValueError(f"{args.intrinsics_from}: no camera {', '.join(missing)} of the station")
            intrinsics = {"from": str(args.intrinsics_from),
                          "cameras": {n: {"K": c.K.tolist(), "dist": c.dist.tolist()} for n, c in known.cameras.items()
                                      if n in cfg.raw["cameras"]}}
        free_views = args.free_views if args.free_views is not None else (0 if intrinsics else 10)
        if not cfg.simulated and args.target_origin_z_mm is None:
            raise ValueError("--target-origin-z-mm is needed on a real station (from the target's fixture)")
    except (SchemaError, ValueError, OSError) as exc:  # CalibrationFileError is a ValueError
        return _fail("capture-calibration", str(exc))
    exposure_us = args.exposure_us or cfg.raw["scan"]["exposure_us"]
    power = cfg.raw["scan"]["laser_power_pct"]

    def say(msg: str) -> None:
        print(f"scanhead capture-calibration: {msg}", file=sys.stderr, flush=True)

    async def run() -> int:
        with contextlib.ExitStack() as stack:
            world, z0 = None, args.target_origin_z_mm
            if cfg.simulated:
                from scanner.controller.sim_machine import SimulatedMachine
                from scanner.twin import load_rig
                from scanner.twin.calib_render import CalibrationScene

                rig = load_rig(cfg.raw["sim"]["rig"])
                scene = CalibrationScene.make(rig, target_doc, n_free=max(free_views, 1), seed=cfg.raw["sim"]["seed"])
                world = stack.enter_context(SimulatedMachine(cfg, scene=scene))
                z0 = float(scene.mount.t[2]) if z0 is None else z0

                def present(k):
                    world.held = k  # the simulated engineer holds free view k up (None: puts it down)
            else:
                def present(k):
                    if k is not None:
                        input(f"present the target for free view {k + 1}/{free_views}, tilted another way, "
                              "in both cameras' view; then press Enter ")
                    else:
                        input("clamp the target on the axis (printed face 3 to 5 mm off it, x towards the tip); "
                              "then press Enter ")
            station = stack.enter_context(open_station(cfg, world))
            folder = await record_capture(station, args.out, target_doc, z0, thetas, free_views, present,
                                          exposure_us, power, say, intrinsics)
            if world is not None:
                from scanner.twin.calib_render import write_truth
                write_truth(folder, world.rig, scene.mount)
        say(f"capture written: {folder}")
        return 0

    return _run_reporting(run(), "capture-calibration")


def _verify(args) -> int:
    from scanner.analysis import AnalysisError, recalibrated
    from scanner.calibrate.verify import Tolerances, VerifyError, verify_cylinder
    from scanner.calibration import CalibrationError, load_calibration
    from scanner.scan_format import ScanFormatError, open_scan
    from scanner.vision import VisionError, build_cloud

    if not args.gauge_diameter > 0:
        return _fail("verify", f"--gauge-diameter must be > 0 mm, got {args.gauge_diameter}")
    try:
        scan = open_scan(args.scan)
        if args.calibration is not None:
            scan.calibration = recalibrated(scan, load_calibration(args.calibration))
        cloud = build_cloud(scan)
        t = args.tolerance_um
        report = verify_cylinder(cloud.points_mm(), args.gauge_diameter, Tolerances(t, t, t, t))
    except (AnalysisError, CalibrationError, ScanFormatError, VisionError, VerifyError) as exc:
        return _fail("verify", str(exc))
    report["calibration"] = str(args.calibration) if args.calibration is not None else "the scan's own"
    if args.out is not None:
        _write_json(report, args.out)
    ok = report["pass"]
    for key, name in (("diameter_error_um", "diameter"), ("roundness_um", "roundness"), ("taper_um", "taper"),
                      ("straightness_um", "straightness")):
        print(f"{name}: {report[key]:+.1f} um ({'ok' if ok[name] else 'OUT OF TOLERANCE'}, +-{args.tolerance_um} um)")
    print(f"gauge pin {args.gauge_diameter} mm measured {report['diameter_mm']:.4f} mm over {report['length_mm']:.1f} mm: "
          + ("pass" if ok["all"] else "FAIL"))
    return 0 if ok["all"] else 4
