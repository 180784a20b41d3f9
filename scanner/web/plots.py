"""A tool across its regrinds: diameter, runout and wear per finished scan (matplotlib, Agg, no pyplot)."""
from __future__ import annotations

import io

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["plot_tool_series"]


def plot_tool_series(rows) -> bytes:
    """PNG of ``rows`` (history rows of one tool, oldest first)."""
    t = [r.started_utc for r in rows]
    fig = Figure(figsize=(9, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    for ax, key, label in zip(axes, ("diameter_mm", "runout_mm", "wear_mm"),
                              ("diameter (mm)", "runout (mm)", "largest flank wear (mm)")):
        pts = [(ti, getattr(r, key)) for ti, r in zip(t, rows) if getattr(r, key) is not None]
        if pts:
            ax.plot(*zip(*pts), "o-", ms=4)
        else:
            ax.text(0.5, 0.5, "not measured", ha="center", va="center", transform=ax.transAxes, color="0.5")
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
    axes[0].set_title(f"{rows[0].tool_id}: {len(rows)} scan(s)")
    axes[-1].set_xlabel("scan date (UTC)")
    fig.autofmt_xdate()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
