"""The transverse profile of an end mill in its own frame, untwisted (pure 2-D geometry).

Per tooth, in the tooth's *local* frame (edge ``E`` on the +x axis at radius
``R + dev``, ``e_r = +x``, ``e_t = +y``; the body trails at smaller phi):

- rake face   ``r_f = (-cos g, -sin g)``  from ``E`` for ``rake_face_mm`` to ``F``
  (positive rake turns ``r_f`` from ``-e_r`` towards ``-e_t``, geometry.md);
- land        ``c_f = (-sin a, -cos a)``  from ``E`` for ``land_mm`` to ``L1``;
- secondary clearance (steeper angle) from ``L1`` for ``secondary_mm`` to the heel ``H``;
- flute: a circular arc tangent to the rake face at ``F`` whose lowest point ``B``
  touches the core circle, then a back curve rising in ``r(phi)`` from ``B``
  (tangent to the core there) to the heel of the next tooth (at larger phi).

Worn corners replace ``E`` by a chamfer (``E + a r_f`` to ``E + b c_f``), a round
(fillet of radius rho tangent to both faces) or a chip (a notch of radius
``depth`` about ``E``). The polygon walks the boundary counter-clockwise
(increasing phi): heel -> secondary -> land -> E (or its wear) -> rake face ->
flute -> next heel. Corners are vertices; curves are sampled with a chord error
below ``CHORD_TOL_MM``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CHORD_TOL_MM = 0.002
# Longest segment on a curve: keeps the SDF's per-cell candidate lists short.
MAX_SEGMENT_MM = 0.25


class ToolModelError(ValueError):
    """Tool parameters that do not describe a realisable tool; the message names the tool and the part."""


def rot2(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class ToothFrame:
    """Exact corner geometry of one tooth in the tool's own untwisted frame (mm)."""

    edge_xy_mm: np.ndarray      # E
    rake_dir: np.ndarray        # r_f (unit)
    clearance_dir: np.ndarray   # c_f (unit)
    secondary_dir: np.ndarray   # c2_f (unit)
    rake_end_xy_mm: np.ndarray  # F
    land_end_xy_mm: np.ndarray  # L1
    heel_xy_mm: np.ndarray      # H

    @property
    def wedge_rad(self) -> float:
        return math.acos(float(np.clip(self.rake_dir @ self.clearance_dir, -1.0, 1.0)))


def tooth_frame(edge_angle_deg: float, edge_distance_mm: float, rake_deg: float,
                clearance_deg: float, land_mm: float, secondary_clearance_deg: float,
                secondary_mm: float, rake_face_mm: float) -> ToothFrame:
    g, a, a2 = (math.radians(v) for v in (rake_deg, clearance_deg, secondary_clearance_deg))
    rot = rot2(math.radians(edge_angle_deg))
    e = rot @ np.array([edge_distance_mm, 0.0])
    r_f = rot @ np.array([-math.cos(g), -math.sin(g)])
    c_f = rot @ np.array([-math.sin(a), -math.cos(a)])
    c2_f = rot @ np.array([-math.sin(a2), -math.cos(a2)])
    l1 = e + land_mm * c_f
    return ToothFrame(e, r_f, c_f, c2_f, e + rake_face_mm * r_f, l1, l1 + secondary_mm * c2_f)


def sample_curve(fn, t0: float, t1: float, tol_mm: float = CHORD_TOL_MM) -> np.ndarray:
    """Points of the curve ``fn(t) -> (n,2)`` on ``[t0, t1]``, ends included.

    Spacing follows the local curvature ``k`` (chord error ``k s^2 / 8 <= tol``),
    capped at ``MAX_SEGMENT_MM``; one routine for arcs and the flute's back curve.
    """
    t = np.linspace(t0, t1, 4001)
    p = fn(t)
    d1 = np.gradient(p, t, axis=0)
    d2 = np.gradient(d1, t, axis=0)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(speed, 1e-300) ** 3
    density = speed * (np.sqrt(kappa / (8.0 * tol_mm)) + 1.0 / MAX_SEGMENT_MM)  # segments per unit t
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.abs(np.diff(t)))])
    n = max(2, int(math.ceil(cum[-1] * 1.05)) + 1)
    ts = np.interp(np.linspace(0.0, cum[-1], n), cum, t)
    ts[0], ts[-1] = t0, t1
    return fn(ts)


def arc_points(centre: np.ndarray, radius: float, a0: float, a1: float) -> np.ndarray:
    """Arc from polar angle ``a0`` to ``a1`` (radians, either sense) about ``centre``."""
    return sample_curve(lambda t: centre + radius * np.stack([np.cos(t), np.sin(t)], axis=-1), a0, a1)


def _angle(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def worn_corner(tf: ToothFrame, wear) -> np.ndarray:
    """Boundary points replacing the corner ``E`` (ordered land side -> rake side).

    ``wear`` is ``None`` (sharp) or an object with ``kind`` and its sizes.
    """
    e, r_f, c_f = tf.edge_xy_mm, tf.rake_dir, tf.clearance_dir
    if wear is None:
        return e[None, :]
    if wear.kind == "chamfer":
        return np.array([e + wear.b_mm * c_f, e + wear.a_mm * r_f])
    beta = tf.wedge_rad
    if wear.kind == "round":
        t = wear.radius_mm / math.tan(beta / 2.0)
        bis = (r_f + c_f) / np.linalg.norm(r_f + c_f)
        centre = e + wear.radius_mm / math.sin(beta / 2.0) * bis
        a0, a1 = _angle(e + t * c_f - centre), _angle(e + t * r_f - centre)
        # convex fillet: counter-clockwise about its centre (inside the body)
        a1 = a0 + (a1 - a0) % (2 * math.pi)
        return arc_points(centre, wear.radius_mm, a0, a1)
    if wear.kind == "chip":
        a0, a1 = _angle(c_f), _angle(r_f)
        # notch about E (outside the body): clockwise, through the wedge of angle beta
        a1 = a0 - (a0 - a1) % (2 * math.pi)
        return arc_points(e, wear.depth_mm, a0, a1)
    raise ToolModelError(f"unknown wear kind {wear.kind!r}")


def wear_extent_mm(tf: ToothFrame, wear) -> tuple[float, float]:
    """How far the wear reaches from ``E`` along ``r_f`` and along ``c_f``."""
    if wear is None:
        return 0.0, 0.0
    if wear.kind == "chamfer":
        return wear.a_mm, wear.b_mm
    if wear.kind == "round":
        t = wear.radius_mm / math.tan(tf.wedge_rad / 2.0)
        return t, t
    return wear.depth_mm, wear.depth_mm


def flute_points(tf: ToothFrame, next_heel_xy_mm: np.ndarray, core_radius_mm: float,
                 label: str) -> np.ndarray:
    """Flute from ``F`` of one tooth to the heel of the next one (both ends included)."""
    f, r_f = tf.rake_end_xy_mm, tf.rake_dir
    n = np.array([r_f[1], -r_f[0]])          # right normal of r_f: towards the flute space
    denom = 2.0 * (core_radius_mm - f @ n)
    if f @ f <= core_radius_mm ** 2 or denom <= 0:
        raise ToolModelError(f"{label}: rake face ends inside the core (shorten rake_face_mm or "
                           f"reduce core_radius_mm)")
    rho = (f @ f - core_radius_mm ** 2) / denom   # |F + rho n| - rho = core radius
    centre = f + rho * n
    bottom = centre * (core_radius_mm / np.linalg.norm(centre))
    a0, a1 = _angle(f - centre), _angle(bottom - centre)
    sweep = (a0 - a1) % (2 * math.pi)            # clockwise: the groove turns right
    if not 0.0 < sweep < math.pi:
        raise ToolModelError(f"{label}: flute arc does not reach the core")
    arc = arc_points(centre, rho, a0, a0 - sweep)
    phi_b = _angle(bottom)
    phi_h = phi_b + (_angle(next_heel_xy_mm) - phi_b) % (2 * math.pi)
    r_h = float(np.linalg.norm(next_heel_xy_mm))
    if r_h <= core_radius_mm:
        raise ToolModelError(f"{label}: heel of the next tooth lies inside the core")
    if not 1e-3 < phi_h - phi_b < 2 * math.pi - 1e-3:
        raise ToolModelError(f"{label}: no room for the flute back between the flute bottom and the next heel")

    def back(s):
        s = np.asarray(s)
        # smoothstep: tangent to the core at the bottom, rising to the heel like a tooth back
        r = core_radius_mm + (r_h - core_radius_mm) * s * s * (3.0 - 2.0 * s)
        ph = phi_b + (phi_h - phi_b) * s
        return np.stack([r * np.cos(ph), r * np.sin(ph)], axis=-1)

    rise = sample_curve(back, 0.0, 1.0)
    rise[-1] = next_heel_xy_mm
    return np.vstack([arc, rise[1:]])


def circle_points(radius_mm: float) -> np.ndarray:
    pts = arc_points(np.zeros(2), radius_mm, 0.0, 2 * math.pi)
    return pts[:-1]


def fluted_profile(frames: list[ToothFrame], wear_by_tooth: list, core_radius_mm: float,
                   name: str) -> np.ndarray:
    """Closed CCW polygon (first vertex not repeated) of the fluted section."""
    parts = []
    n = len(frames)
    for i, tf in enumerate(frames):
        nxt = frames[(i + 1) % n]
        if np.linalg.norm(tf.heel_xy_mm) >= np.linalg.norm(tf.land_end_xy_mm):
            raise ToolModelError(f"{name}: tooth {i}: the secondary clearance face climbs back out "
                               f"(secondary_mm too long for its angle)")
        parts.append(np.array([tf.heel_xy_mm, tf.land_end_xy_mm]))
        parts.append(worn_corner(tf, wear_by_tooth[i]))
        parts.append(flute_points(tf, nxt.heel_xy_mm, core_radius_mm, f"{name}: flute after tooth {i}")[:-1])
    poly = np.vstack(parts)
    keep = np.linalg.norm(np.diff(poly, axis=0, append=poly[:1]), axis=1) > 1e-9
    poly = poly[keep]
    check_simple(poly, name)
    if signed_area(poly) <= 0:
        raise ToolModelError(f"{name}: profile is not counter-clockwise (teeth out of order?)")
    return poly


def signed_area(poly: np.ndarray) -> float:
    """Shoelace area, positive for counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def check_simple(poly: np.ndarray, name: str) -> None:
    """Raise ToolModelError if two non-adjacent edges of the closed polygon cross."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    n = len(a)
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    for start in range(0, n, 512):
        i = np.arange(start, min(n, start + 512))[:, None]
        j = np.arange(n)[None, :]
        overlap = ((lo[i, 0] <= hi[j, 0]) & (lo[j, 0] <= hi[i, 0]) &
                   (lo[i, 1] <= hi[j, 1]) & (lo[j, 1] <= hi[i, 1]))
        adjacent = (np.abs(i - j) <= 1) | (np.abs(i - j) == n - 1)
        ii, jj = np.nonzero(overlap & ~adjacent & (j > i))
        if not len(ii):
            continue
        ii = ii + start
        p, r = a[ii], b[ii] - a[ii]
        q, s = a[jj], b[jj] - a[jj]
        den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
        qp = q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / den
            u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / den
        hit = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        if hit.any():
            k = int(np.argmax(hit))
            x = p[k] + t[k] * r[k]
            raise ToolModelError(f"{name}: profile intersects itself near ({x[0]:.3f}, {x[1]:.3f}) mm "
                               f"(check land/secondary/rake-face lengths and the core radius)")
