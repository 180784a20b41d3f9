"""Ray casting against a signed distance field: first hits, normals, shadow rays.

Pure numpy over arrays of rays; the solid is given by its SDF (mm, < 0 inside)
and a Lipschitz bound ``L`` on the SDF's gradient, so that ``sdf / L`` never
exceeds the true distance to the surface (sphere tracing never overshoots).
Written by hand because no library traces an arbitrary vectorised SDF; the
method is the classic one (Hart 1996, "Sphere tracing").
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np

__all__ = ["Surface", "cylinder_span", "first_hit", "normals", "unblocked"]

#: Smallest sphere-tracing step (mm). Near the surface the step is forced to at
#: least this, so a ray crosses the surface within one step and the crossing is
#: bracketed; only features thinner than this can be skipped (none on a tool).
MIN_STEP_MM = 4e-3
#: Bisection stops when the bracket is narrower than this (mm): 0.1 um.
HIT_TOL_MM = 1e-4
_MAX_STEPS = 300
_CRAWL_STEPS = 25
OMEGA = 1.6


@dataclass(frozen=True)
class Surface:
    """What the ray caster needs of a solid, in the tool frame.

    ``sdf(p_mm (N, 3)) -> (N,) mm`` (negative inside), ``lipschitz`` its
    gradient bound, and a bounding cylinder about the z axis: radius
    ``r_max_mm`` over ``z_min_mm .. z_max_mm``.
    """

    sdf: Callable[[np.ndarray], np.ndarray]
    lipschitz: float
    r_max_mm: float
    z_min_mm: float
    z_max_mm: float

    @classmethod
    def of_tool(cls, tool) -> "Surface":
        """The surface of a :mod:`scanner.tool_model` end mill."""
        from scanner.tool_model import signed_distance_mm

        r_max, z_min, z_max = tool.bounds_mm
        return cls(partial(signed_distance_mm, tool), float(tool.lipschitz),
                   float(r_max), float(z_min), float(z_max))


def cylinder_span(surface: Surface, origins: np.ndarray, dirs: np.ndarray,
                  margin_mm: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters ``(t_in, t_out)`` where rays cross the bounding cylinder.

    ``origins`` (3,) or (N, 3), ``dirs`` (N, 3) unit. Rays that miss get
    ``t_in > t_out``. ``t_in`` is clipped at 0 (origin inside the cylinder).
    """
    o = np.broadcast_to(origins, dirs.shape)
    r = surface.r_max_mm + margin_mm
    # radial: |o_xy + t d_xy|^2 = r^2
    a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
    b = 2 * (o[:, 0] * dirs[:, 0] + o[:, 1] * dirs[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        t0 = np.where(a > 1e-15, (-b - sq) / (2 * a), -np.inf)
        t1 = np.where(a > 1e-15, (-b + sq) / (2 * a), np.inf)
        # ray parallel to the axis: inside the radius or not at all
        parallel_out = (a <= 1e-15) & (c > 0)
        t0 = np.where((disc < 0) | parallel_out, np.inf, t0)
        t1 = np.where((disc < 0) | parallel_out, -np.inf, t1)
        z0, z1 = surface.z_min_mm - margin_mm, surface.z_max_mm + margin_mm
        tz0 = (z0 - o[:, 2]) / dirs[:, 2]
        tz1 = (z1 - o[:, 2]) / dirs[:, 2]
    flat = np.abs(dirs[:, 2]) < 1e-15
    inside_z = (o[:, 2] >= z0) & (o[:, 2] <= z1)
    tz_lo = np.where(flat, np.where(inside_z, -np.inf, np.inf), np.minimum(tz0, tz1))
    tz_hi = np.where(flat, np.where(inside_z, np.inf, -np.inf), np.maximum(tz0, tz1))
    t_in = np.maximum(np.maximum(t0, tz_lo), 0.0)
    t_out = np.minimum(t1, tz_hi)
    return t_in, t_out


def first_hit(surface: Surface, origins: np.ndarray, dirs: np.ndarray, t_in: np.ndarray,
              t_out: np.ndarray, clear_mm: float | None = None):
    """Ray parameter of the first entry into the solid in ``[t_in, t_out]``.

    Sphere tracing (step ``max(sdf / L, MIN_STEP_MM)``, the minimum growing
    for rays still running after every 25 steps) until a step lands inside,
    then a bracketed search of that last step to ``HIT_TOL_MM``. Returns ``t``
    (N,), ``inf`` where the ray leaves the span without a hit. A ray still
    grazing the surface after the step budget counts as a hit where it is
    (it runs tangent within microns of the surface).

    With ``clear_mm`` (the largest distance of a neighbouring ray from this
    one), also returns ``t_clear`` (N,): up to there every empty ball the
    tracer stepped through had a radius >= 2 ``clear_mm``, so a neighbouring
    ray from the same origin is free of the solid up to the same ``t`` and
    may start tracing there (the sub-pixel rays of a pixel start where the
    pixel's centre ray left open space).
    """
    n = len(dirs)
    o_all = np.broadcast_to(origins, dirs.shape)
    result = np.full(n, np.inf)
    lo, hi, f_lo, f_hi = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    bracketed = np.zeros(n, bool)
    t = np.asarray(t_in, float).copy()
    t_clear = np.zeros(n)  # only balls the tracer visited vouch for open space
    clear = np.zeros(n, bool) if clear_mm is None else np.ones(n, bool)
    # over-relaxed steps (Keinert et al. 2014, "Enhanced sphere tracing"): step OMEGA * d while
    # consecutive empty balls overlap, else step back and go on plainly; ~1.6x fewer steps
    # where rays run along a face
    relax = np.ones(n, bool)
    prev_t = t.copy()
    prev_d = np.zeros(n)
    idx = np.flatnonzero(t < t_out)
    L = surface.lipschitz
    for it in range(_MAX_STEPS):
        if idx.size == 0:
            break
        # the few rays still running after many steps run along a face within microns of it:
        # let their forced step grow (the crossing stays bracketed) rather than crawl
        min_step = MIN_STEP_MM * (1 + it // _CRAWL_STEPS)
        p = o_all[idx] + t[idx, None] * dirs[idx]
        dist = surface.sdf(p) / L
        gap = relax[idx] & (prev_d[idx] + dist < t[idx] - prev_t[idx])
        if gap.any():  # the relaxed step left a gap between the balls: back to the plain step
            j = idx[gap]
            t[j] = prev_t[j] + prev_d[j]
            relax[j] = False
        inside = ~gap & (dist < 0)
        if inside.any():  # crossed during the last (forced) step, or started inside
            j = idx[inside]
            bracketed[j] = True
            hi[j], f_hi[j] = t[j], dist[inside]
            lo[j], f_lo[j] = prev_t[j], prev_d[j]
        go = ~gap & ~inside
        retry = idx[gap]
        idx, dist = idx[go], dist[go]
        if clear_mm is not None:
            c = clear[idx]
            still = c & (dist >= 2 * clear_mm)
            k = idx[still]
            t_clear[k] = t[k] + np.sqrt(dist[still] ** 2 - clear_mm ** 2)
            clear[idx[c & ~still]] = False
        step = np.where(relax[idx], np.minimum(OMEGA * dist, np.maximum(t_out[idx] - t[idx], dist)), dist)
        prev_t[idx] = t[idx]
        prev_d[idx] = dist
        t[idx] += np.maximum(step, min_step)
        idx = np.concatenate([idx[t[idx] <= t_out[idx]], retry])
    result[idx] = t[idx]  # step budget exhausted: grazing
    j = np.flatnonzero(bracketed)
    if j.size:
        # bracketed secant (Illinois variant of regula falsi): bisection's guarantee, ~3 steps
        a, b, fa, fb = lo[j], hi[j], f_lo[j], f_hi[j]
        side = np.zeros(len(j), np.int8)  # which end moved last: -1 a, +1 b
        wide = np.flatnonzero(b - a > HIT_TOL_MM)
        while wide.size:
            aw, bw, faw, fbw = a[wide], b[wide], fa[wide], fb[wide]
            m = np.where(faw > fbw, bw - fbw * (bw - aw) / (fbw - faw), 0.5 * (aw + bw))
            m = np.clip(m, aw + 0.25 * HIT_TOL_MM, bw - 0.25 * HIT_TOL_MM)
            fm = surface.sdf(o_all[j[wide]] + m[:, None] * dirs[j[wide]]) / L
            ins = fm < 0
            stuck_a = ins & (side[wide] == 1)    # b moves again: halve a's weight
            stuck_b = ~ins & (side[wide] == -1)  # a moves again: halve b's weight
            fa[wide] = np.where(ins, np.where(stuck_a, 0.5 * faw, faw), fm)
            fb[wide] = np.where(ins, fm, np.where(stuck_b, 0.5 * fbw, fbw))
            a[wide] = np.where(ins, aw, m)
            b[wide] = np.where(ins, m, bw)
            side[wide] = np.where(ins, 1, -1)
            wide = wide[b[wide] - a[wide] > HIT_TOL_MM]
        result[j] = 0.5 * (a + b)
    return result if clear_mm is None else (result, t_clear)


def normals(surface: Surface, p: np.ndarray, h_mm: float = 5e-4) -> np.ndarray:
    """Outward unit normals (N, 3): the SDF gradient by the tetrahedron rule (4 evaluations)."""
    k = np.array([[1, -1, -1], [-1, -1, 1], [-1, 1, -1], [1, 1, 1]], float)
    g = np.zeros_like(p)
    for kk in k:
        g += kk * surface.sdf(p + h_mm * kk)[:, None]
    nrm = np.linalg.norm(g, axis=1, keepdims=True)
    return g / np.where(nrm > 0, nrm, 1.0)


def unblocked(surface: Surface, points: np.ndarray, normals_: np.ndarray,
              targets: np.ndarray, lift_mm: float = 2e-3) -> np.ndarray:
    """True where the segment from a surface point to its target crosses no solid.

    Used for the laser shadow (target: the projector) and for camera
    visibility (target: the projection centre). The ray starts ``lift_mm``
    off the surface along the normal; a point facing away from its target is
    blocked by its own body.
    """
    d = np.broadcast_to(targets, points.shape) - points
    length = np.linalg.norm(d, axis=1)
    d = d / length[:, None]
    facing = np.einsum("ij,ij->i", d, normals_) > 0
    o = points + lift_mm * normals_
    t_in, t_out = cylinder_span(surface, o, d)
    t_out = np.minimum(t_out, length)
    free = np.ones(len(points), bool)
    todo = np.flatnonzero(facing & (t_in < t_out))
    if todo.size:
        t = first_hit(surface, o[todo], d[todo], t_in[todo], t_out[todo])
        free[todo] = ~np.isfinite(t)
    return free & facing
