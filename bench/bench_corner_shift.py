"""Benchmark: where a worn corner's measured points lie along the laser sheet, against the
truth and against a 1-D model of the imaging (``docs/wear.md``, "Decisions"; the experiment in full: ``git show 037eb2d:docs/wear.md``).

Every triangulated point lies on the sheet's centre plane, so a point's whole error is a
shift along the sheet's trace in the section. On a rendered twin scan this script
measures that shift for each camera's points against the tool model's true crossing,
binned by arc length along the true section from the corner (a chamfer's rake-side end
``A`` when the tooth carries one at that height, else its sharp edge ``E``; positive
towards the clearance side). Beside it, per camera, what a 1-D model of one camera's
profile across the line gives: the sheet's Gaussian times the face's incidence, the lens
PSF and the pixel, the extraction's own log-parabola fit, triangulated on the sheet.

The model is a diagnosis, not the analysis: it needs the truth's section and the twin's
optics (sheet sigma, PSF). It assumes the line runs along the image's v axis (the rigs'
cameras image z along v), ignores the lens distortion over the few pixels of one
profile and the extraction's refusals (a line too dim or too grazing: it is printed only
where the camera's extraction found points), and by default the lens's blur along the
line (``--along-line`` adds it, mixing neighbouring rows at a fixed column, which
overshoots: the extraction samples along the tilted line normal).

    .venv/bin/python bench/bench_corner_shift.py --scan DIR --tool NAME --tooth K --z Z
        [--rig default] [--half-height-mm 1] [--bin-um 20] [--fit-floor 0.02] [--along-line]

``--tooth`` is the tool model's tooth index (its ``[[wear]]`` tables' ``tooth``).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
from scipy.ndimage import gaussian_filter1d, uniform_filter1d

from scanner.calibration import Camera, LaserPlane
from scanner.scan_format import open_scan
from scanner.tool_model import load_tool
from scanner.tool_model.model import section_mm
from scanner.tool_model.profile import rot2
from scanner.tool_model.truth import edge_frames
from scanner.twin.rig import load_rig
from scanner.vision import build_cloud
from scanner.vision.line_gaussian import _fit_profiles
from scanner.vision.params import VisionParams
from scanner.vision.preprocess import Frame

_STEP_PX = 0.05          # sampling of the modelled intensity across the line
_HALF_PX = 14.0          # modelled across the line this far each side of the crossing's pixel
_PHASES = np.linspace(-0.5, 0.5, 8, endpoint=False)   # pixel phases the model averages over
_SWEEP_STEP_DEG = 0.01


def sheet_trace(laser: LaserPlane, projector_mm: np.ndarray, z_mm: float):
    """The sheet's trace in the section plane ``z = z_mm``, machine frame: unit normal ``n``
    and offset ``c`` (``n . X = c``), unit direction ``t`` away from the projector, and the
    projector's (x, y)."""
    n = laser.normal[:2]
    c = laser.d_mm - laser.normal[2] * z_mm
    k = float(np.linalg.norm(n))
    n, c = n / k, c / k
    t = np.array([-n[1], n[0]])
    p = np.asarray(projector_mm, float)[:2]
    foot = c * n
    if (foot - p) @ t < 0:
        t = -t
    return n, c, t, p


def first_crossing(poly: np.ndarray, n: np.ndarray, c: float, t: np.ndarray, p: np.ndarray):
    """The lit crossing of the trace ``n . X = c`` with the open polyline ``poly`` (K, 2):
    the one nearest the projector (or None)."""
    q0, d = poly[:-1], np.diff(poly, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = (c - q0 @ n) / (d @ n)
    ok = (mu >= 0) & (mu < 1)
    x = q0[ok] + mu[ok, None] * d[ok]
    return None if not len(x) else x[np.argmin((x - p) @ t)]


def _column_lines(cam: Camera, u_px: np.ndarray, z_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Image column ``u`` as a line ``m . X = b`` in the section plane (machine frame, no distortion)."""
    q = (u_px - cam.K[0, 2]) / cam.K[0, 0]
    row = cam.R[0][None, :] - q[:, None] * cam.R[2][None, :]
    return row[:, :2], q * cam.t[2] - cam.t[0] - row[:, 2] * z_mm


def _column(cam: Camera, x_mm: np.ndarray, z_mm: float) -> float:
    X = np.array([x_mm[0], x_mm[1], z_mm])
    return float(cam.K[0, 0] * (cam.R[0] @ X + cam.t[0]) / (cam.R[2] @ X + cam.t[2]) + cam.K[0, 2])


def band_signal(poly_m: np.ndarray, normals_m: np.ndarray, z_mm: float, laser: LaserPlane,
                projector_mm: np.ndarray, cam: Camera, sheet_sigma_mm: float, u_px: np.ndarray) -> np.ndarray:
    """The laser light one camera's image columns ``u_px`` see in the section plane, before the
    lens: the sheet's Gaussian at the surface point each column's ray hits first, times the
    cosine of the light's incidence there (0 where the point faces away or lies in shadow).
    ``poly_m``: the boundary as an open polyline, machine frame at ``z_mm``; ``normals_m`` its
    segments' outward unit normals."""
    _, _, _, p = sheet_trace(laser, projector_mm, z_mm)
    centre = cam.centre_mm[:2]
    m, b = _column_lines(cam, u_px, z_mm)
    q0, d = poly_m[:-1], np.diff(poly_m, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = (b[:, None] - m @ q0.T) / (m @ d.T)
    ok = (mu >= 0) & (mu < 1)
    hits = q0[None] + np.nan_to_num(mu)[..., None] * d[None]
    dist = np.where(ok, np.linalg.norm(hits - centre, axis=2), np.inf)
    seg = np.argmin(dist, axis=1)
    seen = np.isfinite(dist.min(axis=1))
    x = hits[np.arange(len(u_px)), seg]
    face = normals_m[seg]
    seen &= np.einsum("ij,ij->i", face, centre - x) > 0
    # lit: nothing of the boundary between the projector and the point
    to_p = p - x
    cos_i = np.einsum("ij,ij->i", face, to_p) / np.linalg.norm(to_p, axis=1)
    den = to_p[:, None, 0] * d[None, :, 1] - to_p[:, None, 1] * d[None, :, 0]
    rel = q0[None] - x[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_ray = (rel[..., 0] * d[None, :, 1] - rel[..., 1] * d[None, :, 0]) / den
        s_seg = (rel[..., 0] * to_p[:, None, 1] - rel[..., 1] * to_p[:, None, 0]) / den
    shadow = np.any((s_ray > 1e-9) & (s_ray < 1.0) & (s_seg >= 0) & (s_seg < 1), axis=1)
    lit = seen & ~shadow & (cos_i > 0)
    s = np.column_stack([x, np.full(len(x), z_mm)]) @ laser.normal - laser.d_mm
    return np.where(lit, np.exp(-0.5 * (s / sheet_sigma_mm) ** 2) * np.maximum(cos_i, 0.0), 0.0)


def line_centre_px(u_px: np.ndarray, signal: np.ndarray, vision: VisionParams) -> float | None:
    """Where the extraction's fit (its own ``_fit_profiles``) puts the centre of the blurred
    ``signal`` sampled on ``u_px`` (a fine grid), averaged over the pixel phases; None if it fails."""
    if signal.max() <= 0:
        return None
    peak = float(np.round(u_px[np.argmax(signal)]))
    pix = np.arange(-vision.half_window_px, vision.half_window_px + 1)
    prof = np.array([np.interp(peak + pix + ph, u_px, signal) for ph in _PHASES])
    prof *= 200.0 / prof.max()
    zero = np.zeros(len(_PHASES))
    frame = Frame(np.zeros((1, 1)), np.zeros((1, 1)), 255.0, 255.0, 0.0, 1.0, "", False)
    uv, _, _, fitted = _fit_profiles(frame, vision, prof, np.zeros_like(prof, bool), np.ones_like(prof, bool),
                                     zero, zero, np.ones(len(_PHASES)), zero)
    return peak + float(np.mean(uv[fitted, 0] + _PHASES[fitted])) if fitted.any() else None


def on_sheet(cam: Camera, u_px: float, z_mm: float, n: np.ndarray, c: float) -> np.ndarray:
    """The point of the sheet's trace (``n . X = c``) that image column ``u_px`` sees."""
    m, b = _column_lines(cam, np.array([u_px]), z_mm)
    return np.linalg.solve(np.vstack([m[0], n]), np.array([b[0], c]))


def _local_chain(poly: np.ndarray, edge: np.ndarray, radius_mm: float) -> np.ndarray:
    """The section's vertices within ``radius_mm`` of ``edge``, as one open run in polygon order."""
    k = int(np.argmin(np.linalg.norm(poly - edge, axis=1)))
    rolled = np.roll(poly, len(poly) // 2 - k, axis=0)
    near = np.flatnonzero(np.linalg.norm(rolled - edge, axis=1) < radius_mm)
    return rolled[near.min():near.max() + 1]


def _arc(chain: np.ndarray):
    """Arc length along ``chain`` of the point nearest to any X (a closure)."""
    d = np.diff(chain, axis=0)
    length = np.linalg.norm(d, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])

    def at(x: np.ndarray) -> float:
        u = np.clip(np.einsum("ij,ij->i", x - chain[:-1], d) / length ** 2, 0.0, 1.0)
        k = int(np.argmin(np.linalg.norm(chain[:-1] + u[:, None] * d - x, axis=1)))
        return float(cum[k] + u[k] * length[k])
    return at


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scan", required=True, help="a rendered twin scan folder")
    ap.add_argument("--tool", required=True, help="the tool model it was rendered from")
    ap.add_argument("--rig", default="default", help="the rig it was rendered on (for the optics)")
    ap.add_argument("--tooth", type=int, required=True, help="the tool model's tooth index")
    ap.add_argument("--z", type=float, required=True, help="section height, mm")
    ap.add_argument("--half-height-mm", type=float, default=1.0, help="points this far above and below, carried along the helix")
    ap.add_argument("--bin-um", type=float, default=20.0)
    ap.add_argument("--reach-mm", type=float, default=0.3, help="points this far from E")
    ap.add_argument("--along-line", action="store_true",
                    help="also blur the model along the line: the PSF's rows through the helix, mixed at a "
                         "fixed column (the extraction samples along the tilted line normal: this overshoots)")
    ap.add_argument("--fit-floor", type=float, default=VisionParams().fit_floor,
                    help="the modelled extraction's floor (fraction of the peak, VisionParams.fit_floor)")
    a = ap.parse_args()

    t0 = time.perf_counter()
    tool, rig, scan = load_tool(a.tool), load_rig(a.rig), open_scan(a.scan)
    laser, cams = scan.calibration.laser, scan.calibration.cameras
    edge, r_f, c_f = edge_frames(tool, a.z)[a.tooth]
    rate = (math.atan2(*edge_frames(tool, a.z + 1.0)[a.tooth][0][::-1]) - math.atan2(edge[1], edge[0]))
    wear = [w for w in tool.wear if w.tooth == a.tooth and w.z_mm[0] <= a.z <= w.z_mm[1] and w.kind == "chamfer"]
    section = section_mm(tool, a.z)
    chain = _local_chain(section, edge, a.reach_mm + 1.0)
    seg = np.diff(chain, axis=0)
    normals = np.column_stack([seg[:, 1], -seg[:, 0]]) / np.linalg.norm(seg, axis=1)[:, None]  # CCW: outward
    arc = _arc(chain)
    origin = arc(edge + wear[0].a_mm * r_f) if wear else arc(edge)
    towards_land = 1.0 if arc(edge + 0.05 * c_f) > arc(edge + 0.05 * r_f) else -1.0
    corner = f"chamfer {1e3 * wear[0].a_mm:.0f}/{1e3 * wear[0].b_mm:.0f} um, from A" if wear else "sharp, from E"

    # measured: each camera's points near E, carried to the section along the helix
    cloud = build_cloud(scan, None)
    measured = {name: [] for name in cams}
    for line in cloud.per_camera:
        sel = np.abs(line.xyz_mm[:, 2] - a.z) <= a.half_height_mm
        if not sel.any():
            continue
        for x3 in line.xyz_mm[sel]:
            back = rot2(-rate * (x3[2] - a.z))
            to_tool = back @ rot2(math.radians(line.theta_deg))    # machine (at x3's height) -> tool at z
            x = back @ x3[:2]
            if np.linalg.norm(x - edge) > a.reach_mm:
                continue
            n, c, t, p = sheet_trace(laser, rig.optics.projector_mm, x3[2])
            x0 = first_crossing(chain, to_tool @ n, c, to_tool @ t, to_tool @ p)
            if x0 is not None:
                measured[line.camera].append((towards_land * (arc(x0) - origin), float((x - x0) @ (to_tool @ t))))
    t1 = time.perf_counter()

    # modelled: the sheet swept over the corner, every camera's columns on one grid so that
    # the lens's blur along the line (neighbouring rows see the section turned through the
    # helix) can mix neighbouring sweep angles
    vision = dataclasses.replace(VisionParams(), fit_floor=a.fit_floor)
    modelled = {name: [] for name in cams}
    n, c, t, p = sheet_trace(laser, rig.optics.projector_mm, a.z)
    r, alpha, beta = float(np.linalg.norm(edge)), math.atan2(edge[1], edge[0]), math.atan2(n[1], n[0])
    through_e = [alpha - beta + s * math.acos(np.clip(c / r, -1, 1)) for s in (1.0, -1.0)]
    # of the two angles the sheet passes E at, the one it lights the corner at (the other
    # reaches E through the tool), judged on the whole section: the sweep sees only the corner
    closed = np.vstack([section, section[:1]])
    through_e = [th for th in through_e
                 if np.linalg.norm(first_crossing(closed @ rot2(-th).T, n, c, t, p) - rot2(-th) @ edge) < a.reach_mm]
    span, d_th = 1.5 * a.reach_mm / r, math.radians(_SWEEP_STEP_DEG)
    psf = rig.optics.psf_sigma_px
    box = np.ones(int(round(1 / _STEP_PX)) + 1)
    box[[0, -1]] = 0.5
    box /= box.sum()
    for th_e in through_e:
        thetas = th_e + np.arange(-span, span, d_th)
        polys = [(chain @ rot2(-th).T, normals @ rot2(-th).T) for th in thetas]
        x0s = [first_crossing(pm, n, c, t, p) for pm, _ in polys]
        for name, cam in cams.items():
            u0 = np.array([np.nan if x is None else _column(cam, x, a.z) for x in x0s])
            if not np.isfinite(u0).any():
                continue
            u = np.arange(np.nanmin(u0) - _HALF_PX, np.nanmax(u0) + _HALF_PX, _STEP_PX)
            img = np.array([band_signal(pm, nm, a.z, laser, rig.optics.projector_mm, cam,
                                        rig.optics.sheet_sigma_mm, u) for pm, nm in polys])
            if a.along_line:
                # one pixel row is this much turn of the section at the corner
                x_e = np.array([*rot2(-th_e) @ edge, a.z])
                row_rad = (cam.R[2] @ x_e + cam.t[2]) / cam.K[1, 1] * abs(rate)
                img = gaussian_filter1d(img, psf * row_rad / d_th, axis=0, mode="nearest")
                img = uniform_filter1d(img, max(int(round(row_rad / d_th)), 1), axis=0, mode="nearest")
            img = gaussian_filter1d(img, psf / _STEP_PX, axis=1)
            img = np.apply_along_axis(np.convolve, 1, img, box, mode="same")
            for th, x0, row in zip(thetas, x0s, img):
                u_star = None if x0 is None else line_centre_px(u, row, vision)
                if u_star is None:
                    continue
                x0_t = rot2(th) @ x0
                if np.linalg.norm(x0_t - edge) <= a.reach_mm:
                    shift = float((on_sheet(cam, u_star, a.z, n, c) - x0) @ t)
                    modelled[name].append((towards_land * (arc(x0_t) - origin), shift))
    t2 = time.perf_counter()

    print(f"== {a.tool} tooth {a.tooth} at z = {a.z:g} mm ({corner}), scan {a.scan}, rig {a.rig}: "
          f"sheet sigma {1e3 * rig.optics.sheet_sigma_mm:g} um, PSF {rig.optics.psf_sigma_px:g} px; "
          f"points within {a.half_height_mm:g} mm of z carried along the helix (vision {t1 - t0:.0f} s, model {t2 - t1:.0f} s) ==")
    names = list(cams)
    print("arc from the corner um | " + " | ".join(f"{nm}: n  measured um (sd)   model um" for nm in names))
    bins = a.bin_um * 1e-3
    edges = np.arange(-a.reach_mm, a.reach_mm + bins, bins)
    for lo in edges[:-1]:
        cells, any_ = [], False
        for nm in names:
            meas = np.array([s for u, s in measured[nm] if lo <= u < lo + bins])
            mod = np.array([s for u, s in modelled[nm] if lo <= u < lo + bins])
            any_ |= bool(len(meas))
            # the model is shown where the camera's extraction found points: it does not
            # model the extraction's refusals (a line too dim or too grazing)
            cells.append(f"{len(meas):4d}  " + (f"{1e3 * meas.mean():+7.1f} ({1e3 * meas.std():4.1f})" if len(meas) else " " * 14)
                         + "   " + (f"{1e3 * mod.mean():+7.1f}" if len(mod) and len(meas) else "      -"))
        if any_:
            print(f"{1e3 * lo:6.0f} .. {1e3 * (lo + bins):5.0f}     | " + " | ".join(cells))


if __name__ == "__main__":
    main()
