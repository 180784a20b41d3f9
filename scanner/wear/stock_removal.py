"""Stock removal under the three regrinding strategies (geometry.md "Wear and stock removal").

Per tooth, one pair of offsets ``(rake_depth_mm, clearance_depth_mm)`` must
clear the wear in every analysed section (:mod:`scanner.wear.frame` says what
clearing means). In each section, with one offset fixed, the new face it
defines allows the other offset only from the start of its last inside
stretch on; so the smallest other offset is that bound, unless the other new
face still crosses a worn zone there, when it is searched upwards and
bisected. ``keep_length`` fixes ``rake_depth_mm = 0``, ``keep_diameter``
fixes ``clearance_depth_mm = 0``; ``min_removal`` follows the frontier of
smallest clearing pairs and takes the one with the least mean removed area.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from scanner.geometry.edges import oblique_xy
from scanner.wear.frame import ToothSection, clearance_deg, clearance_dir_from_deg, rake_deg, rake_dir_from_deg
from scanner.wear.blur import CornerFit, fit_corner, fit_sigma, restore_corner, smallest_chamfer_mm
from scanner.wear.corner_response import CornerResponse
from scanner.wear.faces import place_faces, tooth_faces
from scanner.wear.inputs import WornSection
from scanner.wear.polygon import smooth
from scanner.wear.reference import Reference, WearError

__all__ = ["WearParams", "STRATEGIES", "MeasuredTeeth", "measured_teeth", "stock_removal", "stock_removal_of",
           "tooth_sections", "min_depth", "solve_tooth"]

STRATEGIES = ("keep_length", "keep_diameter", "min_removal")
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class WearParams:
    """Tuning of the wear analysis (lengths mm)."""

    tol_mm: float = 0.002        # a new face this close to the worn surface counts as inside,
    #                              raised to 3 sigma of the smoothed profile's noise (at least 2 um:
    #                              the blur leaves 1-2 um dips by a face's bends; under 1 um a sharp
    #                              demo tooth read 1.12 mm of keep_length)
    noise_mm: float | None = None  # profile noise sigma; None: from geometry's face fits, else 0
    smooth_mm: float = 0.01      # profiles are averaged over +- this along the boundary
    grid: int = 24               # frontier samples for min_removal
    min_gap_mm: float = 0.015    # a face leaving the body for less than this is an outlier, not a chip
    min_dip_mm: float = 0.01     # a face dipping less than this between sound stretches is form error
    #                              (ToothSection.stretch), not wear: within the floor of the depths
    resolution_mm: float = 1e-4  # bisection / golden-section stop
    chip_mm: float = 0.02        # a section whose wear exceeds the tooth's median by this is chipped
    edge_blur_mm: float | None = None  # the optics' blur at an edge (scanner.wear.blur); None: from the
    #                              scan's sharpest section, 0: none (exact profiles)
    corner_radius_mm: float = 0.45  # the worn corner is fitted on the tooth's points this close to E
    min_leg_blurs: float = 0.8   # a worn corner's legs are at least this many blur sigmas (else: sharp)
    min_blur_mm: float = 0.01    # a scan's blur measured below this: its corners are not the blur model's
    min_corner_points: int = 5   # places (smooth_mm apart) each face needs profile points at within
    #                              corner_radius_mm of E, else the section's corner is not observed
    #                              (6f25's unlit rake faces: 0-4; sound scans 10+)
    min_wear_points: int = 3     # a worn corner shown by fewer departing points, with its tooth sharp in
    #                              the neighbouring sections, is sharp (tooth_sections)
    max_corner_rms_mm: float = 0.015  # a corner fit this far off its points: glare or a hidden face, not
    #                              a worn corner (5f16's glare: 40-180 um; a rendered chip: 10 um, others 1-5)
    depth_floor_mm: float = 0.003  # Type B 1-sigma of a depth (the measured profile's position against the
    #                              reference faces), set from bench_wear's errors; with the corner fit's own
    corner_response: CornerResponse | None = None  # the head's calibrated bias on a chamfer's legs
    #                              (scanner.wear.corner_response); None: the legs as fitted


class _Unobserved(str):
    """Why one section of a tooth is left out of the wear (the tooth's other sections still count)."""


def _resolve(section: WornSection, tooth, reference: Reference | None, params: WearParams,
             warnings: list[str], blur_mm: float = 0.0, faces: tuple[float, float, float, float] | None = None,
             corner: CornerFit | None = None) -> ToothSection | str:
    """The tooth's frame in this section, faces the scan lacks taken from the reference;
    or why there is none (an ``_Unobserved`` reason leaves out this section only).
    ``faces``: the tooth's angles and windows along the flute
    (:func:`scanner.wear.faces.tooth_faces`), placed on its own profile here;
    ``corner``: the worn corner to undo the blur with, instead of fitting one."""
    z, i = section.z_mm, tooth.index
    if tooth.edge_xy_mm is None:
        return f"tooth {i}: no sharp edge recovered at z = {z:g} mm"
    edge = np.asarray(tooth.edge_xy_mm, float)
    dirs = {}
    for face, given, from_deg in (("rake", tooth.rake_dir, rake_dir_from_deg),
                                  ("clearance", tooth.clearance_dir, clearance_dir_from_deg)):
        if given is not None:
            dirs[face] = np.asarray(given, float)
            continue
        ref = reference.tooth_value(i, f"{face}_deg") if reference is not None else None
        if ref is None:
            return (f"tooth {i}: {face} face not seen at z = {z:g} mm and "
                    f"{'no reference' if reference is None else 'the reference has no ' + face + ' angle'}")
        dirs[face] = from_deg(edge, ref)
        warnings.append(f"tooth {i}: {face} face not seen at z = {z:g} mm; its direction is the "
                        f"reference's {face} angle {ref:g} deg ({reference.source})")
    windows = {"rake": tooth.rake_window_mm, "clearance": tooth.clearance_window_mm}
    for face, other in (("rake", "clearance"), ("clearance", "rake")):
        if not windows[face] or windows[face] <= 0:
            if not windows[other] or windows[other] <= 0:
                return f"tooth {i}: neither face has a measured window at z = {z:g} mm"
            windows[face] = windows[other]
            warnings.append(f"tooth {i}: {face} window unknown at z = {z:g} mm; taken equal to the "
                            f"{other} window {windows[other]:.3f} mm")
    # A tooth may carry its own dense profile (an open chain along the boundary, e.g. gathered
    # along the helix); closed through the axis it bounds the tooth's body near the edge.
    chain = getattr(tooth, "profile_xy_mm", None)
    chain = chain if chain is not None and len(chain) >= 3 else None
    # a face within 3 sigma of the profile, smoothed against the noise, is on it
    sigmas = [f.sigma_mm for f in (getattr(tooth, "rake", None), getattr(tooth, "clearance", None))
              if f is not None and getattr(f, "sigma_mm", None) is not None and math.isfinite(f.sigma_mm)]
    placed = (place_faces(chain, edge, *faces, min(sigmas, default=0.0))
              if chain is not None and faces is not None and tooth.rake_dir is not None
              and tooth.clearance_dir is not None else None)
    if placed is not None:
        edge, dirs["rake"], dirs["clearance"], scatter = placed
        windows = {"rake": faces[2], "clearance": faces[3]}
        # the profile's own scatter about its faces: its points average several measured
        # ones, and the face fits' sigmas (of single points, or spoilt by the wear next to
        # them) made the tolerance 2-3x too wide, depths short by up to 20 um
        sigmas = [scatter]
    sigma = params.noise_mm if params.noise_mm is not None else max(sigmas, default=0.0)
    if chain is not None and (blur_mm > 0 or params.edge_blur_mm is None):
        # a measured profile (its blur from the scan, even where that reads 0) must show the corner
        unseen = _corner_unobserved(chain, edge, dirs["rake"], dirs["clearance"], params)
        if unseen:
            return _Unobserved(f"tooth {i}: z = {z:g} mm left out of wear and stock removal: {unseen}")
    if chain is not None and blur_mm > 0:
        # the optics round the edge: fit the worn corner they blurred, use it blur-free
        if corner is None:
            # the better face's noise: a face fit spoilt by the wear next to it is noisier
            noise = max(min(sigmas, default=sigma) if params.noise_mm is None else sigma, params.tol_mm)
            # Shorter legs than the noise resolves, or than min_leg_blurs of the blur: the
            # blur model's own misfit at a sharp corner, which a chamfer with one short leg
            # takes up (rendered sharp teeth: up to 0.7 sigma, with a 40-110 um rake leg;
            # at 1 deg the misfit passes the rms test and read as 21-50 um of wear)
            leg = max(smallest_chamfer_mm(dirs["rake"], dirs["clearance"], blur_mm, noise),
                      params.min_leg_blurs * blur_mm)
            corner = fit_corner(chain, edge, dirs["rake"], dirs["clearance"], blur_mm, params.corner_radius_mm,
                                noise, leg)
            if params.corner_response is not None and corner.a_mm > 0 and corner.sag_mm == 0:
                corner = _calibrated(corner, params.corner_response, edge, dirs, i, z, warnings)
        if corner.rms_mm > params.max_corner_rms_mm:
            return _Unobserved(f"tooth {i}: z = {z:g} mm left out of wear and stock removal: its profile near "
                               f"the edge is {1e3 * corner.rms_mm:.0f} um rms off any blurred worn corner "
                               f"(at most {1e3 * params.max_corner_rms_mm:g}: glare or a face not lit)")
        chain, exact = restore_corner(chain, edge, dirs["rake"], dirs["clearance"], corner, blur_mm)
        exact_within = float(np.linalg.norm(chain[exact] - edge, axis=1).max()) if exact.any() else 0.0
    else:
        corner, exact_within = None, 0.0
    # one point out of the body is noise, not a chip: a gap must span two of the chain's spacings
    min_gap = params.min_gap_mm
    if chain is not None:
        min_gap = max(min_gap, 2.0 * float(np.median(np.linalg.norm(np.diff(chain, axis=0), axis=1))))
    poly = np.vstack([chain, np.zeros((1, 2))]) if chain is not None else np.asarray(section.profile_xy_mm, float)
    smoothed, counts = smooth(poly, params.smooth_mm if sigma > 0 else 0.0)
    if corner is not None:
        # the restored corner is the model's, without noise: averaged with itself, a curved
        # corner's dense points pull the point where it meets a face off that face (a chamfer
        # on 28 points instead of 2 read 33 um more keep_length)
        smoothed[:len(exact)][exact] = poly[:len(exact)][exact]
    poly = smoothed
    ts = ToothSection.build(z, i, poly, edge, dirs["rake"], dirs["clearance"], windows["rake"],
                            windows["clearance"], params.tol_mm, min_gap, sigma, counts, params.min_dip_mm,
                            exact_within)
    ts.corner = corner
    return ts


def _calibrated(corner: CornerFit, response: CornerResponse, edge: np.ndarray, dirs: dict, i: int, z: float,
                warnings: list[str]) -> CornerFit:
    """The chamfer's legs with the head's calibrated bias taken out (a notch is not a chamfer:
    left as fitted), or as fitted where the tooth is not the calibration artefact's form."""
    why = response.not_for_tooth(rake_deg(edge, dirs["rake"]), clearance_deg(edge, dirs["clearance"]))
    if why:
        warnings.append(f"tooth {i}: the corner response is not applied at z = {z:g} mm: {why}")
        return corner
    try:
        a, b, a_se, b_se = response.true_legs_mm(corner.a_mm, corner.b_mm, (corner.a_se_mm, corner.b_se_mm))
    except ValueError as exc:
        warnings.append(f"tooth {i}: the corner response is not applied at z = {z:g} mm: {exc}")
        return corner
    return replace(corner, a_mm=a, b_mm=b, a_se_mm=a_se, b_se_mm=b_se, a_read_mm=corner.a_mm, b_read_mm=corner.b_mm)


def _corner_unobserved(chain: np.ndarray, edge: np.ndarray, r_f: np.ndarray, c_f: np.ndarray,
                       params: WearParams) -> str | None:
    """Why the profile does not show the corner (too few points near E on a face's side), or None.

    A face taken from the reference fixes a direction, not where the wear along it ends:
    fitted on 2-4 points, 6f25's unlit corners read as 0.1-1.5 mm of wear on a sharp tool."""
    chain = np.asarray(chain, float)
    near = np.linalg.norm(chain - edge, axis=1) < params.corner_radius_mm
    x, y = oblique_xy(chain[near], edge, r_f, c_f).T
    # distinct places along the face, smooth_mm apart: carried slices of one frame land on one
    # (a straight-fluted 4f20 at 2 deg: 8 points 6 um from E, the next 1 mm away)
    bin_mm = max(params.smooth_mm, 1e-3)
    for face, along in (("rake", x[x >= y]), ("clearance", y[x < y])):
        n = len(np.unique(np.floor(along / bin_mm)))
        if n < params.min_corner_points:
            return (f"its {face} side has profile points at {n} place(s) within {params.corner_radius_mm:g} mm "
                    f"of the edge (at least {params.min_corner_points}): the corner is not observed")
    return None


def edge_blur_mm(sections: Sequence[WornSection], params: WearParams) -> float:
    """The optics' blur at an edge (mm): ``params.edge_blur_mm``, else the scan's own -- the
    median over the teeth of its sharpest section of the blur a sharp corner needs to look
    like each tooth (:func:`scanner.wear.blur.fit_sigma`).

    Why from the scan: the blur depends on the stripe, the pixel footprint and the
    incidence, which the sections do not carry; sharp teeth show it directly (a worn one
    needs more). The price: on a tool worn on most teeth of every analysed section the
    blur is overestimated and small wear is missed (analyse one section beyond the wear,
    or give the rig's value)."""
    if params.edge_blur_mm is not None:
        return params.edge_blur_mm
    per_z = []
    for s in sections:
        got = [fit_sigma(t.profile_xy_mm, t.edge_xy_mm, t.rake_dir, t.clearance_dir)
               for t in s.teeth if getattr(t, "profile_xy_mm", None) is not None and len(t.profile_xy_mm) >= 3
               and t.edge_xy_mm is not None and t.rake_dir is not None and t.clearance_dir is not None]
        if got:
            per_z.append(float(np.median(got)))
    return min(per_z, default=0.0)


def tooth_sections(sections: Sequence[WornSection], reference: Reference | None = None,
                   params: WearParams = WearParams(), blur_mm: float | None = None
                   ) -> tuple[dict[int, list[ToothSection] | str], list[str]]:
    """Per tooth index, its frames in all sections with teeth (or the first reason it has none);
    ``blur_mm``: the optics' blur at an edge (default :func:`edge_blur_mm`)."""
    warnings = [f"section z = {s.z_mm:g} mm has no teeth: not used for wear and stock removal"
                for s in sections if not s.teeth]
    sections = [s for s in sections if s.teeth]
    blur = edge_blur_mm(sections, params) if blur_mm is None else blur_mm
    faces = tooth_faces(t for s in sections for t in s.teeth)
    out: dict[int, list[ToothSection] | str] = {}
    left_out: dict[int, list[str]] = {}
    for s in sections:
        for t in s.teeth:
            got = _resolve(s, t, reference, params, warnings, blur, faces.get(t.index))
            prev = out.get(t.index, [])
            if isinstance(prev, str):
                continue
            if isinstance(got, _Unobserved):
                warnings.append(got)
                left_out.setdefault(t.index, []).append(got)
                out[t.index] = prev
                continue
            out[t.index] = got if isinstance(got, str) else prev + [got]
    _isolated_weak_wear(out, sections, reference, params, warnings, blur, faces)
    first = {t.index for t in sections[0].teeth} if sections else set()
    for i in list(out):
        if isinstance(out[i], str):
            continue
        if not out[i]:
            first_why = left_out[i][0].split(": ", 1)[1]
            more = f" (and {len(left_out[i]) - 1} more section(s), in the warnings)" if len(left_out[i]) > 1 else ""
            out[i] = f"tooth {i}: its corner is observed in no analysed section; {first_why}{more}"
        elif i in first and len(out[i]) + len(left_out.get(i, [])) < len(sections):
            out[i] = f"tooth {i}: not found in every analysed section"
    return out, warnings


def _isolated_weak_wear(out: dict, sections: Sequence[WornSection], reference: Reference | None,
                        params: WearParams, warnings: list[str], blur_mm: float, faces: dict) -> None:
    """Re-frame as sharp, in place, each section whose worn corner rests on fewer than
    ``min_wear_points`` departing points while the tooth is sharp in its neighbouring
    analysed sections (above and below).

    Why: near the blur the corner is sampled by a few points, and one of them off the
    blur model makes a chamfer (sharp twins: the paper head's 66/32 and 40/24 um legs
    on one point, 3f10's 38/45 um). Wear runs along the edge or, where it is local (a
    chip), shows on many points; a real small chamfer is worn in its neighbours too
    (the rendered 80/40 um one: 1-2 points in each of its sections)."""
    by_z = {s.z_mm: s for s in sections}
    for i, ts in out.items():
        if isinstance(ts, str) or len(ts) < 2:
            continue
        order = sorted(range(len(ts)), key=lambda k: ts[k].z_mm)
        worn = [ts[k].corner is not None and ts[k].corner.a_mm > 0 for k in order]
        for j, k in enumerate(order):
            c = ts[k].corner
            neighbours = [worn[n] for n in (j - 1, j + 1) if 0 <= n < len(order)]
            if not worn[j] or c.n_departing >= params.min_wear_points or any(neighbours):
                continue
            section = by_z[ts[k].z_mm]
            tooth = next(t for t in section.teeth if t.index == i)
            sharp = CornerFit(0.0, 0.0, c.rms_mm, c.n_points, c.min_leg_mm, n_departing=c.n_departing)
            again = _resolve(section, tooth, reference, params, [], blur_mm, faces.get(i), sharp)
            if isinstance(again, ToothSection):
                warnings.append(f"tooth {i}: the worn corner fitted at z = {ts[k].z_mm:g} mm "
                                f"({1e3 * c.a_mm:.0f}/{1e3 * c.b_mm:.0f} um legs) rests on {c.n_departing} "
                                "point(s) and the tooth is sharp in the neighbouring analysed section(s): "
                                "taken as sharp")
                ts[k] = again


def min_depth(ts: Sequence[ToothSection], vary: str, fixed_mm: float, params: WearParams) -> float | None:
    """Smallest depth of face ``vary`` ("rake"/"clearance") clearing every section with the
    other face at ``fixed_mm``; None if no depth inside the window does."""
    fixed_line = "rake" if vary == "clearance" else "clearance"
    lo, hi = 0.0, math.inf
    for t in ts:
        a = t.allowed(fixed_line, fixed_mm)
        if a is None:
            return None
        lo, hi = max(lo, a[0]), min(hi, a[1])
    if lo > hi:
        return None

    def clears(v: float) -> bool:
        for t in ts:
            # E' found on the fixed face's stretch within tol may sit that far off this one's
            c = t.allowed(vary, v)
            if c is None or not c[0] - t.tol_mm <= fixed_mm <= c[1] + t.tol_mm:
                return False
        return True

    if clears(lo):
        return lo
    # Deeper offsets clear more: search upwards with doubling steps, then bisect.
    prev, step = lo, max(params.tol_mm, params.resolution_mm)
    while True:
        v = min(lo + step, hi)
        if clears(v):
            break
        if v >= hi:
            return None
        prev, step = v, 2.0 * step
    while v - prev > params.resolution_mm:
        mid = 0.5 * (prev + v)
        prev, v = (prev, mid) if clears(mid) else (mid, v)
    return v


def _mean_area(ts: Sequence[ToothSection], d_r: float, d_c: float) -> float:
    return float(np.mean([t.removed_area(d_r, d_c) for t in ts]))


def solve_tooth(ts: Sequence[ToothSection], params: WearParams = WearParams()) -> dict[str, tuple[float, float] | None]:
    """``{strategy: (rake_depth_mm, clearance_depth_mm) or None}`` for one tooth."""
    kl = min_depth(ts, "clearance", 0.0, params)
    kd = min_depth(ts, "rake", 0.0, params)
    out: dict[str, tuple[float, float] | None] = {
        "keep_length": None if kl is None else (0.0, kl),
        "keep_diameter": None if kd is None else (kd, 0.0)}

    def frontier(d_r: float) -> float:
        d_c = min_depth(ts, "clearance", d_r, params)
        return math.inf if d_c is None else _mean_area(ts, d_r, d_c)

    top = kd if kd is not None else min(t.clearance_window_mm * t.sin_beta for t in ts)
    grid = np.linspace(0.0, top, params.grid + 1)
    areas = np.array([frontier(v) for v in grid])
    best = int(np.argmin(areas))
    if math.isfinite(areas[best]):
        a, b = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
        # golden-section on the frontier's area between the best sample's neighbours
        c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        fc, fd = frontier(c), frontier(d)
        while b - a > params.resolution_mm:
            if fc <= fd:
                b, d, fd = d, c, fc
                c = b - _GOLDEN * (b - a)
                fc = frontier(c)
            else:
                a, c, fc = c, d, fd
                d = a + _GOLDEN * (b - a)
                fd = frontier(d)
        cands = [(areas[best], grid[best]), (fc, c), (fd, d)]
        d_r = min(cands)[1]
        d_c = min_depth(ts, "clearance", d_r, params)
        pairs = [p for p in (out["keep_length"], out["keep_diameter"], (d_r, d_c)) if p and p[1] is not None]
        out["min_removal"] = min(pairs, key=lambda p: _mean_area(ts, *p))
    else:
        out["min_removal"] = None
    return out


def _angle_warnings(per_tooth: dict[int, list[ToothSection] | str], reference: Reference) -> list[str]:
    out = []
    for i, ts in sorted(per_tooth.items()):
        if isinstance(ts, str):
            continue
        for key, fn, d in (("rake_deg", rake_deg, "r_f"), ("clearance_deg", clearance_deg, "c_f")):
            ref = reference.tooth_value(i, key)
            if ref is None:
                continue
            got = float(np.median([fn(t.edge, getattr(t, d)) for t in ts]))
            if abs(got - ref) > reference.angle_tol_deg:
                out.append(f"tooth {i}: {key} {got:.2f} differs from the reference {ref:.2f} by more than "
                           f"{reference.angle_tol_deg:g}; the new face keeps the measured direction")
    return out


def stock_removal(fits: Sequence[WornSection], reference: Reference | None,
                  params: WearParams = WearParams()) -> dict:
    """The ``stock_removal`` block of ``regrind-result/1`` (formats.md) for these sections.

    ``fits``: geometry's SectionFits (or :class:`scanner.wear.inputs.WornSection`), the
    first one with teeth being the section where diameters are reported; sections
    without teeth are left out with a warning. A reference that is not
    this tool's raises ``ReferenceMismatchError``. Extra keys: per tooth ``sections``
    (z, area and new edge distance per section) and ``reason`` where a value is null;
    ``warnings`` for the result's warnings.
    """
    return stock_removal_of(measured_teeth(fits, reference, params), reference, params)


@dataclass(frozen=True)
class MeasuredTeeth:
    """Every tooth's frames in every analysed section (:func:`tooth_sections`), the optics'
    blur and the warnings so far: what :func:`stock_removal_of` and
    :func:`scanner.wear.wear_per_tooth` share -- its corner fits are the costly part."""

    per_tooth: dict
    blur_mm: float
    warnings: list
    z_mm: list


def measured_teeth(fits: Sequence[WornSection], reference: Reference | None,
                   params: WearParams = WearParams()) -> MeasuredTeeth:
    """The sections' teeth framed for wear; a reference that is not this tool's raises
    ``ReferenceMismatchError``, no section with teeth ``WearError``."""
    analysed = [f for f in fits if f.teeth]
    if not analysed:
        raise WearError("stock removal needs at least one analysed section with teeth")
    warnings = reference.check(analysed) if reference is not None else []
    blur = edge_blur_mm(analysed, params)
    if params.corner_response is not None:
        why = params.corner_response.not_for_scan(edge_blur_mm=blur)
        if why:
            warnings.append(f"the corner response is not applied: {why}")
            params = replace(params, corner_response=None)
    chains = any(getattr(t, "profile_xy_mm", None) is not None for f in analysed for t in f.teeth)
    if params.edge_blur_mm is None and chains and blur < params.min_blur_mm:
        # bench: 2f6's 0.13 mm lands and 4f20's unlit rake faces measure 0-5 um (head_1280's
        # blur is 45 um) and read 40 um to 2 mm of wear on sharp tools
        warnings.append(f"the optics' blur at the edges measures {1e3 * blur:.1f} um on this scan's sharpest section, "
                        f"less than {1e3 * params.min_blur_mm:g} um: its corners do not look like the blur model's "
                        "(short lands, faces not seen), and wear and stock removal may read sharp corners as worn")
    per_tooth, w = tooth_sections(fits, reference, params, blur)
    return MeasuredTeeth(per_tooth, blur, warnings + w, [float(f.z_mm) for f in fits])


def stock_removal_of(measured: MeasuredTeeth, reference: Reference | None, params: WearParams = WearParams()) -> dict:
    """:func:`stock_removal` from teeth already framed."""
    per_tooth, blur, warnings = measured.per_tooth, measured.blur_mm, list(measured.warnings)
    if reference is not None:
        warnings += _angle_warnings(per_tooth, reference)
    solved = {i: (ts if isinstance(ts, str) else solve_tooth(ts, params)) for i, ts in per_tooth.items()}
    strategies = {}
    for name in STRATEGIES:
        teeth, first_edges, missing = [], [], []
        for i in sorted(solved):
            ts, sol = per_tooth[i], solved[i]
            pair = None if isinstance(sol, str) else sol[name]
            if pair is None:
                why = sol if isinstance(sol, str) else (
                    f"tooth {i}: no {name} offsets inside the window clear the wear in every section")
                teeth.append({"index": i, "rake_depth_mm": None, "clearance_depth_mm": None,
                              "area_mm2": None, "rake_depth_mm_u": None, "clearance_depth_mm_u": None,
                              "area_mm2_u": None, "reason": why})
                missing.append(why)
                continue
            d_r, d_c = pair
            secs = [{"z_mm": t.z_mm, "area_mm2": t.removed_area(d_r, d_c),
                     "new_edge_distance_mm": float(np.linalg.norm(t.new_edge(d_r, d_c)))} for t in ts]
            se = _depth_se(ts, name, params)
            area = float(np.mean([s["area_mm2"] for s in secs]))
            teeth.append({"index": i, "rake_depth_mm": d_r, "clearance_depth_mm": d_c, "area_mm2": area,
                          "sections": secs, "corners": [_corner_entry(t) for t in ts]} | se
                         | _depths_u(ts, name, d_r, d_c, area, se, params))
            first_edges.append(secs[0]["new_edge_distance_mm"])
        entry = {"new_diameter_mm": None, "equalised_diameter_mm": None, "teeth": teeth}
        if missing:
            entry["reason"] = "; ".join(missing)
            warnings.append(f"{name}: {entry['reason']}")
        elif first_edges:
            entry["new_diameter_mm"] = 2.0 * max(first_edges)
            entry["equalised_diameter_mm"] = 2.0 * min(first_edges)
        strategies[name] = entry
    return {"reference": reference.source if reference is not None else None,
            "strategies": strategies, "warnings": warnings,
            # the optics' blur at an edge and the smallest chamfer leg the scan tells from a sharp edge
            "resolution": {"edge_blur_mm": blur,
                           "smallest_chamfer_mm": float(np.median([t.corner.min_leg_mm for ts in per_tooth.values()
                                                                   if not isinstance(ts, str) for t in ts
                                                                   if t.corner] or [0.0]))}}


def _depth_se(ts: Sequence[ToothSection], strategy: str, params: WearParams) -> dict:
    """keep_length's clearance depth and keep_diameter's rake depth, 1-sigma from the corner fit
    of the section that sets them: a chamfer's rake-side leg ``a`` sets the first (``a sin beta``),
    its land-side leg ``b`` the second. Null where that corner is sharp or was not fitted, and
    for min_removal, whose pair moves along its frontier with both legs."""
    vary = {"keep_length": "clearance", "keep_diameter": "rake"}.get(strategy)
    if vary is None:
        return {}
    depths = [min_depth([t], vary, 0.0, params) for t in ts]
    k = int(np.argmax([-math.inf if d is None else d for d in depths]))
    c: CornerFit | None = ts[k].corner
    leg_se = None if c is None else (c.a_se_mm if vary == "clearance" else c.b_se_mm)
    return {f"{vary}_depth_se_mm": None if leg_se is None else leg_se * ts[k].sin_beta}


def _depths_u(ts: Sequence[ToothSection], strategy: str, d_r: float, d_c: float, area_mm2: float, se: dict,
              params: WearParams) -> dict:
    """``NAME_u`` of a tooth's pair of depths and its mean removed area (formats.md).

    A depth a strategy fixes at 0 is exact; a solved one carries the corner
    fit's 1-sigma (where :func:`_depth_se` has it) and the method's floor
    ``depth_floor_mm``. The area's is what those depths' uncertainties change
    it by, each moved by its own.
    """
    fixed = {"keep_length": "rake", "keep_diameter": "clearance"}.get(strategy)
    u = {}
    for face in ("rake", "clearance"):
        leg = se.get(f"{face}_depth_se_mm") or 0.0
        u[face] = 0.0 if face == fixed else math.hypot(leg, params.depth_floor_mm)
    da = [_mean_area(ts, d_r + u["rake"], d_c) - area_mm2, _mean_area(ts, d_r, d_c + u["clearance"]) - area_mm2]
    return {"rake_depth_mm_u": u["rake"], "clearance_depth_mm_u": u["clearance"],
            "area_mm2_u": float(math.hypot(*da))}


def _corner_entry(t: ToothSection) -> dict:
    """The fitted worn corner of one section (legs along r_f / c_f, 0 when sharp; a notch's
    bow, negative, or 0 for a chamfer), for the result."""
    c: CornerFit | None = t.corner
    return {"z_mm": t.z_mm} | ({} if c is None else {"a_mm": c.a_mm, "b_mm": c.b_mm, "a_se_mm": c.a_se_mm,
                                                      "b_se_mm": c.b_se_mm, "sag_mm": c.sag_mm,
                                                      "rms_mm": c.rms_mm, "sharp": c.a_mm == 0.0}) | (
        {} if c is None or c.a_read_mm is None else {"a_read_mm": c.a_read_mm, "b_read_mm": c.b_read_mm})
