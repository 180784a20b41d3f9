"""The result of line extraction and the helpers both methods share."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["LineCentres", "Window", "order_along_line"]


@dataclass(frozen=True)
class Window:
    """A rectangle of a camera's frame, ``[u0, u1) x [v0, v1)`` in full-frame pixels."""

    u0: int
    v0: int
    u1: int
    v1: int

    @property
    def origin(self) -> tuple[int, int]:
        return self.u0, self.v0

    def of(self, image: np.ndarray) -> np.ndarray:
        return image[self.v0:self.v1, self.u0:self.u1]

    def area_px(self) -> int:
        return (self.u1 - self.u0) * (self.v1 - self.v0)


@dataclass
class LineCentres:
    """Sub-pixel centres of one laser line in one frame.

    ``uv_px`` (N, 2) (column, row), ordered along the line; ``weight`` (N,)
    quality in [0, 1]; ``reason`` says why the line is empty (never set on a
    non-empty line); ``searched``: where (``extract_line``): the whole
    ``"frame"``, a ``"band"`` of it, or a recorded ``"window"``; ``window``
    the band or window (None: the whole frame) and ``stats`` the whole frame's
    level and noise used there (``FrameStats``, with the reduced frame's level
    of a band): what a recorded crop of that window needs to give this line
    again; ``reach`` the rectangle of every line seed of the search (their
    profiles included; None without seeds).
    """

    uv_px: np.ndarray
    weight: np.ndarray
    reason: str = ""
    searched: str = "frame"
    window: Window | None = None
    stats: Any = None
    reach: Window | None = None
    reduced_level_dn: float | None = None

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
