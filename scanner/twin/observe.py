"""Observability: which tooth faces a rig's laser lights and which of its cameras see them.

Every point of a turning tool crosses the sheet once per turn on the
projector's side; there the point is measured if the projector sees it (the
face turns towards the projector and no other part of the tool shades it) and
a camera sees it (the face turns towards the camera, nothing occludes it, it
projects into the image). The map samples each tooth face (rake face, land,
secondary clearance) over a few heights and reports the fraction of the face
so measured, per camera: physics, with the twin's own ray caster.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from scanner.twin.render import rz
from scanner.twin.rig import Rig, offset_rig
from scanner.twin.scan import truth_heights_mm
from scanner.twin.trace import Surface, normals, unblocked

__all__ = ["FaceView", "observability", "format_observability", "sheet_offset_study", "format_study"]

FACES = ("rake", "clearance", "secondary")


@dataclass(frozen=True)
class FaceView:
    """One tooth face: the fraction of its samples lit, and lit-and-seen per camera."""

    tooth: int  # model tooth
    face: str   # "rake" | "clearance" (the land) | "secondary"
    lit: float
    seen: dict[str, float]

    @property
    def best(self) -> float:
        """Fraction lit and seen by at least one camera: what the scan measures."""
        return self.seen.get("any", 0.0)


def _face_points(tool, z_list_mm, samples: int) -> list[tuple[int, str, np.ndarray]]:
    """Tool-frame points (M, 3) on each face of each tooth over the heights."""
    out = []
    t = (np.arange(samples) + 0.5) / samples
    for k, tf in enumerate(tool.frames):
        ends = {"rake": (tf.edge_xy_mm, tf.rake_end_xy_mm), "clearance": (tf.edge_xy_mm, tf.land_end_xy_mm),
                "secondary": (tf.land_end_xy_mm, tf.heel_xy_mm)}
        for face in FACES:
            a, b = ends[face]
            q = a + t[:, None] * (b - a)
            pts = [np.column_stack([tool.place_in_section(q, z)[0], np.full(samples, z)]) for z in z_list_mm]
            out.append((k, face, np.vstack(pts)))
    return out


def _crossing_deg(p: np.ndarray, rig: Rig) -> np.ndarray:
    """Axis angle at which each tool-frame point crosses the sheet on the projector's side."""
    n, d = rig.calibration.laser.normal, rig.calibration.laser.d_mm
    rho = np.hypot(p[:, 0], p[:, 1])
    phi = np.arctan2(p[:, 1], p[:, 0])
    # p_m = Rz(-theta) p: y_m = rho sin(phi - theta); start from the y-normal sheet, then Newton
    theta = phi - np.arcsin(np.clip(d * n[1] / rho, -1, 1))
    for _ in range(4):
        c, s = np.cos(theta), np.sin(theta)
        xm, ym = c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]
        f = n[0] * xm + n[1] * ym + n[2] * p[:, 2] - d
        df = n[0] * ym - n[1] * xm
        theta = theta - f / np.where(np.abs(df) > 1e-12, df, 1e-12)
    return np.degrees(theta)


def observability(tool, rig: Rig, z_list_mm=None, samples: int = 24) -> list[FaceView]:
    """Per tooth face: how much of it the laser lights and each camera sees (see module doc)."""
    surface = Surface.of_tool(tool)
    z_list = truth_heights_mm(tool, rig, 3) if z_list_mm is None else list(z_list_mm)
    out = []
    for tooth, face, p in _face_points(tool, z_list, samples):
        on = np.abs(surface.sdf(p)) < 2e-3  # worn away: not part of the face any more
        p = p[on]
        if len(p) == 0:
            out.append(FaceView(tooth, face, 0.0, {c: 0.0 for c in [*rig.calibration.cameras, "any"]}))
            continue
        theta = _crossing_deg(p, rig)
        R = np.stack([rz(th) for th in theta])  # machine -> tool per point
        nrm = normals(surface, p)
        lit = unblocked(surface, p, nrm, np.einsum("nij,j->ni", R, rig.optics.projector_mm))
        seen = {}
        any_cam = np.zeros(len(p), bool)
        for name, cam in rig.calibration.cameras.items():
            vis = unblocked(surface, p, nrm, np.einsum("nij,j->ni", R, cam.centre_mm))
            uv = cam.project(np.einsum("nji,nj->ni", R, p))
            w, h = cam.size_px
            vis &= (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
            seen[name] = float(np.mean(lit & vis))
            any_cam |= lit & vis
        seen["any"] = float(np.mean(any_cam))
        out.append(FaceView(tooth, face, float(np.mean(lit)), seen))
    return out


def format_observability(views: list[FaceView], cameras: list[str]) -> list[str]:
    """Table lines: tooth, face, % lit, % lit and seen per camera and by any camera."""
    lines = ["tooth  face       lit%  " + "  ".join(f"{c:>6}%" for c in cameras) + "    any%"]
    for v in views:
        lines.append(f"{v.tooth:5d}  {v.face:<9} {100 * v.lit:5.0f}  "
                     + "  ".join(f"{100 * v.seen[c]:6.0f} " for c in cameras) + f"  {100 * v.best:6.0f}")
    return lines


def _study_tool(base, radius_mm: float, rake_deg: float):
    """``base`` scaled to ``radius_mm`` (face lengths and core in proportion), every rake ``rake_deg``."""
    k = radius_mm / base.radius_mm
    teeth = tuple(dataclasses.replace(t, rake_deg=rake_deg, land_mm=t.land_mm * k, secondary_mm=t.secondary_mm * k,
                                      rake_face_mm=t.rake_face_mm * k,
                                      edge_distance_dev_mm=t.edge_distance_dev_mm * k) for t in base.teeth)
    return dataclasses.replace(base, name=f"{base.name}@R{radius_mm:g}/rake{rake_deg:g}", radius_mm=radius_mm,
                               core_radius_mm=base.core_radius_mm * k, shank_radius_mm=radius_mm, teeth=teeth,
                               wear=())


def sheet_offset_study(base_tool, rig: Rig, offsets_mm, diameters_mm=(6.0, 12.0, 25.0),
                       rakes_deg=(0.0, 5.0, 10.0, 15.0), samples: int = 12) -> dict:
    """For each sheet offset: the worst (over tools and rakes) fraction of rake faces and of
    lands that the scan measures (lit and seen by some camera).

    Tools are ``base_tool`` scaled to each diameter with each rake on every
    tooth. Returns ``{offset: {"rake": worst, "clearance": worst, "cases": {(D, rake): (rake, land)}}}``.
    """
    tools = {(D, g): _study_tool(base_tool, D / 2, g) for D in diameters_mm for g in rakes_deg}
    out = {}
    for d in offsets_mm:
        r = offset_rig(rig, d)
        cases = {}
        for key, tool in tools.items():
            views = observability(tool, r, samples=samples)
            cases[key] = tuple(float(np.mean([v.best for v in views if v.face == f])) for f in ("rake", "clearance"))
        out[float(d)] = {"rake": min(c[0] for c in cases.values()),
                         "clearance": min(c[1] for c in cases.values()), "cases": cases}
    return out


def format_study(study: dict) -> list[str]:
    """Table lines of :func:`sheet_offset_study`: per offset the worst case and every case."""
    keys = list(next(iter(study.values()))["cases"])
    lines = ["d_mm   worst rake% land%   per tool (D mm/rake deg: rake%/land%)"]
    for d, row in study.items():
        cells = " ".join(f"{D:g}/{g:g}:{100 * a:.0f}/{100 * b:.0f}" for (D, g), (a, b) in
                         ((k, row["cases"][k]) for k in keys))
        lines.append(f"{d:+5.2f}  {100 * row['rake']:5.0f} {100 * row['clearance']:5.0f}   {cells}")
    return lines
