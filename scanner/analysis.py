"""The offline analysis: a recorded scan in, a ``regrind-result/1`` document out.

open scan -> vision (lines, triangulation, fusion: the organised cloud) ->
geometry (sections, recovered edges, teeth, helix) -> the trust gate ->
wear (stock removal, only when a reference is given). Every stage is timed;
``progress(stage, fraction)`` is called as the work goes. Bad input raises
:class:`AnalysisError` (or the loaders' own one-line errors) before any result
exists; a scan that cannot back its result raises
:class:`scanner.trust.ScanNotTrusted` with the reasons.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from scanner.geometry import GeometryParams, analyse_geometry
from scanner.cloud import OrganisedCloud
from scanner.result_format import json_safe
from scanner.calibration import HeadCalibration
from scanner.scan_format import Scan, open_scan
from scanner.trust import QualityLimits, ScanNotTrusted, TrustLimits, distrust, tooth_quality
from scanner.vision import VisionParams, build_cloud, write_ply

__all__ = ["AnalysisError", "analyse_scan", "recalibrated"]

Progress = Callable[[str, float], None]


class AnalysisError(ValueError):
    """The scan cannot be analysed as asked (one clear line)."""


def recalibrated(scan: Scan, calibration: HeadCalibration) -> HeadCalibration:
    """The scan's cameras as ``calibration`` has them, with its laser plane; a camera it lacks is refused."""
    cams = {}
    for name, own in scan.cameras.items():
        cam = calibration.cameras.get(name)
        if cam is None:
            raise AnalysisError(f"the calibration has no camera {name!r}, which the scan uses "
                                f"(it has {', '.join(sorted(calibration.cameras))})")
        if cam.size_px != own.size_px:
            raise AnalysisError(f"the calibration's camera {name!r} is {cam.size_px[0]}x{cam.size_px[1]} px, "
                                f"the scan's {own.size_px[0]}x{own.size_px[1]} px")
        cams[name] = cam
    return HeadCalibration(cams, calibration.laser)


def analyse_scan(scan_folder: str | Path | None, sections: list[float] | None = None, reference: str | Path | None = None,
                 plots_dir: str | Path | None = None, progress: Progress | None = None,
                 ply_path: str | Path | None = None, vision_params: VisionParams | None = None,
                 geometry_params: GeometryParams = GeometryParams(), cloud: OrganisedCloud | None = None,
                 corner_response: str | Path | None = None, trust: TrustLimits = TrustLimits(),
                 quality: QualityLimits = QualityLimits(), calibration: HeadCalibration | None = None) -> dict:
    """Analyse the ``regrind-scan/1`` folder ``scan_folder``; returns the result document.

    ``sections``: heights (mm, tool frame) in the order wanted, None to let
    geometry choose them over the measured fluted zone. ``reference``: a
    ``regrind-result/1`` file, a tool-family TOML or family name, for the
    ``stock_removal`` block and the ``wear`` one (an extra key: per tooth and section,
    ``scanner.wear.wear_per_tooth``). ``plots_dir``/``ply_path``: optional outputs (with
    a reference, ``stock_removal.png``: the paper's Fig. 10 per tooth).
    Timings per stage (seconds) are in ``analysis.timing_s``. ``cloud``: the
    organised cloud of this scan when it was already built from the live
    frames during the scan (the controller does); vision is then not run again.
    ``corner_response``: the head's calibrated reading of worn corners (a TOML of
    ``scanhead calibrate-corners``) for the stock removal; applied when the scan's step
    and edge blur are the calibration's, else a warning says why not. ``trust``: the
    bounds of the trust gate (:mod:`scanner.trust`); the reference, when given, is
    also the family the gate checks flutes, diameter and helix against. ``quality``: the
    bounds of each tooth's quality word (``teeth[i].quality``, :func:`scanner.trust.tooth_quality`).
    ``calibration``: cameras and laser plane to analyse with in place of the scan's own
    (``scanhead analyze --calibration``); every camera of the scan must be in it, at the scan's size.
    """
    say = progress or (lambda stage, frac: None)
    t0 = time.perf_counter()
    scan = open_scan(scan_folder) if cloud is None else None  # a live cloud needs no recorded frames
    if calibration is not None:
        if scan is None:
            raise AnalysisError("a calibration cannot be applied to a cloud already built")
        scan.calibration = recalibrated(scan, calibration)
    ref = None
    if reference is not None:
        from scanner.wear import load_reference  # only analyses with a reference need wear
        ref = load_reference(reference)  # before the long part: a bad reference fails at once
    response = None
    if corner_response is not None:
        from scanner.wear.corner_response import load_corner_response
        response = load_corner_response(corner_response)
    t_open = time.perf_counter()
    if cloud is None:
        cloud = build_cloud(scan, vision_params, progress=lambda done, total: say("vision", done / total))
    t_vision = time.perf_counter()
    doc, fits = analyse_geometry(cloud, sections, geometry_params,
                                 progress=lambda stage, frac: say(stage, frac))
    t_geometry = time.perf_counter()
    reasons = distrust(doc, cloud.stats, ref, trust)
    if reasons:
        raise ScanNotTrusted(reasons)
    for tooth in doc["teeth"]:
        tooth["quality"] = tooth_quality(tooth, quality)
    warnings = doc["warnings"]
    missing = cloud.stats.get("missing_frames", 0)
    if missing:
        warnings.append(f"{missing} frame(s) missing in the scan (missed triggers): analysed with the others")
    measured = None
    if ref is not None:
        from scanner.wear import WearParams, measured_teeth, stock_removal_of, wear_of
        if not any(f.teeth for f in fits):
            raise AnalysisError("stock removal asked for, but no section has measured teeth")
        params = WearParams()
        if response is not None:
            why = response.not_for_scan(step_deg=doc["analysis"]["step_deg"])
            if why:
                warnings.append(f"the corner response {corner_response} is not applied: {why}")
            else:
                params = WearParams(corner_response=response)  # measured_teeth checks the blur
        measured = measured_teeth(fits, ref, params)  # the corner fits, once for both blocks
        block = stock_removal_of(measured, ref, params)
        warnings += block.pop("warnings", [])
        doc["stock_removal"] = block
        doc["wear"] = wear_of(measured, ref, params)
        doc["wear"].pop("warnings", None)  # the same as the stock removal's, already in the result's
    t_wear = time.perf_counter()
    if ply_path is not None:
        write_ply(cloud, ply_path)
    if plots_dir is not None:
        from scanner.geometry.plots import write_plots  # matplotlib only when plots are asked for
        write_plots(cloud, fits, doc, plots_dir)
        if measured is not None:
            from scanner.wear.plots import plot_stock_removal
            plot_stock_removal(fits, doc["stock_removal"], doc["wear"], Path(plots_dir) / "stock_removal.png", ref,
                               measured=measured)
    vt = cloud.stats.get("timing_s", {})
    gt = doc.get("analysis", {}).get("timing_s", {})
    doc.setdefault("analysis", {})["timing_s"] = {
        "open": t_open - t0,
        # vision's per-stage times are summed over its worker processes (CPU seconds)
        "read": vt.get("read"), "extract": vt.get("extract"), "triangulate": vt.get("triangulate"),
        "stray": vt.get("stray"), "fuse": vt.get("fuse"), "vision_wall": t_vision - t_open,
        "section": gt.get("section"), "fit": gt.get("fit"), "geometry_wall": t_geometry - t_vision,
        "wear": t_wear - t_geometry, "total": time.perf_counter() - t0}
    doc["analysis"]["cloud"] = {k: cloud.stats.get(k) for k in ("frames", "missing_frames", "points", "stray",
                                                                    "fusion")}
    say("done", 1.0)
    return json_safe(doc)
