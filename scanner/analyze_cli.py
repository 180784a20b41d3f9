"""``scanhead analyze``: a recorded scan in, a ``regrind-result/1`` document out (formats.md).

    scanhead analyze SCAN [--sections Z1,Z2,...] [--reference RESULT_OR_PROFILE] [--calibration CAL.json]
                          [--out RESULT.json]
                          [--ply OUT.ply] [--plots DIR] [--corner-response RESPONSE.toml]

The result goes to standard output without ``--out``; progress goes to
standard error when that is a terminal. Bad input exits 2 with one line on
standard error and writes no result; a scan that cannot back a result (the
trust gate, docs/geometry.md) exits 3 with one line giving every reason and
writes no result either.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze", help="analyse a recorded scan: tool geometry (and stock removal) as regrind-result/1",
        description="Analyse a regrind-scan/1 folder: laser lines, point cloud, sections, recovered edges, "
                    "per-tooth rake/clearance/wedge/helix, diameter and runout; stock removal when a "
                    "reference is given. Writes a regrind-result/1 document.")
    p.add_argument("scan", type=Path, help="the scan folder (or its scan.json)")
    p.add_argument("--sections", metavar="Z1,Z2,...",
                   help="section heights in mm, tool frame, in the order wanted (default: chosen over "
                        "the measured fluted length)")
    p.add_argument("--reference", metavar="RESULT_OR_PROFILE",
                   help="a regrind-result/1 JSON, a tool-family TOML or a family name in profiles/families")
    p.add_argument("--calibration", type=Path, metavar="CAL.json",
                   help="analyse with this regrind-calibration/1 file's cameras and laser plane instead of the "
                        "scan's own (scanhead calibrate writes it)")
    p.add_argument("--out", type=Path, metavar="RESULT.json", help="write the result here (default: stdout)")
    p.add_argument("--ply", type=Path, metavar="OUT.ply", help="also write the fused point cloud as PLY")
    p.add_argument("--plots", type=Path, metavar="DIR",
                   help="also write PNG plots (sections, edges, cloud; with a reference the stock removal as "
                        "the paper's Fig. 10)")
    p.add_argument("--corner-response", type=Path, metavar="RESPONSE.toml",
                   help="the head's calibrated reading of worn corners (scanhead calibrate-corners), for the "
                        "stock removal's chamfer legs")
    p.set_defaults(func=_run)


def _fail(message: str, code: int = 2) -> int:
    print(f"scanhead analyze: {message}", file=sys.stderr)
    return code


def _heights(text: str) -> list[float]:
    try:
        z = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"--sections must be comma-separated heights in mm, got {text!r}") from None
    if not z or not all(math.isfinite(v) for v in z):
        raise ValueError(f"--sections must be comma-separated finite heights in mm, got {text!r}")
    return z


class _Progress:
    """One line per stage change or every few seconds, on standard error."""

    def __init__(self) -> None:
        self.last = (None, 0.0)

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if stage != self.last[0] or now - self.last[1] > 2.0 or fraction >= 1.0:
            print(f"scanhead analyze: {stage} {100 * fraction:3.0f}%", file=sys.stderr, flush=True)
            self.last = (stage, now)


def _write(doc: dict, out: Path | None) -> None:
    text = json.dumps(doc, indent=1) + "\n"
    if out is None:
        sys.stdout.write(text)
        return
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)  # a reader never sees half a result


def _run(args) -> int:
    # Imported here: `scanhead --help` must not pay for OpenCV and SciPy.
    from scanner.analysis import AnalysisError, analyse_scan
    from scanner.calibration import CalibrationError, load_calibration
    from scanner.geometry import GeometryError
    from scanner.result_format import ResultFormatError
    from scanner.scan_format import ScanFormatError
    from scanner.toml_schema import SchemaError
    from scanner.trust import ScanNotTrusted
    from scanner.vision import VisionError
    from scanner.wear import WearError

    try:
        sections = _heights(args.sections) if args.sections is not None else None
    except ValueError as exc:
        return _fail(str(exc))
    if args.out is not None and not args.out.parent.is_dir():
        return _fail(f"{args.out}: the folder for --out does not exist")
    try:
        progress = _Progress() if sys.stderr.isatty() else None  # a log or a pipe gets only the outcome
        calibration = load_calibration(args.calibration) if args.calibration is not None else None
        doc = analyse_scan(args.scan, sections, args.reference, args.plots, progress, ply_path=args.ply,
                           corner_response=args.corner_response, calibration=calibration)
    except ScanNotTrusted as exc:
        return _fail(f"{args.scan}: {exc}", 3)
    except (AnalysisError, CalibrationError, GeometryError, ResultFormatError, ScanFormatError, SchemaError,
            VisionError, WearError) as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
    if args.calibration is not None:
        doc.setdefault("analysis", {})["calibration"] = str(args.calibration)  # the result names what measured it
    _write(doc, args.out)
    return 0
