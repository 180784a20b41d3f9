"""The regrind picture of the reference paper's Fig. 10, per tooth, as a PNG.

Left: the tooth's edge unrolled over z -- the recovered sharp edge distance,
the worn tooth's reach and the new edge of each strategy, chipped zones
shaded. Right: the worn corner of every section laid on the same edge
(``E`` at the origin, radial up), with the three strategies' new faces.
Uses matplotlib's object API on an Agg canvas: no pyplot state, no display.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from scanner.wear.frame import ToothSection
from scanner.wear.inputs import WornSection
from scanner.wear.reference import Reference
from scanner.wear.stock_removal import STRATEGIES, MeasuredTeeth, WearParams, measured_teeth

__all__ = ["plot_stock_removal"]

_COLOURS = {"keep_length": "tab:blue", "keep_diameter": "tab:green", "min_removal": "tab:red"}
_LABELS = {"keep_length": "a: keep length", "keep_diameter": "b: keep diameter", "min_removal": "c: min removal"}


def _to_local(ts: ToothSection, p: np.ndarray) -> np.ndarray:
    """Tool frame to the edge's frame: E at the origin, e_r up, e_t to the right."""
    er = ts.edge / np.linalg.norm(ts.edge)
    et = np.array([-er[1], er[0]])
    q = np.asarray(p, float) - ts.edge
    return np.stack([q @ et, q @ er], axis=-1)


def _pair(stock: dict, name: str, index: int) -> tuple[float, float] | None:
    for t in stock["strategies"][name]["teeth"]:
        if t["index"] == index and t["rake_depth_mm"] is not None:
            return t["rake_depth_mm"], t["clearance_depth_mm"]
    return None


def plot_stock_removal(fits: Sequence[WornSection], stock: dict, wear: dict | None, path: str | Path,
                       reference: Reference | None = None, params: WearParams = WearParams(),
                       measured: MeasuredTeeth | None = None) -> Path:
    """Write the figure for :func:`stock_removal`'s block ``stock`` (and the ``wear``
    block, for chipped zones) to ``path``; returns the path. ``measured``: the teeth
    the blocks were computed from (else framed again)."""
    path = Path(path)
    per_tooth = (measured if measured is not None else measured_teeth(fits, reference, params)).per_tooth
    indices = sorted(per_tooth)
    fig = Figure(figsize=(12, 3.6 * max(len(indices), 1)), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(len(indices), 1), 2, squeeze=False)
    chips = {t["index"]: t.get("chipped_zones_mm", []) for t in (wear or {}).get("teeth", [])}
    for row, i in enumerate(indices):
        ax_z, ax_c = axes[row]
        ts = per_tooth[i]
        if isinstance(ts, str):
            ax_z.text(0.5, 0.5, ts, ha="center", va="center", transform=ax_z.transAxes, wrap=True)
            ax_c.set_axis_off()
            continue
        z = np.array([t.z_mm for t in ts])
        order = np.argsort(z)
        sharp = np.array([np.linalg.norm(t.edge) for t in ts])
        reach = np.array([np.hypot(*(t.edge + t.window_xy @ np.stack([t.r_f, t.c_f])).T).max()
                          if len(t.window_xy) else np.nan for t in ts])
        ax_z.plot(z[order], sharp[order], "k--", marker=".", label="sharp edge |E|")
        ax_z.plot(z[order], reach[order], "k-", marker="x", label="worn tooth reach")
        for lo, hi in chips.get(i, []):
            ax_z.axvspan(lo - 0.5, hi + 0.5, color="orange", alpha=0.3, label="chipped")
        ax_c.plot(0, 0, "k+", ms=12)
        for k, t in enumerate(ts):
            ax_c.plot(*_to_local(t, np.vstack([t.local, t.local[:1]])).T, color="0.3", lw=0.8,
                      label="worn sections" if k == 0 else None)
        t0 = ts[0]
        pairs = [p for p in (_pair(stock, n, i) for n in STRATEGIES) if p is not None]
        # zoom on the wear: a few times the farthest new edge from E
        span = max([0.1] + [3.0 * np.linalg.norm(t0.new_edge(*p) - t0.edge) for p in pairs])
        for name in STRATEGIES:
            pair = _pair(stock, name, i)
            if pair is None:
                continue
            new = [np.linalg.norm(t.new_edge(*pair)) for t in ts]
            ax_z.plot(z[order], np.array(new)[order], color=_COLOURS[name], marker="o", ms=3,
                      label=f"{_LABELS[name]} |E'|")
            e_new = t0.new_edge(*pair)
            faces = np.array([e_new + t0.rake_window_mm * t0.r_f, e_new, e_new + t0.clearance_window_mm * t0.c_f])
            ax_c.plot(*_to_local(t0, faces).T, color=_COLOURS[name], lw=1.4,
                      label=f"{_LABELS[name]}: rake {pair[0] * 1e3:.0f} um, clearance {pair[1] * 1e3:.0f} um")
        ax_z.set(xlabel="z (mm)", ylabel="distance from axis (mm)", title=f"tooth {i}: edge unrolled over z")
        lo, hi = ax_z.get_ylim()
        if hi - lo < 0.05:  # an unworn tooth: show it on a wear scale, not its microns of runout
            mid = 0.5 * (lo + hi)
            ax_z.set_ylim(mid - 0.025, mid + 0.025)
        ax_z.ticklabel_format(axis="y", useOffset=False)
        ax_z.legend(fontsize=7, loc="best")
        ax_c.set(xlabel="along e_t (mm)", ylabel="along e_r (mm)", title=f"tooth {i}: worn corner, new faces",
                 xlim=(-span, 0.3 * span), ylim=(-span, 0.3 * span))
        ax_c.set_aspect("equal")
        ax_c.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
