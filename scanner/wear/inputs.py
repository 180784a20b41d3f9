"""What the wear analysis reads from geometry, per analysed section.

geometry's ``SectionFit`` / ``ToothFit`` carry these attributes under the same
names, so they are accepted as they are (duck typing: annotations say
``WornSection`` for either); the dataclasses below are for tests, benchmarks
and callers without a geometry fit.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["WornTooth", "WornSection"]


@dataclass
class WornTooth:
    """One tooth in one transverse section (tool frame, mm).

    ``edge_xy_mm`` is the recovered sharp edge E; ``rake_dir`` the unit
    direction r_f of the unworn rake face leaving E inwards, ``clearance_dir``
    the unit c_f of the land leaving E backwards (either None when the scan
    does not see that face). ``rake_window_mm``: length of the straight rake
    face from E (to where the flute curve begins); ``clearance_window_mm``:
    length from E along c_f covering the land and the secondary clearance.
    ``profile_xy_mm`` (optional): the tooth's own dense profile, an open chain
    along the boundary from the flute over the edge to the secondary clearance
    (e.g. points gathered along the helix); when given it is used instead of
    the section's polygon, closed through the axis.
    """

    index: int
    edge_xy_mm: np.ndarray | None
    rake_dir: np.ndarray | None
    clearance_dir: np.ndarray | None
    rake_window_mm: float | None
    clearance_window_mm: float | None
    profile_xy_mm: np.ndarray | None = None


@dataclass
class WornSection:
    """A measured worn transverse section: closed polygon (N, 2) in the tool frame, mm."""

    z_mm: float
    profile_xy_mm: np.ndarray
    teeth: list[WornTooth] = field(default_factory=list)
