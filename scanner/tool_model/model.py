"""The parametric end mill: parameters, its own frame, exact sections and the signed distance.

Frames. The tool's *own* frame has its ``z'`` along the tool's axis, ``z' = 0`` on
the holder's reference face and the flat end at ``z' = length_mm``. Runout
places it in the TOOL frame of geometry.md (the frame turning with the rotary
axis): ``p_tool = Rt . p_own + o`` with ``o`` the axis offset at ``z = 0`` and
``Rt`` the tilt (the tip leans towards ``tilt_angle_deg``). In the own frame a
helical tooth is the base profile turned by ``k z'`` with
``k = tan(helix_deg) / radius_mm`` (one lead for all teeth, so a tooth at edge
distance ``Re`` has ``tan(lambda) = Re k``; right-hand helix: edge angle grows
with z).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from .field import CircleField, PolygonField
from .profile import ToolModelError, ToothFrame, circle_points, fluted_profile, tooth_frame, wear_extent_mm

__all__ = ["ToothSpec", "Runout", "Wear", "EndMill", "ToolModelError", "section_mm", "signed_distance_mm"]

WEAR_KINDS = ("chamfer", "round", "chip")


@dataclass(frozen=True)
class ToothSpec:
    """One tooth, angles in the transverse section of the tool's own frame (geometry.md signs)."""

    index_deg: float                  # polar angle of the edge at z' = 0 (own frame, before runout)
    rake_deg: float
    clearance_deg: float              # primary clearance of the land
    land_mm: float
    secondary_clearance_deg: float
    secondary_mm: float               # length of the secondary clearance face, land end to heel
    rake_face_mm: float               # straight part of the rake face, edge to flute start
    edge_distance_dev_mm: float = 0.0  # edge at radius_mm + this


@dataclass(frozen=True)
class Runout:
    """Tool axis relative to the rotary axis: offset at z = 0 and tilt."""

    offset_mm: float = 0.0
    offset_angle_deg: float = 0.0
    tilt_deg: float = 0.0
    tilt_angle_deg: float = 0.0       # azimuth towards which the tip leans

    @cached_property
    def matrix(self) -> np.ndarray:
        psi = math.radians(self.tilt_angle_deg)
        axis = np.array([-math.sin(psi), math.cos(psi), 0.0])
        return Rotation.from_rotvec(math.radians(self.tilt_deg) * axis).as_matrix()

    @cached_property
    def origin(self) -> np.ndarray:
        a = math.radians(self.offset_angle_deg)
        return np.array([self.offset_mm * math.cos(a), self.offset_mm * math.sin(a), 0.0])


@dataclass(frozen=True)
class Wear:
    """Wear on one tooth over own-frame heights ``z_mm`` (follows the helix with the tooth).

    chamfer: cuts the corner from ``E + a_mm r_f`` to ``E + b_mm c_f``;
    round: edge rounded with ``radius_mm``; chip: a notch of ``depth_mm`` about the edge.
    """

    kind: str
    tooth: int
    z_mm: tuple[float, float]
    a_mm: float = 0.0
    b_mm: float = 0.0
    radius_mm: float = 0.0
    depth_mm: float = 0.0


class _Profile:
    """One distinct section profile (own untwisted frame, CCW) and, built on first use, its field."""

    def __init__(self, polygon: np.ndarray, circle_radius_mm: float | None = None):
        self.polygon = polygon
        self._circle = circle_radius_mm

    @cached_property
    def field(self):
        return CircleField(self._circle) if self._circle is not None else PolygonField(self.polygon)


@dataclass(frozen=True)
class _Piece:
    z_lo: float
    z_hi: float
    profile: _Profile


@dataclass(frozen=True)
class EndMill:
    """A flat end mill (``flutes = 0``: a plain cylinder). All lengths mm, angles deg."""

    name: str
    radius_mm: float
    flutes: int
    helix_deg: float
    core_radius_mm: float
    length_mm: float                  # z' of the flat end (the tip)
    flute_length_mm: float            # fluted zone: [length - flute_length, length]
    shank_radius_mm: float            # shank: [0, length - flute_length]
    teeth: tuple[ToothSpec, ...] = ()
    runout: Runout = field(default_factory=Runout)
    wear: tuple[Wear, ...] = ()
    description: str = ""

    def __post_init__(self):
        if len(self.teeth) != self.flutes:
            raise ToolModelError(f"{self.name}: {self.flutes} flutes but {len(self.teeth)} teeth given")
        idx = [t.index_deg for t in self.teeth]
        if any(b <= a for a, b in zip(idx, idx[1:])) or (idx and idx[-1] - idx[0] >= 360):
            raise ToolModelError(f"{self.name}: tooth index_deg must increase within one turn, got {idx}")
        for w in self.wear:
            self._check_wear(w)
        self._pieces  # noqa: B018 - builds (and so validates) every profile now, not mid-render

    def _check_wear(self, w: Wear) -> None:
        where = f"{self.name}: wear on tooth {w.tooth}"
        if w.kind not in WEAR_KINDS:
            raise ToolModelError(f"{where}: kind must be one of {list(WEAR_KINDS)}, got {w.kind!r}")
        if not 0 <= w.tooth < self.flutes:
            raise ToolModelError(f"{where}: no such tooth (flutes = {self.flutes})")
        if not w.z_mm[0] < w.z_mm[1]:
            raise ToolModelError(f"{where}: z_mm must be increasing, got {list(w.z_mm)}")
        size = {"chamfer": min(w.a_mm, w.b_mm), "round": w.radius_mm, "chip": w.depth_mm}[w.kind]
        if size <= 0:
            raise ToolModelError(f"{where}: {w.kind} size must be > 0")
        spec = self.teeth[w.tooth]
        along_rake, along_land = wear_extent_mm(self.frames[w.tooth], w)
        if along_rake >= spec.rake_face_mm or along_land >= spec.land_mm:
            raise ToolModelError(f"{where}: {w.kind} reaches {along_rake:.3f} mm along the rake face and "
                                 f"{along_land:.3f} mm along the land; must stay inside rake_face_mm "
                                 f"{spec.rake_face_mm} and land_mm {spec.land_mm}")
        for other in self.wear:
            if other is not w and other.tooth == w.tooth and other.z_mm[0] < w.z_mm[1] and w.z_mm[0] < other.z_mm[1]:
                raise ToolModelError(f"{where}: z ranges {list(w.z_mm)} and {list(other.z_mm)} overlap")

    # ----- derived geometry -------------------------------------------------------------------

    @property
    def flute_start_mm(self) -> float:
        return self.length_mm - self.flute_length_mm

    @property
    def twist_rad_per_mm(self) -> float:
        """``dphi/dz'`` of every tooth in the own frame (0 for a cylinder)."""
        return math.tan(math.radians(self.helix_deg)) / self.radius_mm if self.flutes else 0.0

    @cached_property
    def frames(self) -> tuple[ToothFrame, ...]:
        """Exact sharp corner geometry per tooth, own frame at z' = 0."""
        return tuple(tooth_frame(t.index_deg, self.radius_mm + t.edge_distance_dev_mm, t.rake_deg,
                                 t.clearance_deg, t.land_mm, t.secondary_clearance_deg, t.secondary_mm,
                                 t.rake_face_mm) for t in self.teeth)

    def wear_at(self, tooth: int, z_own_mm: float) -> Wear | None:
        for w in self.wear:
            if w.tooth == tooth and w.z_mm[0] <= z_own_mm < w.z_mm[1]:
                return w
        return None

    @cached_property
    def _pieces(self) -> tuple[_Piece, ...]:
        """The fluted zone cut at every wear boundary; each piece has one profile."""
        z0, z1 = self.flute_start_mm, self.length_mm
        cuts = sorted({z0, z1, *(z for w in self.wear for z in w.z_mm if z0 < z < z1)})
        pieces, cache = [], {}
        for lo, hi in zip(cuts, cuts[1:]):
            mid = 0.5 * (lo + hi)
            state = tuple(self.wear_at(i, mid) for i in range(self.flutes))
            if state not in cache:
                if self.flutes == 0:
                    cache[state] = _Profile(circle_points(self.radius_mm), self.radius_mm)
                else:
                    cache[state] = _Profile(fluted_profile(list(self.frames), list(state),
                                                           self.core_radius_mm, self.name))
            pieces.append(_Piece(lo, hi, cache[state]))
        return tuple(pieces)

    @cached_property
    def _shank_polygon(self) -> np.ndarray:
        return circle_points(self.shank_radius_mm)

    def profile_own_mm(self, z_own_mm: float) -> np.ndarray:
        """Untwisted own-frame profile at own height ``z'`` (empty outside [0, length])."""
        if not 0.0 <= z_own_mm <= self.length_mm:
            return np.empty((0, 2))
        if z_own_mm < self.flute_start_mm:
            return self._shank_polygon
        for p in self._pieces:
            if z_own_mm < p.z_hi:
                return p.profile.polygon
        return self._pieces[-1].profile.polygon

    @cached_property
    def _own_radius_max_mm(self) -> float:
        radii = [self.shank_radius_mm if self.flute_start_mm > 0 else 0.0]
        radii += [float(np.hypot(*p.profile.polygon.T).max()) for p in self._pieces]
        return max(radii)

    @property
    def lipschitz(self) -> float:
        """Bound ``L`` with ``signed_distance_mm / L <= true 3-D distance`` (outside points).

        The in-plane distance ``d2`` to the twisted section at the point's own height
        exceeds the 3-D distance to a surface point at height offset ``dz`` and
        in-plane offset ``h`` by at most the twist ``k r dz`` (``r <= r_max`` of the
        surface): ``d2 <= h + a dz`` with ``a = k r_max``. Capped by the end faces,
        ``sqrt(d2^2 + dz^2)`` is then at most ``sqrt(lmax) |(h, dz)|`` where
        ``lmax`` is the largest eigenvalue of ``[[1, a], [a, 1 + a^2]]``:
        ``L = (a + sqrt(a^2 + 4)) / 2`` (1 for a straight tool). Runout is a rigid
        motion and changes nothing.
        """
        a = abs(self.twist_rad_per_mm) * self._own_radius_max_mm
        return 0.5 * (a + math.sqrt(a * a + 4.0))

    @property
    def bounds_mm(self) -> tuple[float, float, float]:
        """``(r_max, z_min, z_max)``: a cylinder about the rotary axis containing the tool."""
        s = math.sin(math.radians(abs(self.runout.tilt_deg)))
        c = math.cos(math.radians(self.runout.tilt_deg))
        r_own = self._own_radius_max_mm
        return (r_own * c + self.runout.offset_mm + self.length_mm * s, -r_own * s, self.length_mm * c + r_own * s)

    @property
    def fluted_zone_mm(self) -> tuple[float, float]:
        """Tool-frame heights where every section is fully inside the fluted zone."""
        s = math.sin(math.radians(abs(self.runout.tilt_deg)))
        c = math.cos(math.radians(self.runout.tilt_deg))
        r_own = self._own_radius_max_mm
        return (self.flute_start_mm * c + r_own * s, self.length_mm * c - r_own * s)

    # ----- frames -----------------------------------------------------------------------------

    def to_own(self, p_tool_mm: np.ndarray) -> np.ndarray:
        """TOOL-frame points ``(N,3)`` to the tool's own frame."""
        return (np.asarray(p_tool_mm, dtype=float) - self.runout.origin) @ self.runout.matrix

    def to_tool(self, p_own_mm: np.ndarray) -> np.ndarray:
        return np.asarray(p_own_mm, dtype=float) @ self.runout.matrix.T + self.runout.origin

    def place_in_section(self, q_base_mm: np.ndarray, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the helical lines through base-profile points ``q (N,2)`` cross the plane
        ``z = z_mm`` of the TOOL frame: returns ``(xy_mm (N,2), z_own_mm (N,))``.

        Exact up to the Newton tolerance (1e-12 mm): the own height ``z'`` of each
        line's crossing solves ``(Rt . [rot(k z') q, z'])_z = z``; without tilt
        ``z' = z`` directly.
        """
        q = np.atleast_2d(np.asarray(q_base_mm, dtype=float))
        rt, k = self.runout.matrix, self.twist_rad_per_mm
        zp = np.full(len(q), z_mm / rt[2, 2])
        for _ in range(50):
            c, s = np.cos(k * zp), np.sin(k * zp)
            x, y = c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1]
            g = rt[2, 0] * x + rt[2, 1] * y + rt[2, 2] * zp - z_mm
            dg = k * (-rt[2, 0] * y + rt[2, 1] * x) + rt[2, 2]
            zp = zp - g / dg
            if np.max(np.abs(g), initial=0.0) < 1e-12:
                break
        c, s = np.cos(k * zp), np.sin(k * zp)
        own = np.stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1], zp], axis=1)
        return self.to_tool(own)[:, :2], zp


def _halfplane_clip(poly: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Keep the part of a closed polygon where the affine ``value`` (given per vertex) is <= 0.

    One Sutherland-Hodgman pass, vectorised: each vertex emits itself if kept and
    then the crossing of its outgoing edge if the edge crosses the line.
    """
    inside = value <= 0
    cross = inside != np.roll(inside, -1)
    v_next, p_next = np.roll(value, -1), np.roll(poly, -1, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, value / (value - v_next), 0.0)
    crossing = poly + t[:, None] * (p_next - poly)
    return np.stack([poly, crossing], axis=1)[np.stack([inside, cross], axis=1)]


def section_mm(tool: EndMill, z_mm: float) -> np.ndarray:
    """Transverse section of the tool at TOOL-frame height ``z_mm``.

    ``(N,2)`` CCW polygon in the TOOL frame (mm), implicitly closed (first vertex not
    repeated); corners are vertices, curves are sampled with <= 2 um chord error.
    ``(0,2)`` above the tip or below the holder face. With tilt, the profile chosen
    (shank, fluted, which wear) is the one at the axis point's own height; a
    section crossing the tip plane is clipped there.
    """
    z_axis_own = z_mm / tool.runout.matrix[2, 2]
    slack = tool._own_radius_max_mm * abs(math.tan(math.radians(tool.runout.tilt_deg)))
    if z_axis_own > tool.length_mm + slack or z_axis_own < -slack:
        return np.empty((0, 2))
    base = tool.profile_own_mm(min(max(z_axis_own, 0.0), tool.length_mm))
    xy, _ = tool.place_in_section(base, z_mm)
    for bound in ("tip", "holder"):
        if len(xy):
            zp = tool.to_own(np.column_stack([xy, np.full(len(xy), z_mm)]))[:, 2]
            xy = _halfplane_clip(xy, zp - tool.length_mm if bound == "tip" else -zp)
    if len(xy):   # a vertex on a clipping line comes out twice
        xy = xy[np.linalg.norm(xy - np.roll(xy, -1, axis=0), axis=1) > 1e-12]
    return xy if len(xy) >= 3 else np.empty((0, 2))


def _capped(d2: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Signed distance of a prism from its in-plane distance and its height distance."""
    outside = np.hypot(np.maximum(d2, 0.0), np.maximum(dz, 0.0))
    return outside + np.minimum(np.maximum(d2, dz), 0.0)


def signed_distance_mm(tool: EndMill, p_tool_mm: np.ndarray, chunk: int = 1 << 16) -> np.ndarray:
    """Signed distance (mm, < 0 inside) of TOOL-frame points ``(N,3)`` to the tool's surface.

    Exact on the section polygons within ~0.1 mm of the surface (per-piece in-plane
    distance to the twisted section, capped by the piece's end faces; the tool is
    the union of the shank and the pieces of the fluted zone). Farther away a lower
    bound. ``d / tool.lipschitz`` never exceeds the true 3-D distance.
    """
    p = np.asarray(p_tool_mm, dtype=float).reshape(-1, 3)
    out = np.empty(len(p))
    for s in range(0, len(p), chunk):
        out[s:s + chunk] = _sdf_chunk(tool, p[s:s + chunk])
    return out


def _sdf_chunk(tool: EndMill, p: np.ndarray) -> np.ndarray:
    own = tool.to_own(p)
    z = own[:, 2]
    k = tool.twist_rad_per_mm
    pieces = tool._pieces
    best = np.full(len(p), np.inf)

    def union(piece, idx):
        zc = np.clip(z[idx], piece.z_lo, piece.z_hi)
        c, s = np.cos(k * zc), np.sin(k * zc)
        x, y = own[idx, 0], own[idx, 1]
        q = np.stack([c * x + s * y, -s * x + c * y], axis=1)   # untwist into the base profile
        dz = np.maximum(piece.z_lo - z[idx], z[idx] - piece.z_hi)
        best[idx] = np.minimum(best[idx], _capped(piece.profile.field.signed(q), dz))

    # each point's own piece first: then a piece (or the shank) farther away in z than the
    # best distance so far cannot be nearer, and most points never look at another piece
    home = np.clip(np.searchsorted([pc.z_hi for pc in pieces], z, side="right"), 0, len(pieces) - 1)
    for i, piece in enumerate(pieces):
        union(piece, np.flatnonzero(home == i))
    if tool.flute_start_mm > 0:
        dz = np.maximum(-z, z - tool.flute_start_mm)
        idx = np.flatnonzero(dz < best)
        best[idx] = np.minimum(best[idx], _capped(np.hypot(own[idx, 0], own[idx, 1]) - tool.shank_radius_mm,
                                                  dz[idx]))
    for i, piece in enumerate(pieces):
        idx = np.flatnonzero((home != i) & (np.maximum(piece.z_lo - z, z - piece.z_hi) < best))
        if len(idx):
            union(piece, idx)
    return best
