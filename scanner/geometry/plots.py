"""``--plots DIR``: PNGs of the analysis (matplotlib, Agg canvas, no global pyplot state).

- ``section_<z>.png``: each section's points, the fitted faces extended to the
  recovered edges, with a zoom on every tooth;
- ``edges_unrolled.png``: each tooth's recovered edge unrolled (arc length
  ``R * phi`` over z) with its helix;
- ``cloud.png``: the fused point cloud seen along the axis and from the side.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from scanner.cloud import OrganisedCloud
from scanner.geometry.analyse import SectionFit
from scanner.geometry.edges import ToothFit

__all__ = ["write_plots", "plot_section", "plot_edges_unrolled", "plot_cloud"]

_FACE_COLOURS = {"rake": "tab:red", "clearance": "tab:green"}


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def _draw_faces(ax, tf: ToothFit, to_local=lambda p: p, labels: bool = True) -> None:
    """Each fitted face over its points, dashed where it is extended across the corner to the edge."""
    for name, face in (("rake", tf.rake), ("clearance", tf.clearance)):
        if face is None:
            continue
        t0, t1 = face.window_mm
        t_e = float((tf.edge_xy_mm - face.origin) @ face.u) if tf.edge_xy_mm is not None else t0
        fitted = to_local(np.array([face.point(t) for t in np.linspace(t0, t1, 50)]))
        extended = to_local(np.array([face.point(t) for t in np.linspace(t_e, t0, 10)]))
        ax.plot(*fitted.T, "-", color=_FACE_COLOURS[name], lw=1.5, label=f"{name} face fit" if labels else None)
        ax.plot(*extended.T, "--", color=_FACE_COLOURS[name], lw=1)
    if tf.edge_xy_mm is not None:
        ax.plot(*to_local(tf.edge_xy_mm[None])[0], "kx", ms=9, mew=2, label="recovered edge" if labels else None)


def plot_section(fit: SectionFit, path: str | Path) -> Path:
    """One section: the whole profile, and a zoom on each tooth in its own edge frame."""
    n = len(fit.teeth)
    fig = Figure(figsize=(5 + 3.2 * min(n, 6), 5.2))
    gs = fig.add_gridspec(2, 1 + max(1, math.ceil(min(n, 6) / 2)), width_ratios=[2] + [1] * max(1, math.ceil(min(n, 6) / 2)))
    ax = fig.add_subplot(gs[:, 0])
    p = fit.profile_xy_mm
    if len(p):
        ax.plot(p[:, 0], p[:, 1], ".", ms=2, color="0.4", label=f"section points ({len(p)})")
    for k, tf in enumerate(fit.teeth):
        _draw_faces(ax, tf, labels=k == 0)
        if tf.edge_xy_mm is not None:
            ax.annotate(str(tf.index), tf.edge_xy_mm * 1.06, ha="center", va="center")
    ax.set_aspect("equal")
    ax.set_title(f"z = {fit.z_mm:g} mm")
    ax.set_xlabel("x (mm, tool frame)")
    ax.set_ylabel("y (mm)")
    for k, tf in enumerate(fit.teeth[:6]):
        z = fig.add_subplot(gs[k % 2, 1 + k // 2])
        if tf.edge_xy_mm is None:
            z.set_title(f"tooth {tf.index}: no edge")
            continue
        er = tf.edge_xy_mm / np.linalg.norm(tf.edge_xy_mm)
        et = np.array([-er[1], er[0]])
        local = lambda q, e=tf.edge_xy_mm, er=er, et=et: np.column_stack([(q - e) @ et, (q - e) @ er])  # noqa: E731
        if tf.profile_xy_mm is not None and len(tf.profile_xy_mm):
            lp = local(tf.profile_xy_mm)
            keep = np.hypot(*lp.T) < 1.5
            z.plot(*lp[keep].T, ".", ms=2, color="0.5", label="gathered points")
        _draw_faces(z, tf, local)
        z.set_aspect("equal")
        v = tf.values
        z.set_title(f"tooth {tf.index}: rake {_fmt(v['rake_deg'])} ({tf.n_rake_points} pts), "
                    f"clear. {_fmt(v['clearance_deg'])} ({tf.n_clearance_points})", fontsize=7)
        z.tick_params(labelsize=7)
        z.set_xlabel("along e_t (mm)", fontsize=7)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, Path(path))


def _fmt(v) -> str:
    return "null" if v is None else f"{v:.2f}"


def plot_edges_unrolled(fits: list[SectionFit], doc: dict, path: str | Path) -> Path:
    """Each tooth's recovered edges unrolled: arc length ``R * phi`` over z, with its helix line."""
    fig = Figure(figsize=(7, 5))
    ax = fig.add_subplot()
    helix = {t["index"]: t.get("helix_deg") for t in doc.get("teeth", [])}
    by_tooth: dict[int, list] = {}
    for f in fits:
        for tf in f.teeth:
            if tf.edge_xy_mm is not None:
                by_tooth.setdefault(tf.index, []).append((f.z_mm, math.atan2(tf.edge_xy_mm[1], tf.edge_xy_mm[0]),
                                                          float(np.hypot(*tf.edge_xy_mm))))
    for i, pts in sorted(by_tooth.items()):
        pts.sort()
        z, phi, r = (np.array(a) for a in zip(*pts))
        phi = np.unwrap(phi)
        R = float(np.mean(r))
        line = ax.plot(R * phi, z, "o", label=f"tooth {i}")[0]
        if helix.get(i) is not None and len(z) >= 1:
            zz = np.linspace(z.min(), z.max(), 2) if np.ptp(z) > 0 else z
            s0 = R * phi[0] + math.tan(math.radians(helix[i])) * (zz - z[0])
            ax.plot(s0, zz, "-", color=line.get_color(), lw=1, label=f"helix {helix[i]:.2f} deg")
    ax.set_xlabel("R * edge angle (mm, unrolled)")
    ax.set_ylabel("z (mm)")
    ax.set_title("recovered edges, unrolled")
    ax.grid(True, lw=0.3)
    if by_tooth:
        ax.legend(fontsize=7)
    return _save(fig, Path(path))


def plot_cloud(cloud: OrganisedCloud, path: str | Path, max_points: int = 150_000) -> Path:
    """The fused cloud along the axis (x-y) and from the side (x-z)."""
    pts = cloud.points_mm()
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    fig = Figure(figsize=(11, 5))
    a, b = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    if len(pts):
        a.scatter(pts[:, 0], pts[:, 1], s=0.2, c=pts[:, 2], cmap="viridis", linewidths=0)
        b.scatter(pts[:, 0], pts[:, 2], s=0.2, c=pts[:, 1], cmap="viridis", linewidths=0)
    a.set_aspect("equal")
    a.set_title(f"along the axis ({len(cloud.points_mm())} points)")
    a.set_xlabel("x (mm)")
    a.set_ylabel("y (mm)")
    b.set_title("from the side")
    b.set_xlabel("x (mm)")
    b.set_ylabel("z (mm)")
    fig.tight_layout()
    return _save(fig, Path(path))


def write_plots(cloud: OrganisedCloud, fits: list[SectionFit], doc: dict, out_dir: str | Path) -> list[Path]:
    """All plots of one analysis into ``out_dir`` (created); returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [plot_section(f, out / f"section_{f.z_mm:08.3f}.png") for f in fits]
    files.append(plot_edges_unrolled(fits, doc, out / "edges_unrolled.png"))
    files.append(plot_cloud(cloud, out / "cloud.png"))
    return files
