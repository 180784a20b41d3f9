"""From an organised cloud to every value of ``geometry.md``: sections, teeth, edges, helix.

Flow: coarse sections every ``scan_dz_mm`` find the cutting edges (steep
falls of the radius) and so the fluted zone and the flute count; the teeth are
followed along z from the first section (which fixes their indices); at each
analysed height each tooth's faces are fitted on points gathered from
neighbouring heights carried along that tooth's helix, and extended to the
recovered sharp edge; the helix of each tooth is the least-squares slope of
its recovered edge angle over many heights.
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from scanner.cloud import OrganisedCloud
from scanner.geometry.edges import EdgeParams, ToothFit, fit_tooth, psi_deg
from scanner.geometry.helix import edge_rate, helix_fit, unwrap_to
from scanner.geometry.sections import CloudIndex, Section
from scanner.geometry.teeth import CoarseEdge, Tracks, find_coarse_edges, track_teeth
from scanner.geometry.uncertainty import UncertaintyParams, helix_u_deg, tooth_u, withhold_beyond_floor
from scanner.result_format import TOOTH_KEYS, build_result, section_summary

__all__ = ["GeometryError", "GeometryParams", "SectionFit", "analyse_geometry", "fit_section"]

ANGLE_KEYS = ("rake_deg", "clearance_deg", "wedge_deg")


class GeometryError(ValueError):
    """The cloud cannot be analysed at all (no points, no section possible)."""


@dataclass(frozen=True)
class GeometryParams:
    edge: EdgeParams = EdgeParams()
    uncertainty: UncertaintyParams = UncertaintyParams()
    n_sections: int = 5            # heights chosen over the fluted zone when none are asked
    scan_dz_mm: float = 0.5        # coarse heights: fluted zone, flute count, tracking
    helix_heights: int = 8         # recovered edges used per tooth for the helix (at most)
    carry_steps: float = 8.0       # gather face points over this many laser steps each side, along the helix
    min_carry_mm: float = 0.3
    max_carry_mm: float = 2.0      # wear and tilt vary with z: do not carry further than this
    min_carry_fraction: float = 0.6  # a height with less than this share of the carry on one side gets no angles
    end_margin_mm: float = 3.0     # chosen heights stay this far inside the fluted zone (> max_carry_mm: the
                                   # faces of a height are gathered from up to max_carry_mm around it)
    sharp_mm: float = 0.01         # faces on their lines this close to the corner zone: a sharp edge
    min_cutoff_teeth: int = 5      # sharp two-face edges needed to measure the stripe's cut-off at an edge
    max_disagreement: float = 0.02  # fused points the cameras contradicted each other on, beyond which: warned
                                    # (the trust gate refuses the scan beyond 10 %)
    envelope_blur_mm: float = 0.02  # how far the stripe's blur at an edge pulls the outermost points in
    jump_angle_deg: float = 1.5    # a tooth's angle varying more than this over the sections is warned
    jump_length_mm: float = 0.03   # ... and its edge distance


@dataclass
class SectionFit:
    """One analysed section, for wear: the profile and each tooth's recovered edge and faces."""

    z_mm: float
    profile_xy_mm: np.ndarray          # (N, 2) the section points in polar (theta) order
    teeth: list[ToothFit]
    envelope_diameter_mm: float | None
    closed: bool = True
    warnings: list[str] = field(default_factory=list)


def _modal_count(coarse: dict[float, list[CoarseEdge]]) -> int:
    counts = Counter(len(v) for v in coarse.values() if v)
    if not counts:
        return 0
    top = max(counts.values())
    return max(c for c, k in counts.items() if k == top)


def _fluted_run(heights: list[float], coarse: dict, n: int) -> tuple[float, float] | None:
    """The longest run of consecutive coarse heights that show ``n`` edges."""
    best, cur = None, []
    for z in heights:
        if len(coarse[z]) == n:
            cur.append(z)
            if best is None or len(cur) > len(best):
                best = list(cur)
        else:
            cur = []
    return (best[0], best[-1]) if best else None


class _Analyser:
    def __init__(self, cloud: OrganisedCloud, params: GeometryParams):
        self.p = params
        self.ix = CloudIndex(cloud)
        if self.ix.n_lines < 3 or len(self.ix.xyz) < 10:
            raise GeometryError(f"the cloud has {len(self.ix.xyz)} points on {self.ix.n_lines} laser lines: "
                                "nothing to section")
        self.noise = self.ix.noise_mm()
        if not np.isfinite(self.noise):
            self.noise = 0.005
        self.step_rad = math.radians(self.ix.step_deg) if self.ix.step_deg > 0 else math.radians(1.0)
        self._sections: dict[float, Section] = {}
        self.fluted_mm = self.ix.z_range_mm  # narrowed to the measured fluted zone once it is known

    def section(self, z: float) -> Section:
        if z not in self._sections:
            self._sections[z] = self.ix.section(z)
        return self._sections[z]

    def fit_height(self, z: float, tracks: Tracks, mean_rho: np.ndarray, depth: float,
                   carry_mm: float | None = None) -> tuple[list[ToothFit], float | None]:
        """All teeth at height ``z``; also the measured envelope (outermost points near the edges).

        Face points are carried along each tooth's helix over ``carry_mm``
        each side (default: ``carry_steps`` laser steps' worth, clipped), but
        never from outside the fluted zone, where the flutes run out.
        """
        sec = self.section(z)
        n = tracks.n_teeth
        fits, env = [], []
        for i in range(n):
            rate = tracks.rate_rad_per_mm[i]
            carry = self.p.carry_steps * self.step_rad / abs(rate) if abs(rate) > 1e-9 else self.p.max_carry_mm
            carry = float(np.clip(carry, self.p.min_carry_mm, self.p.max_carry_mm)) if carry_mm is None else carry_mm
            lo, hi = self.fluted_mm
            q, key, dz = self.ix.gather(z, max(z - carry, min(lo, z)), min(z + carry, max(hi, z)), rate)
            e = tracks.edges.get((z, i))
            if e is None:
                phi = tracks.predict_rad(i, z)
                e0 = mean_rho[i] * np.array([math.cos(phi), math.sin(phi)])
            else:
                e0 = e.xy_mm
            pitch_arc = mean_rho[i] * 2 * math.pi / n
            reach_c = min(0.35 * pitch_arc, 3.0)
            reach_r = min(0.6 * depth, 0.35 * pitch_arc, 3.0)
            near = np.linalg.norm(q - e0, axis=1) <= 1.2 * max(reach_c, reach_r)
            tf = fit_tooth(q[near], key[near], e0, reach_c, reach_r, self.noise, self.ix.spacing_mm, index=i,
                           params=self.p.edge, dz_mm=dz[near])
            short = min(z - lo, hi - z)
            if short < self.p.min_carry_fraction * carry and any(tf.values[k] is not None for k in ANGLE_KEYS):
                # Gathered mostly from one side: 1 mm from the zone's end (half the
                # carry) that biased rakes by 0.7-2.7 deg on bench tools. The edge
                # (~20 um) stays.
                tf.values.update({k: None for k in ANGLE_KEYS})
                tf.reasons.append(f"faces gathered mostly from one side ({max(short, 0.0):.2f} mm from the end of the "
                                  f"fluted zone, {carry:.2f} mm carried): rake, clearance and wedge not reported")
            fits.append(tf)
            # The rotating envelope: a sharp edge (both faces on their lines up to
            # the corner zone) is the profile's outermost point; otherwise the
            # outermost measured points -- which the stripe's blur at an edge
            # pulls in by up to envelope_blur_mm -- but never beyond the edge.
            edge = tf.values["edge_distance_mm"]
            if edge is not None and tf.rake is not None and tf.clearance is not None and tf.worn_mm < self.p.sharp_mm:
                env.append(edge)
            elif near.any():
                top = float(np.median(np.sort(np.hypot(*q[near].T))[-5:]))
                env.append(top if edge is None else min(edge, top + self.p.envelope_blur_mm))
        if not env and len(sec):
            env.append(float(np.median(np.sort(sec.rho_mm)[-5:])))
        return fits, (2 * max(env) if env else None)


def _tooth_entry(tf: ToothFit, params: GeometryParams) -> tuple[dict, list[str]]:
    """A section's tooth entry with its uncertainties, and why a value is withheld (beyond the floor)."""
    d = {"index": tf.index, **{k: tf.values.get(k) for k in TOOTH_KEYS}}
    d.update(tooth_u(tf, d, params.edge.bin_mm, params.uncertainty))
    withheld = withhold_beyond_floor(d, params.uncertainty)
    d["n_rake_points"], d["n_clearance_points"] = tf.n_rake_points, tf.n_clearance_points
    return d, withheld


def analyse_geometry(cloud: OrganisedCloud, z_list_mm: list[float] | None = None,
                     params: GeometryParams = GeometryParams(),
                     progress: Callable[[str, float], None] | None = None) -> tuple[dict, list[SectionFit]]:
    """The regrind-result/1 document (``stock_removal`` null) and one :class:`SectionFit` per section.

    ``z_list_mm`` are the section heights in the order asked (None: chosen
    over the measured fluted zone). Values the data does not hold are null,
    with a warning that says why.
    """
    say = progress or (lambda stage, frac: None)
    t_start = time.perf_counter()
    an = _Analyser(cloud, params)
    ix, warnings = an.ix, []
    z0, z1 = ix.z_range_mm
    if not ix.closed:
        warnings.append(f"the scan covers {ix.turn_deg + ix.step_deg:.0f} deg, less than a full turn: "
                        "teeth outside it are not measured and the flute count may be short")
    fusion = cloud.stats.get("fusion") or {}
    seen = sum(fusion.get(k, 0) for k in ("averaged", "single", "disagreed"))
    if seen and fusion.get("disagreed", 0) > params.max_disagreement * seen:
        # the contradicted points are gone, but whatever made them (reflections)
        # may have left points only one camera saw: values rest on fewer checks
        warnings.append(f"the cameras contradict each other on {100 * fusion['disagreed'] / seen:.0f} % of the "
                        "points (reflections?): those are dropped, single-camera points are not cross-checked")
    dz = params.scan_dz_mm
    heights = [float(z) for z in np.arange(z0 + 0.5 * dz, z1, dz)] or [0.5 * (z0 + z1)]
    coarse = {z: find_coarse_edges(an.section(z)) for z in heights}
    say("section", 0.2)
    n = _modal_count(coarse)
    run = _fluted_run(heights, coarse, n) if n else None
    # Points are never carried from beyond the fluted zone: the outermost heights
    # that show every tooth (on a partial turn, any). Not past them: within the
    # next coarse step the flutes may run out, and the shank's points carried
    # along the helix would stand above a tooth's edge (the paper tool's first
    # section 0.3 mm inside the zone read rake -88 deg).
    edged = [z for z in heights if coarse[z]]
    zone = (run if ix.closed else (min(edged), max(edged))) if run is not None and edged else None
    if zone is not None:
        an.fluted_mm = (max(z0, zone[0]), min(z1, zone[1]))
    if z_list_mm is None:
        if run is None:
            lo, hi = z0 + params.end_margin_mm, z1 - params.end_margin_mm
            if hi <= lo:
                lo = hi = 0.5 * (z0 + z1)
        else:
            lo, hi = run[0] + params.end_margin_mm, run[1] - params.end_margin_mm
            if hi <= lo:
                lo = hi = 0.5 * (run[0] + run[1])
        z_list = [float(z) for z in np.linspace(lo, hi, params.n_sections)] if hi > lo else [float(lo)]
    else:
        z_list = [float(z) for z in z_list_mm]
    if not z_list:
        raise GeometryError("no section heights to analyse")
    inside = [z for z in z_list if z0 <= z <= z1]
    for z in z_list:
        if z not in inside:
            warnings.append(f"section z={z:g} mm is outside the scanned length [{z0:.2f}, {z1:.2f}] mm: no values")
    for z in inside:
        if z not in coarse:
            coarse[z] = find_coarse_edges(an.section(z))
    if n == 0:
        warnings.append("no teeth found: no cutting edge (steep fall of the profile) in any section; "
                        "a plain cylinder or not a fluted tool")
    ref = next((z for z in inside if n and len(coarse[z]) == n), None)
    if n and ref is None:
        warnings.append(f"no requested section shows all {n} teeth: teeth not measured")
    t_sections = time.perf_counter()
    tracks = track_teeth({z: coarse[z] for z in coarse if len(coarse[z]) <= n or z == ref}, ref, n) if ref is not None else None
    fits_out: list[SectionFit] = []
    sections_doc: list[dict] = []
    helix_by_tooth: dict[int, float | None] = {}
    helix_u: dict[int, float | None] = {}
    if tracks is not None:
        rhos = [[e.rho_mm for (zz, i), e in tracks.edges.items() if i == k] for k in range(n)]
        mean_rho = np.array([np.median(r) for r in rhos])
        depth = float(np.median([np.ptp(an.section(z).rho_mm) for z in inside if len(an.section(z))] or [1.0]))
        # Heights for the helix: many between the sections (or over the fluted zone).
        span = (min(inside), max(inside))
        if run is not None and span[1] - span[0] < 4 * dz:
            span = (run[0], run[1])
        hz = [z for z in heights if span[0] <= z <= span[1] and len(coarse[z]) == n]
        if len(hz) > params.helix_heights:
            hz = [hz[int(round(k))] for k in np.linspace(0, len(hz) - 1, params.helix_heights)]
        # Pass 1: the coarse edges give each tooth's helix rate to a few per cent
        # only, too little to carry points far; recovered edges carried little
        # give it precisely.
        first_pass = {z: an.fit_height(z, tracks, mean_rho, depth, params.min_carry_mm)[0] for z in hz}
        _refine_rates(tracks, first_pass)
        say("fit", 0.4)
        per_z: dict[float, list[ToothFit]] = {}
        env: dict[float, float | None] = {}
        todo = sorted(set(hz) | set(inside))
        for j, z in enumerate(todo):
            per_z[z], env[z] = an.fit_height(z, tracks, mean_rho, depth)
            say("fit", 0.4 + 0.5 * (j + 1) / len(todo))
        trim_px = cloud.stats.get("line_end_trim_px")
        warnings += _extend_one_face_edges([tf for fl in per_z.values() for tf in fl], params, tracks.rate_rad_per_mm,
                                           None if trim_px is None or not np.isfinite(ix.spacing_mm)
                                           else trim_px * ix.spacing_mm)
        # Indices by increasing recovered edge angle at the first section (the contract).
        key = [(tf.values["edge_angle_deg"] if tf.values["edge_angle_deg"] is not None
                else math.degrees(tracks.predict_rad(tf.index, ref))) for tf in per_z[ref]]
        perm = {old: new for new, old in enumerate(np.argsort(key))}
        samples = _edge_samples({z: per_z[z] for z in todo})
        for i in range(n):
            old = int(np.argsort(key)[i])
            s = samples.get(old, [])  # a tooth may have no recovered edge at any height
            if len({zz for zz, _, _ in s}) < 2:
                helix_by_tooth[i] = None
                warnings.append(f"tooth {i}: helix not measurable (recovered edge at fewer than two heights)")
                continue
            z_, phi_, r_ = (np.array(a) for a in zip(*s))
            pred = np.array([tracks.phi0_rad[old] + tracks.rate_rad_per_mm[old] * (zz - tracks.z_ref_mm) for zz in z_])
            lam, rate, rate_se, radius = helix_fit(z_, unwrap_to(phi_, pred), r_)
            helix_by_tooth[i], helix_u[i] = lam, helix_u_deg(rate, rate_se, radius, params.uncertainty)
        for fl in per_z.values():
            for tf in fl:
                tf.index = perm[tf.index]
            fl.sort(key=lambda t: t.index)
        say("helix", 0.95)
        for z in inside:
            for tf in per_z[z]:
                for r in tf.reasons:
                    warnings.append(f"section z={z:g} mm, tooth {tf.index}: {r}")
    for z in z_list:
        if tracks is not None and z in inside:
            tfs = per_z[z]
            teeth = []
            for tf in tfs:
                entry, withheld = _tooth_entry(tf, params)
                teeth.append(entry)
                warnings += [f"section z={z:g} mm, tooth {tf.index}: {w}" for w in withheld]
            sec = an.section(z)
            sections_doc.append(section_summary(z, teeth, env[z], _envelope_u(teeth, env[z], params)))
            fits_out.append(SectionFit(z, sec.xy_mm, tfs, env[z], sec.closed))
        else:
            sec = an.section(z) if z in inside else None
            e = 2 * float(np.median(np.sort(sec.rho_mm)[-5:])) if sec is not None and len(sec) else None
            sections_doc.append(section_summary(z, [], e, None if e is None else
                                                2 * params.uncertainty.envelope_points_mm))
            fits_out.append(SectionFit(z, sec.xy_mm if sec is not None else np.zeros((0, 2)), [], e,
                                       sec.closed if sec is not None else False))
    warnings += _consistency(sections_doc, params)
    if len(inside) < 1:
        warnings.append("no requested section lies in the scanned length: nothing measured")
    doc = build_result(sections_doc, helix_by_tooth, warnings, None, helix_u_deg=helix_u,
                       analysis={"noise_mm": an.noise, "step_deg": ix.step_deg, "turn_deg": ix.turn_deg,
                                 "scanned_z_mm": [z0, z1], "fluted_zone_mm": list(run) if run else None,
                                 "timing_s": {"section": t_sections - t_start,
                                              "fit": time.perf_counter() - t_sections}})
    say("done", 1.0)
    return doc, fits_out


def fit_section(cloud: OrganisedCloud, z_mm: float, params: GeometryParams = GeometryParams()) -> SectionFit:
    """The one section at ``z_mm``, teeth recovered (the teeth's helix rates still come from the whole cloud)."""
    return analyse_geometry(cloud, [z_mm], params)[1][0]


def _envelope_u(teeth: list[dict], envelope_mm: float | None, params: GeometryParams) -> float | None:
    """1 sigma of the envelope diameter: twice its outermost edge's radial uncertainty when a sharp
    edge set it (``teeth``: the section's entries), else twice the outermost points' (pulled in by up
    to ``envelope_blur_mm``)."""
    if envelope_mm is None:
        return None
    for t in teeth:
        d = t["edge_distance_mm"]
        if d is not None and abs(2 * d - envelope_mm) < 1e-9 and t["edge_distance_mm_u"] is not None:
            return 2 * t["edge_distance_mm_u"]
    return 2 * params.uncertainty.envelope_points_mm


def _edge_samples(fits_by_z: dict[float, list[ToothFit]]) -> dict[int, list[tuple[float, float, float]]]:
    """Per tooth: (z, edge angle rad, edge distance) of every recovered edge."""
    out: dict[int, list] = {}
    for z, tfs in fits_by_z.items():
        for tf in tfs:
            if tf.edge_xy_mm is not None:
                out.setdefault(tf.index, []).append((z, math.atan2(tf.edge_xy_mm[1], tf.edge_xy_mm[0]),
                                                     float(np.hypot(*tf.edge_xy_mm))))
    return out


def _extend_one_face_edges(fits: list[ToothFit], params: GeometryParams, rates: np.ndarray | None = None,
                           line_trim_mm: float | None = None) -> list[str]:
    """Edges whose rake face is not seen moved from the outermost point onto the sharp edge (in place).

    The stripe is cut off and blurred next to an edge, so the outermost
    measured point falls short of it along the clearance face. Measured, where
    the scan has sharp teeth whose faces are both seen: outermost point to
    recovered edge, median. Else from how the line method trims a line's end
    (``line_trim_mm``: its trim times the point spacing along the line): where a
    line ends at a helical edge, the edge's phase turns ``rate`` per mm of
    height, so the trimmed end leaves the last ``R |rate| trim`` of the face
    unlit (docs/geometry.md, "One-face edges"); on straight flutes nothing is
    trimmed that way, and the edge stays at the outermost point. ``rates``:
    the helix rate per tooth index (rad/mm).
    """
    sharp = [float((tf.outermost_xy_mm - tf.edge_xy_mm) @ tf.clearance_dir) for tf in fits
             if tf.values["rake_deg"] is not None and tf.values["clearance_deg"] is not None
             and tf.outermost_xy_mm is not None and tf.worn_mm < params.sharp_mm]
    one_face = [tf for tf in fits if tf.rake is None and tf.clearance is not None and tf.outermost_xy_mm is not None]
    if not one_face:
        return []
    if len(sharp) >= params.min_cutoff_teeth:
        cut = float(np.median(sharp))
        spread = float(np.percentile(sharp, 90) - np.percentile(sharp, 10))
        if cut < 0 or spread > max(cut, 2 * params.envelope_blur_mm):
            return [f"{len(one_face)} edge(s) whose rake face is not seen are taken at the outermost measured point: "
                    f"the stripe's cut-off at the edge is not consistent over the {len(sharp)} sharp edges "
                    f"(median {1000 * cut:.0f} um, 10-90 % spread {1000 * spread:.0f} um)"]
        for tf in one_face:
            _move_edge(tf, cut, 0.5 * spread, f"the stripe's cut-off, median of {len(sharp)} sharp edges")
        return []
    if line_trim_mm is None or rates is None:
        return [f"{len(one_face)} edge(s) whose rake face is not seen are taken at the outermost measured point, "
                f"short of the edge by the stripe's cut-off there (not measurable on this scan: {len(sharp)} sharp "
                f"two-face edge(s), at least {params.min_cutoff_teeth} needed)"]
    for tf in one_face:
        cut = float(np.linalg.norm(tf.outermost_xy_mm)) * abs(float(rates[tf.index])) * line_trim_mm
        if cut > 0:
            # a quarter of the trim either way: where a centre falls between pixels
            _move_edge(tf, cut, 0.25 * cut + params.envelope_blur_mm,
                       f"the line ends' trim, {1000 * line_trim_mm:.0f} um in height along the helix")
    return []


def _move_edge(tf: ToothFit, cut_mm: float, spread_mm: float, why: str) -> None:
    e = tf.outermost_xy_mm - cut_mm * tf.clearance_dir
    tf.edge_xy_mm = e
    tf.values["edge_angle_deg"] = float(np.degrees(np.arctan2(e[1], e[0])) % 360.0)
    tf.values["edge_distance_mm"] = float(np.hypot(*e))
    if tf.values.get("clearance_deg") is not None:
        # the clearance angle is the face's direction at the edge: measured now where the edge is
        tf.values["clearance_deg"] = psi_deg(tf.clearance_dir, e)
    tf.edge_spread_mm = spread_mm
    tf.reasons = [r for r in tf.reasons if not r.startswith("edge taken where")]
    tf.reasons.append(f"edge placed {1000 * cut_mm:.0f} um beyond the outermost point along the clearance face "
                      f"({why}; +-{1000 * spread_mm:.0f} um)")


def _refine_rates(tracks: Tracks, fits_by_z: dict[float, list[ToothFit]]) -> None:
    """Each tooth's edge-angle model refitted on its recovered edges (in place)."""
    for i, s in _edge_samples(fits_by_z).items():
        z, phi, _ = (np.array(a) for a in zip(*s))
        pred = tracks.phi0_rad[i] + tracks.rate_rad_per_mm[i] * (z - tracks.z_ref_mm)
        line = edge_rate(z, unwrap_to(phi, pred))
        if line is None:
            continue
        rate, _, keep = line
        phi_u = unwrap_to(phi, pred)[keep]
        tracks.phi0_rad[i] = float(np.mean(phi_u - rate * (z[keep] - tracks.z_ref_mm))) % (2 * np.pi)
        tracks.rate_rad_per_mm[i] = rate


def _consistency(sections: list[dict], params: GeometryParams) -> list[str]:
    """A tooth whose values jump between sections (a chip, wear) is named with the heights."""
    out = []
    by_tooth: dict[int, list[tuple[float, dict]]] = {}
    for s in sections:
        for t in s["teeth"]:
            by_tooth.setdefault(t["index"], []).append((s["z_mm"], t))
    for i, entries in sorted(by_tooth.items()):
        for k in (*ANGLE_KEYS, "edge_distance_mm"):
            vals = [(z, t[k]) for z, t in entries if t.get(k) is not None]
            if len(vals) < 2:
                continue
            med = float(np.median([v for _, v in vals]))
            lim = params.jump_length_mm if k.endswith("_mm") else params.jump_angle_deg
            off = [(z, v) for z, v in vals if abs(v - med) > lim]
            if off:
                where = ", ".join(f"z={z:g} mm ({v:.3f})" for z, v in off)
                out.append(f"tooth {i}: {k} departs from its median {med:.3f} at {where}: chip or wear?")
    return out
