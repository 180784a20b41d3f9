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


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate", help="calibrate the head from a regrind-calib/1 capture: cameras, rotary axis, laser plane",
        description="Read a regrind-calib/1 capture (a target on the rotary axis and held free), fit every "
                    "camera's intrinsics, distortion and pose and the laser plane in the machine frame, write "
                    "a regrind-calibration/1 file and print its residuals (docs/calibration.md).")
    p.add_argument("capture", type=Path, help="the capture folder (or its capture.json)")
    p.add_argument("--out", type=Path, required=True, metavar="CAL.json", help="the calibration file to write")
    p.set_defaults(func=_calibrate)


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
