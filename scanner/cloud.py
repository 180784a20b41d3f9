"""The organised point cloud: what vision hands to geometry.

One :class:`LaserLine` per (step, camera), ordered along the line, plus one
fused line per step. Keeping the organisation (which step, which axis angle,
which pixel) is what lets geometry section the cloud the reference paper's
way: on each laser line take the two points straddling a height.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LaserLine", "OrganisedCloud"]


@dataclass
class LaserLine:
    """The 3-D points of one laser line.

    ``xyz_mm`` (N, 3) in the tool frame, ordered along the line; ``uv_px``
    (N, 2) the sub-pixel line centre they come from (NaN where a fused point
    has no single source pixel); ``weight`` (N,) quality in [0, 1].
    ``camera`` is a camera name or ``"fused"``. An empty line carries the
    ``reason`` it is empty ("no line found", "frame missing", ...).
    """

    step: int
    theta_deg: float
    camera: str
    xyz_mm: np.ndarray
    uv_px: np.ndarray
    weight: np.ndarray
    reason: str = ""

    def __post_init__(self) -> None:
        n = len(self.xyz_mm)
        if self.xyz_mm.shape != (n, 3) or self.uv_px.shape != (n, 2) or self.weight.shape != (n,):
            raise ValueError(f"LaserLine step {self.step} {self.camera}: inconsistent array shapes")

    @classmethod
    def empty(cls, step: int, theta_deg: float, camera: str, reason: str) -> "LaserLine":
        return cls(step, theta_deg, camera, np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0), reason)

    def __len__(self) -> int:
        return len(self.xyz_mm)


@dataclass
class OrganisedCloud:
    """All lines of a scan: ``fused`` has one line per step in acquisition order."""

    fused: list[LaserLine]
    per_camera: list[LaserLine] = field(default_factory=list)
    stats: dict = field(default_factory=dict)  # counts: disagreements, missing frames, ...

    def points_mm(self) -> np.ndarray:
        """All fused points (M, 3), tool frame."""
        parts = [ln.xyz_mm for ln in self.fused if len(ln)]
        return np.concatenate(parts) if parts else np.zeros((0, 3))
