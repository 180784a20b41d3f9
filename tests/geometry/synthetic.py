"""Exact analytic end mills and organised clouds cast from them, without rendering (tests only).

The tool is a transverse profile of straight faces (land, secondary
clearance, rake face) and a sampled flute curve, swept along an exact helix:
the section at ``z`` is the base profile turned by ``z * tan(helix) / R``.
Each laser line is cast ray by ray: at axis angle ``theta`` and height ``z``
the sheet ``y = offset`` (machine frame) lights the first profile point along
``-x``; Gaussian noise is added to the hit points. The truth of every value is
known in closed form.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from scanner.cloud import LaserLine, OrganisedCloud


def _rot(xy, a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


@dataclass
class AnalyticMill:
    radius_mm: float = 10.0
    flutes: int = 4
    rake_deg: float = -5.0
    clearance_deg: float = 8.0
    secondary_deg: float = 20.0
    land_mm: float = 0.6
    rake_face_mm: float = 2.0
    core_radius_mm: float = 6.0
    helix_deg: float = 30.0
    phi0_deg: float = 10.0
    radius_dev_mm: list = field(default_factory=list)     # per tooth, added to radius_mm
    chamfer: dict = field(default_factory=dict)           # tooth -> (a_mm along r_f, b_mm along c_f)
    chamfer_z_mm: tuple = (-math.inf, math.inf)           # heights where the chamfers are (a chip)

    @property
    def rate_rad_per_mm(self) -> float:
        return math.tan(math.radians(self.helix_deg)) / self.radius_mm

    def tooth_radius(self, i: int) -> float:
        return self.radius_mm + (self.radius_dev_mm[i] if i < len(self.radius_dev_mm) else 0.0)

    def base_polygon(self, worn: bool = True) -> np.ndarray:
        n, pitch = self.flutes, 2 * math.pi / self.flutes
        g, a, a2 = (math.radians(v) for v in (self.rake_deg, self.clearance_deg, self.secondary_deg))
        teeth = []
        for i in range(n):
            phi = math.radians(self.phi0_deg) + i * pitch
            er, et = np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])
            E = self.tooth_radius(i) * er
            rf = -er * math.cos(g) - et * math.sin(g)
            cf = -et * math.cos(a) - er * math.sin(a)
            c2 = -et * math.cos(a2) - er * math.sin(a2)
            L1 = E + self.land_mm * cf
            s = np.linspace(0, 3 * self.radius_mm, 3000)
            line = L1 + s[:, None] * c2
            ang = (np.arctan2(line[:, 1], line[:, 0]) - phi + math.pi) % (2 * math.pi) - math.pi
            H = line[np.argmin(np.abs(ang + 0.35 * pitch))]
            B = E + self.rake_face_mm * rf
            corner = [E] if i not in self.chamfer or not worn else [E + self.chamfer[i][1] * cf, E + self.chamfer[i][0] * rf]
            teeth.append((H, L1, corner, B, phi))
        pts = []
        for i in range(n):
            H, L1, corner, B, phi = teeth[i]
            pts += [H, L1, *corner, B]
            Hn, phin = teeth[(i + 1) % n][0], teeth[(i + 1) % n][4] + (2 * math.pi if i == n - 1 else 0)
            pb, ph = math.atan2(B[1], B[0]), math.atan2(Hn[1], Hn[0])
            ph = pb + (ph - pb) % (2 * math.pi)
            rb, rh = np.hypot(*B), np.hypot(*Hn)
            u = np.linspace(0, 1, 80)[1:-1]
            rho = (1 - u) * rb + u * rh
            rho = rho - (rho.min() - self.core_radius_mm) * np.sin(np.pi * u) ** 0.7
            ang = pb + u * (ph - pb)
            pts += list(np.column_stack([rho * np.cos(ang), rho * np.sin(ang)]))
        return np.array(pts)

    def truth(self, z_mm: float) -> list[dict]:
        out = []
        for i in range(self.flutes):
            r = self.tooth_radius(i)
            phi = self.phi0_deg + i * 360 / self.flutes + math.degrees(self.rate_rad_per_mm * z_mm)
            out.append({"edge_angle_deg": phi % 360, "edge_distance_mm": r, "rake_deg": self.rake_deg,
                        "clearance_deg": self.clearance_deg,
                        "wedge_deg": 90 - self.rake_deg - self.clearance_deg,
                        "helix_deg": math.degrees(math.atan(r * self.rate_rad_per_mm))})
        return sorted(out, key=lambda t: t["edge_angle_deg"])


def cast_cloud(mill: AnalyticMill, z_range_mm=(0.0, 10.0), dz_mm=0.02, step_deg=1.0, turn_deg=360.0,
               offset_mm=0.0, noise_mm=0.003, seed=0, theta0_deg=0.0) -> OrganisedCloud:
    """An organised cloud of ``mill``: one fused line per axis step, points ordered by z."""
    rng = np.random.default_rng(seed)
    zs = np.arange(z_range_mm[0], z_range_mm[1] + 1e-9, dz_mm)
    worn = (zs >= mill.chamfer_z_mm[0]) & (zs <= mill.chamfer_z_mm[1])
    polys = {True: mill.base_polygon(True), False: mill.base_polygon(False)}
    far = 4 * mill.radius_mm
    lines = []
    for step, theta in enumerate(np.arange(theta0_deg, theta0_deg + turn_deg - 1e-9, step_deg)):
        hits = [_cast(polys[w], math.radians(theta), zs[worn == w], mill, far, offset_mm) for w in (True, False)]
        p = np.concatenate([h[0] for h in hits])
        z = np.concatenate([h[1] for h in hits])
        order = np.argsort(z)
        p = p[order] + rng.normal(0.0, noise_mm, (len(z), 2))
        xyz = np.column_stack([p, z[order]])
        lines.append(LaserLine(step, float(theta), "fused", xyz, np.full((len(xyz), 2), np.nan), np.ones(len(xyz))))
    return OrganisedCloud(fused=lines)


def _cast(poly, theta_rad, zs, mill, far, offset_mm):
    """First hits of the sheet rays at heights ``zs``: (xy (K, 2) tool frame, z (K,))."""
    P, D = poly, np.roll(poly, -1, axis=0) - poly
    beta = theta_rad - mill.rate_rad_per_mm * zs              # ray in the base profile's frame
    o = _rot(np.broadcast_to([far, offset_mm], (len(zs), 2)), beta)
    d = _rot(np.broadcast_to([-1.0, 0.0], (len(zs), 2)), beta)
    # ray o + s d against segments P + u D: solve [d, -D] [s, u] = P - o
    det = d[:, None, 0] * (-D[None, :, 1]) - d[:, None, 1] * (-D[None, :, 0])
    rx, ry = P[None, :, 0] - o[:, None, 0], P[None, :, 1] - o[:, None, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (rx * (-D[None, :, 1]) - ry * (-D[None, :, 0])) / det
        u = (d[:, None, 0] * ry - d[:, None, 1] * rx) / det
    s = np.where((u >= 0) & (u <= 1) & (s > 0) & np.isfinite(s), s, np.inf)
    smin = s.min(axis=1)
    hit = np.isfinite(smin)
    p = o[hit] + smin[hit, None] * d[hit]
    p = _rot(p, mill.rate_rad_per_mm * zs[hit])  # base profile frame -> tool frame at z
    return p, zs[hit]
