"""Exact worn-tooth sections for the wear tests (fixtures): one tooth as a polygon with known faces.

The tooth's edge E sits at radius ``radius_mm`` and polar angle ``phi_deg``;
its faces follow geometry.md's angles. The body is bounded by the rake face
(``rake_face_mm`` long, after which the flute curve bends the body out towards
the flute), the land (``land_mm`` long) and a secondary clearance, closed
through the core. Wear is cut from the corner in closed form.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import pytest

import numpy as np

from scanner.wear.frame import clearance_dir_from_deg, rake_dir_from_deg
from scanner.wear.inputs import WornSection, WornTooth


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@dataclass
class Tooth:
    rake_deg: float = 5.0
    clearance_deg: float = 12.0
    secondary_deg: float = 25.0
    land_mm: float = 0.8
    secondary_mm: float = 1.2
    rake_face_mm: float = 1.0
    radius_mm: float = 6.0
    phi_deg: float = 30.0
    chamfer: tuple[float, float] | None = None       # (a along r_f, b along c_f)
    round_mm: float | None = None                      # rounding radius
    chip_mm: float | None = None                       # a chip: a notch of this radius about E
    notches: list[tuple[str, float, float, float]] = field(default_factory=list)  # (face, from, to, depth)
    rake_window_mm: float | None = None                # default: rake_face_mm
    clearance_window_mm: float | None = None           # default: land + secondary

    @property
    def edge(self) -> np.ndarray:
        p = np.radians(self.phi_deg)
        return self.radius_mm * np.array([np.cos(p), np.sin(p)])

    @property
    def r_f(self) -> np.ndarray:
        return rake_dir_from_deg(self.edge, self.rake_deg)

    @property
    def c_f(self) -> np.ndarray:
        return clearance_dir_from_deg(self.edge, self.clearance_deg)

    @property
    def c2(self) -> np.ndarray:
        return clearance_dir_from_deg(self.edge, self.secondary_deg)

    @property
    def beta_rad(self) -> float:
        return float(np.arccos(np.clip(self.r_f @ self.c_f, -1, 1)))

    def _face_points(self, face: str, start: float, stop: float) -> list[np.ndarray]:
        """Face points from ``start`` to ``stop`` (distances from E), notches cut in."""
        e, d = self.edge, (self.c_f if face == "clearance" else self.r_f)
        other = self.r_f if face == "clearance" else self.c_f
        n_in = _unit(other - (other @ d) * d)  # into the body, normal to the face
        pts = [e + start * d]
        notches = sorted((n for n in self.notches if n[0] == face), key=lambda n: n[1])
        if start > stop:
            notches = notches[::-1]
        for _, a, b, depth in notches:
            lo, hi = (a, b) if start < stop else (b, a)
            pts += [e + lo * d, e + lo * d + depth * n_in, e + hi * d + depth * n_in, e + hi * d]
        pts.append(e + stop * d)
        return pts

    def polygon(self) -> np.ndarray:
        e, r_f, c_f = self.edge, self.r_f, self.c_f
        land_end = e + self.land_mm * c_f
        sec_end = land_end + self.secondary_mm * self.c2
        rake_end = e + self.rake_face_mm * r_f
        er = _unit(e)
        # flute curve: the body widens towards the flute (-c_f side of the rake face)
        flute = [rake_end + 0.3 * r_f - 0.15 * c_f, rake_end + 0.6 * r_f - 0.6 * c_f]
        core = [flute[-1] - 1.5 * er, sec_end - 1.5 * er]
        a = b = 0.0
        corner: list[np.ndarray] = [e]
        if self.chamfer is not None:
            a, b = self.chamfer
            corner = []
        if self.round_mm is not None:
            half = self.beta_rad / 2
            a = b = self.round_mm / np.tan(half)
            centre = e + self.round_mm / np.sin(half) * _unit(r_f + c_f)
            t_r, t_c = e + a * r_f, e + a * c_f
            u0, u1 = _unit(t_r - centre), _unit(t_c - centre)
            ang0, ang1 = np.arctan2(u0[1], u0[0]), np.arctan2(u1[1], u1[0])
            dang = (ang1 - ang0 + np.pi) % (2 * np.pi) - np.pi
            k = np.linspace(0, 1, 200)[1:-1]
            corner = [centre + self.round_mm * np.array([np.cos(ang0 + dang * s), np.sin(ang0 + dang * s)])
                      for s in k]
        if self.chip_mm is not None:
            a = b = self.chip_mm
            ang0, ang1 = (np.arctan2(v[1], v[0]) for v in (r_f, c_f))
            dang = (ang1 - ang0 + np.pi) % (2 * np.pi) - np.pi   # through the wedge
            corner = [e + a * np.array([np.cos(ang0 + dang * s), np.sin(ang0 + dang * s)])
                      for s in np.linspace(0, 1, 200)[1:-1]]
        land = self._face_points("clearance", b, self.land_mm)
        rake = self._face_points("rake", self.rake_face_mm, a)
        pts = land + [sec_end] + core[::-1] + flute[::-1] + rake + corner
        return np.array(pts)

    def worn_tooth(self, index: int = 0, **over) -> WornTooth:
        kw = dict(index=index, edge_xy_mm=self.edge, rake_dir=self.r_f, clearance_dir=self.c_f,
                  rake_window_mm=self.rake_window_mm or self.rake_face_mm,
                  clearance_window_mm=self.clearance_window_mm or (self.land_mm + self.secondary_mm))
        return WornTooth(**{**kw, **over})

    def section(self, z_mm: float = 10.0, index: int = 0) -> WornSection:
        return WornSection(z_mm, self.polygon(), [self.worn_tooth(index)])


def raster_area(poly: np.ndarray, region, box: np.ndarray, step_mm: float = 0.001) -> float:
    """Independent area check: grid points inside ``poly`` and ``region(points)`` over
    the bounding box of the points ``box``."""
    from matplotlib.path import Path

    lo, hi = box.min(axis=0), box.max(axis=0)
    xs = np.arange(lo[0], hi[0], step_mm) + step_mm / 2
    ys = np.arange(lo[1], hi[1], step_mm) + step_mm / 2
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inside = Path(poly).contains_points(pts) & region(pts)
    return float(inside.sum()) * step_mm ** 2


@pytest.fixture
def tooth():
    """The exact worn-tooth builder (a class: ``tooth(chamfer=(a, b))``)."""
    return Tooth


@pytest.fixture
def raster():
    return raster_area


def two_teeth_section(t0: Tooth, t1: Tooth, z_mm: float = 10.0) -> WornSection:
    """Both teeth in one polygon, joined by a zero-width bridge between their cores."""
    p0, p1 = t0.polygon(), t1.polygon()
    k0 = int(np.argmin(np.linalg.norm(p0, axis=1)))
    k1 = int(np.argmin(np.linalg.norm(p1, axis=1)))
    loop0 = np.roll(p0, -k0, axis=0)
    loop1 = np.roll(p1, -k1, axis=0)
    poly = np.vstack([loop0, loop0[:1], loop1, loop1[:1]])
    return WornSection(z_mm, poly, [t0.worn_tooth(0), t1.worn_tooth(1)])


@pytest.fixture
def two_teeth():
    return two_teeth_section


def densify(poly: np.ndarray, step_mm: float, noise_mm: float = 0.0, seed: int = 0) -> np.ndarray:
    """The closed polygon resampled every ``step_mm`` along its boundary, plus Gaussian noise:
    what a dense measured profile looks like."""
    nxt = np.roll(poly, -1, axis=0)
    pts = [p + (q - p) * t[:, None] for p, q in zip(poly, nxt)
           for t in [np.arange(0.0, 1.0, step_mm / max(np.linalg.norm(q - p), 1e-12))]]
    out = np.concatenate(pts)
    return out + np.random.default_rng(seed).normal(0.0, noise_mm, out.shape)


@pytest.fixture
def dense():
    return densify


def rendered_fits(tool, rig_name: str, folder, z_mm, seed: int, step_deg: float = 2.0):
    """A twin scan of ``tool`` rendered into ``folder`` (a full turn) and its geometry at ``z_mm``:
    ``(folder, section fits)``, what the wear analysis takes."""
    from scanner.geometry import analyse_geometry
    from scanner.scan_format import open_scan
    from scanner.twin import load_rig
    from scanner.twin.scan import render_scan
    from scanner.vision import build_cloud

    folder = render_scan(tool, load_rig(rig_name), folder, step_deg=step_deg, seed=seed, workers=2)
    return folder, analyse_geometry(build_cloud(open_scan(folder), None), z_mm)[1]
