"""Teeth: coarse cutting edges on a section, and teeth followed along z.

In a section traversed in ``+phi`` a cutting edge is where the radius falls
steeply: the profile comes along the land towards the edge and turns inwards
down the rake face. The flute back rises again gently, so counting the steep
falls counts the teeth; a plain cylinder has none.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanner.geometry.sections import Section

__all__ = ["CoarseEdge", "find_coarse_edges", "Tracks", "track_teeth"]


@dataclass(frozen=True)
class CoarseEdge:
    """A cutting edge as seen on the section points: the outer profile point before the fall."""

    index: int  # into the section's points
    xy_mm: np.ndarray
    phi_rad: float  # polar angle in [0, 2 pi)
    rho_mm: float


def find_coarse_edges(section: Section, min_drop_fraction: float = 0.25, max_fall_steps: int = 3,
                      min_drop_mm: float = 0.05, min_separation_deg: float = 15.0) -> list[CoarseEdge]:
    """Steep falls of the radius along the section (traversed in theta order).

    A fall is a drop of at least ``min_drop_fraction`` of the section's radial
    depth (max - min radius) and ``min_drop_mm`` within ``max_fall_steps``
    points. Each run of falling points gives one edge: the outermost point
    just before the steepest single fall; edges closer than
    ``min_separation_deg`` in polar angle are one.
    """
    n = len(section)
    if n < 8:
        return []
    rho = section.rho_mm
    depth = float(rho.max() - rho.min())
    thr = max(min_drop_fraction * depth, min_drop_mm)
    idx = np.arange(n)
    if section.closed:
        ahead = np.stack([rho[(idx + j) % n] for j in range(1, max_fall_steps + 1)])
        step = rho - rho[(idx + 1) % n]
    else:
        ahead = np.stack([np.concatenate([rho[j:], np.full(j, np.inf)]) for j in range(1, max_fall_steps + 1)])
        step = np.concatenate([rho[:-1] - rho[1:], [-np.inf]])
    falling = rho - ahead.min(axis=0) >= thr
    if not falling.any():
        return []
    # Runs of falling points (cyclic on a closed section).
    starts = np.flatnonzero(falling & ~np.roll(falling, 1)) if section.closed else \
        np.flatnonzero(falling & ~np.concatenate([[False], falling[:-1]]))
    if section.closed and len(starts) == 0:  # every point falls: no structure to read
        return []
    edges = []
    for a in starts:
        run = [a]
        while falling[(run[-1] + 1) % n] and len(run) < n and (section.closed or run[-1] + 1 < n):
            run.append((run[-1] + 1) % n)
        run = np.array(run)
        k = run[np.argmax(step[run])]
        # the outermost of the points around the steepest fall is the best coarse edge
        cand = np.array([(k - 1) % n, k]) if section.closed or k > 0 else np.array([k])
        k = int(cand[np.argmax(rho[cand])])
        xy = section.xy_mm[k]
        edges.append(CoarseEdge(k, xy, float(np.arctan2(xy[1], xy[0]) % (2 * np.pi)), float(rho[k])))
    # Falls closer than any two teeth are one edge seen twice (a sheet grazing a
    # small tool lights its rake face over many steps, then leaves a gap): keep
    # the outermost, which is nearest the edge.
    edges.sort(key=lambda e: -e.rho_mm)
    kept: list[CoarseEdge] = []
    for e in edges:
        if all(abs(_wrap(e.phi_rad - k.phi_rad)) >= np.radians(min_separation_deg) for k in kept):
            kept.append(e)
    return sorted(kept, key=lambda e: e.phi_rad)


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    """Angle difference wrapped to (-pi, pi]."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass
class Tracks:
    """Teeth followed along z: per tooth a linear model of its edge angle.

    ``phi0_rad[i]`` is tooth ``i``'s edge angle at ``z_ref_mm`` and
    ``rate_rad_per_mm[i]`` the edge angle's growth with z (the helix rate
    ``tan(lambda) / R``). ``edges[(z, i)]`` are the coarse edges assigned.
    """

    z_ref_mm: float
    phi0_rad: np.ndarray
    rate_rad_per_mm: np.ndarray
    edges: dict

    @property
    def n_teeth(self) -> int:
        return len(self.phi0_rad)

    def predict_rad(self, tooth: int, z_mm: float) -> float:
        return float((self.phi0_rad[tooth] + self.rate_rad_per_mm[tooth] * (z_mm - self.z_ref_mm)) % (2 * np.pi))


def track_teeth(coarse: dict[float, list[CoarseEdge]], z_ref_mm: float, n_teeth: int) -> Tracks | None:
    """Follow the teeth from ``z_ref_mm`` outwards through the heights of ``coarse``.

    Teeth are indexed from 0 in order of increasing edge angle at ``z_ref_mm``
    (the contract's indexing at the first section). Heights are visited in
    order of distance from the reference, each tooth's rate refitted by least
    squares as it goes, so a helix of any hand and size is followed as long as
    neighbouring heights are closer than a fraction of the tooth pitch.
    Returns None when the reference height does not show ``n_teeth`` edges.
    """
    ref = coarse.get(z_ref_mm)
    if ref is None or len(ref) != n_teeth or n_teeth == 0:
        return None
    phi0 = np.array([e.phi_rad for e in ref])  # already sorted by angle
    pitch = 2 * np.pi / n_teeth
    samples: list[list[tuple[float, float]]] = [[(0.0, 0.0)] for _ in range(n_teeth)]  # (z - z_ref, phi - phi0)
    rate = np.zeros(n_teeth)
    edges = {(z_ref_mm, i): e for i, e in enumerate(ref)}
    for z in sorted(coarse, key=lambda z: abs(z - z_ref_mm)):
        if z == z_ref_mm:
            continue
        for e in coarse[z]:
            pred = phi0 + rate * (z - z_ref_mm)
            d = _wrap(e.phi_rad - pred)
            i = int(np.argmin(np.abs(d)))
            if abs(d[i]) > pitch / 3 or (z, i) in edges:
                continue
            edges[(z, i)] = e
            samples[i].append((z - z_ref_mm, float(pred[i] - phi0[i] + d[i])))
        for i in range(n_teeth):
            dz, dphi = np.array(samples[i]).T
            if np.ptp(dz) > 0:
                # free intercept: the reference's own edge is quantised to a laser step too
                rate[i] = float(np.polyfit(dz, dphi, 1)[0])
    for i in range(n_teeth):
        dz, dphi = np.array(samples[i]).T
        if np.ptp(dz) > 0:
            phi0[i] = (phi0[i] + np.polyfit(dz, dphi, 1)[1]) % (2 * np.pi)
    return Tracks(z_ref_mm, phi0, rate, edges)
