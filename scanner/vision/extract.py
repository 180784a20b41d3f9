"""``extract_line``: one entry point for both line-centre methods."""
from __future__ import annotations

import numpy as np

from scanner.vision.line import LineCentres
from scanner.vision.line_gaussian import END_TRIM_PX, extract_gaussian
from scanner.vision.line_thinning import extract_thinning
from scanner.vision.params import VisionError, VisionParams
from scanner.vision.preprocess import prepare_frame

__all__ = ["extract_line", "METHODS", "LINE_END_TRIM_PX"]

METHODS = {"gaussian": extract_gaussian, "thinning": extract_thinning}
# How much of a line's lit length each method loses at the line's ends (px along the line; None: not
# characterised). Where a line ends at a cutting edge, geometry needs it to put a one-face edge back
# where the face ends (scanner.geometry.analyse, _extend_one_face_edges).
LINE_END_TRIM_PX = {"gaussian": END_TRIM_PX, "thinning": None}


def extract_line(image: np.ndarray, method: str | None = None, params: VisionParams | None = None,
                 background: np.ndarray | None = None, size_px: tuple[int, int] | None = None) -> LineCentres:
    """Laser-line centres of one frame.

    ``method`` overrides ``params.method``; ``background`` is a laser-off frame
    of the same camera (subtracted first); ``size_px`` (width, height) is the
    camera's size, checked against the frame. A frame without a usable line
    gives an empty :class:`LineCentres` with the reason; input that is not a
    frame at all raises :class:`VisionError`.
    """
    params = params or VisionParams()
    name = method or params.method
    if name not in METHODS:
        raise VisionError(f"unknown line method {name!r}; use one of {sorted(METHODS)}")
    frame = prepare_frame(image, params, background, size_px)
    return METHODS[name](frame, params)
