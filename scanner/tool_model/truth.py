"""Ground truth: what a perfect analysis reports for a tool (``regrind-result/1``).

Every value of geometry.md is computed from the exact geometry, not measured:
the sharp edge ``E`` of a tooth (for a worn tooth the recovered sharp edge, the
intersection of the unworn faces) and the face directions are the model's own
lines carried into the TOOL-frame section (runout and helix included) by
:meth:`EndMill.place_in_section`. For tests and benchmarks only; the analysis
never sees it.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar

from ..result_format import build_result, section_summary
from .model import EndMill, _halfplane_clip, section_mm
from .profile import rot2, signed_area, worn_corner

__all__ = ["truth", "truth_stock_removal", "tooth_values", "result_index", "edge_frames"]

_DIR_STEP_MM = 1e-4   # face directions from points this far along the (very nearly straight) section curves
_HELIX_STEP_MM = 1e-3


def edge_frames(tool: EndMill, z_mm: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per model tooth: ``(E, r_f, c_f)`` in the TOOL-frame section at ``z_mm``."""
    out = []
    for tf in tool.frames:
        base = np.array([tf.edge_xy_mm, tf.edge_xy_mm + _DIR_STEP_MM * tf.rake_dir,
                         tf.edge_xy_mm + _DIR_STEP_MM * tf.clearance_dir])
        xy, _ = tool.place_in_section(base, z_mm)
        r_f, c_f = xy[1] - xy[0], xy[2] - xy[0]
        out.append((xy[0], r_f / np.linalg.norm(r_f), c_f / np.linalg.norm(c_f)))
    return out


def tooth_values(edge: np.ndarray, r_f: np.ndarray, c_f: np.ndarray) -> dict:
    """geometry.md's per-tooth values of a corner ``E`` with face directions ``r_f``, ``c_f``."""
    dist = float(np.linalg.norm(edge))
    e_r = edge / dist
    e_t = np.array([-e_r[1], e_r[0]])
    return {"edge_angle_deg": math.degrees(math.atan2(edge[1], edge[0])) % 360.0,
            "edge_distance_mm": dist,
            "rake_deg": math.degrees(math.atan2(-r_f @ e_t, -r_f @ e_r)),
            "clearance_deg": math.degrees(math.atan2(-c_f @ e_r, -c_f @ e_t)),
            "wedge_deg": math.degrees(math.acos(float(np.clip(r_f @ c_f, -1.0, 1.0))))}


def _in_fluted(tool: EndMill, z_mm: float) -> bool:
    z0, z1 = tool.fluted_zone_mm
    return tool.flutes > 0 and z0 <= z_mm <= z1


def result_index(tool: EndMill, z_first_mm: float) -> list[int]:
    """Result index of each model tooth: teeth count in increasing edge angle at the first section."""
    angles = [tooth_values(*e)["edge_angle_deg"] for e in edge_frames(tool, z_first_mm)]
    order = np.argsort(angles, kind="stable")
    index = [0] * tool.flutes
    for rank, j in enumerate(order):
        index[int(j)] = rank
    return index


def _helix_deg(tool: EndMill, z_mm: float) -> list[float]:
    """Local helix of every model tooth: ``tan(lambda) = |E| dphi_E/dz`` (central difference)."""
    lo, mid, hi = (edge_frames(tool, z_mm + dz) for dz in (-_HELIX_STEP_MM, 0.0, _HELIX_STEP_MM))
    out = []
    for (e0, _, _), (e1, _, _), (e2, _, _) in zip(lo, mid, hi):
        dphi = math.remainder(math.atan2(e2[1], e2[0]) - math.atan2(e0[1], e0[0]), 2 * math.pi)
        out.append(math.degrees(math.atan(np.linalg.norm(e1) * dphi / (2 * _HELIX_STEP_MM))))
    return out


def truth(tool: EndMill, z_list_mm) -> dict:
    """The exact ``regrind-result/1`` document of ``tool`` at TOOL-frame heights ``z_list_mm``.

    Sections outside the fluted zone carry no teeth. A tooth's ``helix_deg`` is the
    median over the fluted sections of its local helix (with runout it varies
    along z). ``envelope_diameter_mm`` is twice the largest vertex radius of the
    actual (worn) section polygon. ``stock_removal`` is null, as in an analysis
    without a reference; :func:`truth_stock_removal` gives the block.
    """
    z_list = [float(z) for z in z_list_mm]
    fluted = [z for z in z_list if _in_fluted(tool, z)]
    index = result_index(tool, fluted[0]) if fluted else []
    sections, helix = [], {}
    for z in z_list:
        poly = section_mm(tool, z)
        envelope = 2.0 * float(np.hypot(*poly.T).max()) if len(poly) else None
        teeth = []
        if _in_fluted(tool, z):
            for j, (e, r_f, c_f) in enumerate(edge_frames(tool, z)):
                teeth.append({"index": index[j], **tooth_values(e, r_f, c_f)})
            for j, lam in enumerate(_helix_deg(tool, z)):
                helix.setdefault(index[j], []).append(lam)
        sections.append(section_summary(z, teeth, envelope))
    return build_result(sections, {i: float(np.median(v)) for i, v in helix.items()},
                        source=f"tool model truth: {tool.name}")


# ----- stock removal ------------------------------------------------------------------------------

def _window_area(poly: np.ndarray, tf, apex: np.ndarray) -> float:
    """Area of the worn polygon inside the tooth's window and inside the wedge at ``apex``.

    The window: the sharp wedge at ``E`` between the rake face and the land, up to
    the normal of the rake face at the flute start ``F`` and the normal of the land
    through the heel ``H`` (``(p - E).c_f <= (H - E).c_f``; the wear package's
    convention). The wedge at ``apex`` has faces parallel to the unworn ones (the
    reground tooth).
    """
    e, r_f, c_f = tf.edge_xy_mm, tf.rake_dir, tf.clearance_dir
    n_rake = np.array([-r_f[1], r_f[0]])     # left normal of r_f: into the body, which lies towards c_f
    n_rake *= np.sign(n_rake @ c_f)
    n_land = np.array([-c_f[1], c_f[0]])
    n_land *= np.sign(n_land @ r_f)
    clipped = poly
    for point, inward in ((e, n_rake), (e, n_land), (apex, n_rake), (apex, n_land)):
        if len(clipped):
            clipped = _halfplane_clip(clipped, -(clipped - point) @ inward)
    for point, outward in ((tf.rake_end_xy_mm, r_f), (e + ((tf.heel_xy_mm - e) @ c_f) * c_f, c_f)):
        if len(clipped):
            clipped = _halfplane_clip(clipped, (clipped - point) @ outward)
    return signed_area(clipped) if len(clipped) >= 3 else 0.0


def _frontier_distance(tf, wears: list, direction: np.ndarray) -> float:
    """How far from ``E`` along ``direction`` (inside the wedge) the wear of every section is cleared."""
    e = tf.edge_xy_mm
    best = 0.0
    for w in wears:
        chain = worn_corner(tf, w)
        for p0, p1 in zip(chain[:-1], chain[1:]):
            m = np.column_stack([direction, p0 - p1])
            if abs(np.linalg.det(m)) < 1e-15:
                continue
            rho, s = np.linalg.solve(m, p0 - e)
            if -1e-12 <= s <= 1 + 1e-12 and rho > best:
                best = float(rho)
    return best


def truth_stock_removal(tool: EndMill, z_list_mm) -> dict | None:
    """The exact ``stock_removal`` block for the tool against its own unworn faces.

    The reference is the model's sharp geometry, so the regrind offsets are exact:
    a new edge ``E' = E + u r_f + v c_f`` has ``clearance_depth = u sin(beta)``
    and ``rake_depth = v sin(beta)``; it clears the wear of every analysed
    section when it lies on or beyond each section's worn corner. keep_length
    puts ``E'`` on the rake face (a chamfer ``a``: ``a sin(beta)``), keep_diameter
    on the land (``b sin(beta)``), min_removal minimises the mean removed area
    along the frontier of the worn corners. Areas are shoelace areas of the
    polygons clipped to the window (see ``_window_area``), averaged over the
    sections, in the tool's own frame (a tilt changes them by O(tilt^2)).
    ``None`` when no section lies in the fluted zone.
    """
    z_list = [float(z) for z in z_list_mm if _in_fluted(tool, float(z))]
    if not z_list:
        return None
    index = result_index(tool, z_list[0])
    strategies = {name: [] for name in ("keep_length", "keep_diameter", "min_removal")}
    new_edges = {name: [] for name in strategies}
    for j, tf in enumerate(tool.frames):
        z_own = [float(tool.place_in_section(tf.edge_xy_mm[None, :], z)[1][0]) for z in z_list]
        wears = [tool.wear_at(j, z) for z in z_own]
        polys = [tool.profile_own_mm(z) for z in z_own]
        beta = tf.wedge_rad

        def direction(psi):   # psi = 0: along c_f (keep_diameter); psi = beta: along r_f (keep_length)
            return rot2(-psi) @ tf.clearance_dir

        def new_edge(psi):
            return tf.edge_xy_mm + _frontier_distance(tf, [w for w in wears if w], direction(psi)) * direction(psi)

        window = [_window_area(p, tf, tf.edge_xy_mm) for p in polys]

        def mean_area(psi):
            apex = new_edge(psi)
            return float(np.mean([w - _window_area(p, tf, apex) for w, p in zip(window, polys)]))

        grid = np.linspace(0.0, beta, 46)
        areas = [mean_area(psi) for psi in grid]
        k = int(np.argmin(areas))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        best = minimize_scalar(mean_area, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
        psi_min = best.x if best.fun < areas[k] else grid[k]
        for name, psi in (("keep_length", beta), ("keep_diameter", 0.0), ("min_removal", psi_min)):
            rho = _frontier_distance(tf, [w for w in wears if w], direction(psi))
            # E' = E + rho dir(psi): oblique parts u = rho sin(psi)/sin(beta) along r_f and
            # v = rho sin(beta - psi)/sin(beta) along c_f; depths are those times sin(beta)
            strategies[name].append({"index": index[j], "rake_depth_mm": rho * math.sin(beta - psi),
                                     "clearance_depth_mm": rho * math.sin(psi),
                                     "area_mm2": mean_area(psi)})
            apex = tf.edge_xy_mm + rho * direction(psi)
            new_edges[name].append(float(np.linalg.norm(tool.place_in_section(apex[None, :], z_list[0])[0][0])))
    return {"reference": f"tool model {tool.name}: its unworn faces (exact)",
            "strategies": {name: {"new_diameter_mm": 2.0 * max(new_edges[name]),
                                  "equalised_diameter_mm": 2.0 * min(new_edges[name]),
                                  "teeth": sorted(teeth, key=lambda t: t["index"])}
                           for name, teeth in strategies.items()}}
