"""The result of line extraction and the helpers both methods share."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LineCentres", "order_along_line"]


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
