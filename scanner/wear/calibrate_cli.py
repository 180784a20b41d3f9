"""``scanhead calibrate-corners``: the head's corner response from scans of a chamfer artefact.

    scanhead calibrate-corners --scan ARTEFACT DIR [--scan ARTEFACT DIR ...] --sharp DIR
                               --out RESPONSE.toml [--sections Z1,Z2,...] [--description TEXT]

An artefact is a tool of the family with a straight chamfer of known legs in bands
along every tooth, described as a tool-model TOML (``profiles/tools/artefact_*.toml``:
its ``[[wear]]`` tables are the certified legs). ``--sharp`` is a scan of a sharp tool
of the family on the same head and step: the optics' edge blur is measured on it, as an
analysis measures it on its sharpest section (the artefact has none). Every scan is
analysed at the band centres; each section whose corner reads as a chamfer is one
sample; the response is fitted on them (:mod:`scanner.wear.corner_response`) and
written with its samples. ``scanhead analyze --corner-response FILE`` applies it.
"""
from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["add_commands", "calibration_samples"]


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "calibrate-corners", help="fit the head's corner response on scans of a chamfer artefact",
        description="Fit how the head reads worn corners (the corner fit's legs against the true ones) on "
                    "scans of a chamfer artefact, for scanhead analyze --corner-response.")
    p.add_argument("--scan", required=True, action="append", nargs=2, metavar=("ARTEFACT", "DIR"),
                   help="an artefact (tool TOML or preset name: its [[wear]] legs) and a scan of it (repeatable)")
    p.add_argument("--sharp", required=True, type=Path, help="a scan of a sharp tool of the family, same head and step")
    p.add_argument("--out", required=True, type=Path, help="the response TOML to write")
    p.add_argument("--sections", metavar="Z1,Z2,...", help="heights (mm) to analyse (default: the wear bands' centres)")
    p.add_argument("--description", default="", help="what was calibrated (head, artefact, date)")
    p.set_defaults(func=_run)


def band_centres_mm(tool, margin_mm: float = 3.0) -> list[float]:
    """The centres of the artefact's wear bands, kept ``margin_mm`` inside its fluted zone."""
    z0, z1 = tool.fluted_zone_mm
    bands = sorted({tuple(w.z_mm) for w in tool.wear})
    return sorted({round(min(max(0.5 * (lo + hi), z0 + margin_mm), z1 - margin_mm), 3) for lo, hi in bands})


def calibration_samples(scan_dir: Path, artefact, z_mm: list[float], blur_mm: float):
    """The samples of one artefact scan analysed at ``z_mm`` with the edge blur ``blur_mm``, and
    the scan's step (deg). A section whose corner reads sharp or as a notch gives none."""
    from scanner.geometry import analyse_geometry
    from scanner.scan_format import open_scan
    from scanner.tool_model import result_index
    from scanner.vision import build_cloud
    from scanner.wear import WearParams, measured_teeth
    from scanner.wear.corner_response import CornerSample

    doc, fits = analyse_geometry(build_cloud(open_scan(scan_dir), None), z_mm)
    measured = measured_teeth(fits, None, WearParams(edge_blur_mm=blur_mm))
    index = result_index(artefact, z_mm[0])
    samples, skipped = [], 0
    for k in range(artefact.flutes):
        ts = measured.per_tooth.get(index[k])
        for t in ([] if isinstance(ts, str) or ts is None else ts):
            w = artefact.wear_at(k, t.z_mm)
            c = t.corner
            if w is None or w.kind != "chamfer":
                continue
            if c is None or c.a_mm <= 0 or c.sag_mm != 0 or c.a_se_mm is None:
                skipped += 1
                continue
            samples.append(CornerSample((w.a_mm, w.b_mm), (c.a_mm, c.b_mm), (c.a_se_mm, c.b_se_mm),
                                        t.z_mm, index[k]))
    return samples, float(doc["analysis"]["step_deg"]), skipped


def _run(args) -> int:
    from scanner.geometry import analyse_geometry
    from scanner.scan_format import open_scan
    from scanner.tool_model import load_tool
    from scanner.vision import build_cloud
    from scanner.wear import WearParams
    from scanner.wear.corner_response import corner_response_toml, fit_corner_response
    from scanner.wear.stock_removal import edge_blur_mm

    if not args.out.parent.is_dir():   # before minutes of analysis
        print(f"scanhead calibrate-corners: {args.out}: the folder for --out does not exist", file=sys.stderr)
        return 2
    try:
        artefacts = [(load_tool(name), Path(scan)) for name, scan in args.scan]
        forms = set()
        for (artefact, _), (name, _) in zip(artefacts, args.scan):
            if not any(w.kind == "chamfer" for w in artefact.wear):
                raise ValueError(f"{name}: the artefact has no chamfer in its [[wear]] tables")
            forms.add((artefact.teeth[0].rake_deg, artefact.teeth[0].clearance_deg))
        if len(forms) != 1:
            raise ValueError(f"the artefacts have different tooth forms (rake, clearance) {sorted(forms)}: "
                             "one response per form")
        given = [float(v) for v in args.sections.split(",")] if args.sections else None
        z_sharp = given or band_centres_mm(artefacts[0][0])
        _, sharp_fits = analyse_geometry(build_cloud(open_scan(args.sharp), None), z_sharp)
        blur = edge_blur_mm([f for f in sharp_fits if f.teeth], WearParams())
        if not blur > 0:
            raise ValueError(f"{args.sharp}: no edge blur measured on the sharp scan")
        samples, steps = [], set()
        for artefact, scan in artefacts:
            got, step, skipped = calibration_samples(scan, artefact, given or band_centres_mm(artefact), blur)
            print(f"scanhead calibrate-corners: {scan}: {len(got)} sample(s), {skipped} section(s) read sharp "
                  "or as a notch", file=sys.stderr)
            samples += got
            steps.add(step)
        if len(steps) != 1:
            raise ValueError(f"the artefact scans have different steps {sorted(steps)} deg: one response per step")
        rake, clearance = forms.pop()
        names = ", ".join(sorted({a.name for a, _ in artefacts}))
        response = fit_corner_response(samples, blur, steps.pop(), rake, clearance,
                                       args.description or f"corner response on {names}")
    except (ValueError, OSError) as exc:
        print(f"scanhead calibrate-corners: {exc}", file=sys.stderr)
        return 2
    args.out.write_text(corner_response_toml(response), encoding="utf-8")
    print(f"scanhead calibrate-corners: {len(samples)} samples, edge blur {1e3 * blur:.1f} um, residual rms "
          f"{1e3 * response.rms_mm[0]:.1f}/{1e3 * response.rms_mm[1]:.1f} um (a/b): {args.out}", file=sys.stderr)
    return 0
