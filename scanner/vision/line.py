"""The result of line extraction and the helpers both methods share."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["LineCentres", "order_along_line", "continuity_filter"]


@dataclass
class LineCentres:
    """Sub-pixel centres of one laser line in one frame.

    ``uv_px`` (N, 2) (column, row), ordered along the line; ``weight`` (N,)
    quality in [0, 1]; ``reason`` says why the line is empty (never set on a
    non-empty line).
    """

    uv_px: np.ndarray
    weight: np.ndarray
    reason: str = ""

    @classmethod
    def empty(cls, reason: str) -> "LineCentres":
        return cls(np.zeros((0, 2)), np.zeros(0), reason)

    def __len__(self) -> int:
        return len(self.uv_px)


def order_along_line(uv_px: np.ndarray) -> np.ndarray:
    """Indices that order points along the principal axis of their spread.

    The laser line crosses the image once from one side to the other, so the
    principal axis is "along the line" (triangulated lines are re-ordered along
    the sheet in 3-D by the cloud builder anyway).
    """
    if len(uv_px) < 2:
        return np.arange(len(uv_px))
    c = uv_px - uv_px.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    key = c @ vt[0]
    return np.argsort(key, kind="stable")


def continuity_filter(scan: np.ndarray, cross: np.ndarray, chain: np.ndarray, tol_px: float,
                      half_window: int = 4) -> np.ndarray:
    """Mask of points whose ``cross`` coordinate follows the running median of their chain.

    ``scan`` is the coordinate the chain advances along (row for a steep line),
    ``cross`` the centre across it, ``chain`` the chain label of each point. A
    point that jumps from its neighbours (a double peak the fit locked onto, a
    glint) is rejected; the median of a monotone run is its middle value, so a
    smooth line passes untouched.
    """
    keep = np.zeros(len(scan), bool)
    order = np.lexsort((scan, chain))
    ch = chain[order]
    starts = np.flatnonzero(np.r_[True, ch[1:] != ch[:-1]])
    ends = np.r_[starts[1:], len(ch)]
    for a, b in zip(starts, ends):  # one iteration per chain (a handful per frame), not per pixel
        idx = order[a:b]
        med = ndimage.median_filter(cross[idx], size=2 * half_window + 1, mode="nearest")
        keep[idx] = np.abs(cross[idx] - med) <= tol_px
    return keep
