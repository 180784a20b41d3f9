"""``extract_line``: one entry point for both line-centre methods, over the whole frame or a band of it."""
from __future__ import annotations

import numpy as np

import dataclasses

from scanner.vision.line import LineCentres, Window
from scanner.vision.line_gaussian import END_TRIM_PX, REACHES_EDGE, extract_gaussian
from scanner.vision.line_thinning import extract_thinning
from scanner.vision.params import VisionError, VisionParams
from scanner.vision.preprocess import FrameStats, frame_stats, prepare_frame

__all__ = ["extract_line", "Window", "band_around", "crop_of", "METHODS", "LINE_END_TRIM_PX", "BAND_ALIGN_PX"]

METHODS = {"gaussian": extract_gaussian, "thinning": extract_thinning}
# How much of a line's lit length each method loses at the line's ends (px along the line; None: not
# characterised). Where a line ends at a cutting edge, geometry needs it to put a one-face edge back
# where the face ends (scanner.geometry.analyse, _extend_one_face_edges).
LINE_END_TRIM_PX = {"gaussian": END_TRIM_PX, "thinning": None}
# A band starts and ends on this grid: the Gaussian method's 4x-reduced frame and its background
# samples (every 4th reduced pixel) then fall on the whole frame's, pixel for pixel
BAND_ALIGN_PX = 16
# beyond the 4x reduction's reach, a window's pixels are the whole frame's (two 5-tap pyrDowns)
_PYRAMID_REACH_PX = 8
_MIN_WINDOW_PX = 32  # prepare_frame's smallest frame
# a recorded crop's seeds keep this far from its edges (within: its reduced frame is not the whole
# frame's: the pyramid's reach and the 3x3 reduced neighbourhood); the station's crops hold none there
_CROP_RING_PX = _PYRAMID_REACH_PX + 4
_CROP_MARGIN_PX = 8  # beyond the seeds' profiles (reach): seeds keep > _CROP_RING_PX from the crop's edges


def _aligned(lo_u: float, lo_v: float, hi_u: float, hi_v: float, limit: Window) -> Window:
    a = BAND_ALIGN_PX
    return Window(int(max(np.floor(lo_u / a) * a, limit.u0)), int(max(np.floor(lo_v / a) * a, limit.v0)),
                  int(min(np.ceil(hi_u / a) * a, limit.u1)), int(min(np.ceil(hi_v / a) * a, limit.v1)))


def crop_of(centres: LineCentres, size_px: tuple[int, int]) -> Window:
    """What to record of a frame whose line the Gaussian method found: the part around every line
    seed of the search (``reach``) by ``_CROP_MARGIN_PX``, on the 16 px grid, within the window
    searched (the band, or the whole frame of ``size_px``). Searched as a recorded crop with the
    search's statistics, it gives ``centres`` again: the same seeds, none near its edges."""
    r, m = centres.reach, _CROP_MARGIN_PX
    return _aligned(r.u0 - m, r.v0 - m, r.u1 + m, r.v1 + m, centres.window or Window(0, 0, *size_px))


def band_around(uv_px: np.ndarray, size_px: tuple[int, int], margin_px: int) -> Window | None:
    """The band where a line near ``uv_px`` can be: their bounding box grown by ``margin_px``,
    widened outwards to the :data:`BAND_ALIGN_PX` grid, within the frame (None: no points)."""
    uv = np.asarray(uv_px, float)
    uv = uv[np.isfinite(uv).all(axis=1)] if len(uv) else uv
    if len(uv) == 0:
        return None
    w, h = size_px
    a = BAND_ALIGN_PX
    lo = np.floor((uv.min(axis=0) - margin_px) / a) * a
    hi = np.ceil((uv.max(axis=0) + 1 + margin_px) / a) * a
    u0, v0 = (int(max(x, 0)) for x in lo)
    u1, v1 = int(min(hi[0], w)), int(min(hi[1], h))
    return Window(u0, v0, u1, v1) if min(u1 - u0, v1 - v0) >= _MIN_WINDOW_PX else None


def _guard_px(window: Window, size_px: tuple[int, int], params: VisionParams) -> tuple[int, int, int, int]:
    """Margins of a band where a line seed means the line may go on outside it (0 at the frame's edges).

    A point is judged against a brighter line up to ``conflict_px`` across, its
    profile reaches ``half_window_px``, and the reduced frame is exact only
    ``_PYRAMID_REACH_PX`` inside the band: a seed deeper inside sees all the whole
    frame's search would.
    """
    g = int(np.ceil(params.conflict_px)) + params.half_window_px + _PYRAMID_REACH_PX
    w, h = size_px
    return (g if window.u0 > 0 else 0, g if window.v0 > 0 else 0,
            g if window.u1 < w else 0, g if window.v1 < h else 0)


def extract_line(image: np.ndarray, method: str | None = None, params: VisionParams | None = None,
                 background: np.ndarray | None = None, size_px: tuple[int, int] | None = None,
                 band: Window | None = None, origin: tuple[int, int] | None = None,
                 stats: FrameStats | None = None) -> LineCentres:
    """Laser-line centres of one frame, in full-frame pixels.

    ``method`` overrides ``params.method``; ``background`` is a laser-off frame
    of the same camera (subtracted first); ``size_px`` (width, height) is the
    camera's size, checked against the frame. A frame without a usable line
    gives an empty :class:`LineCentres` with the reason; input that is not a
    frame at all raises :class:`VisionError`.

    ``band``: search only this window of the whole frame ``image`` (the Gaussian
    method; thinning searches the whole frame), with the whole frame's level
    and noise. When the line is not found there, or reaches the band's edge (it
    may go on outside), the whole frame is searched instead. A line found
    inside the band is the whole frame's search's, number for number, unless
    the whole frame also holds light outside the band (docs/vision.md).
    ``centres.searched`` says which: ``"band"``, ``"frame"`` or ``"window"``.

    ``origin``: ``image`` is itself a window of the frame starting there (a
    recorded crop: nothing outside it held light); ``background`` is then the
    whole laser-off frame or the same window of it, and ``stats`` the whole
    frame's level and noise (:func:`frame_stats`; None: from the window itself).
    """
    params = params or VisionParams()
    name = method or params.method
    if name not in METHODS:
        raise VisionError(f"unknown line method {name!r}; use one of {sorted(METHODS)}")
    img = np.asarray(image)
    if origin is not None:
        if min(img.shape) < _MIN_WINDOW_PX:  # another tool's crop may be any size; nothing outside held light
            tiny = LineCentres.empty(f"no line: the crop ({img.shape[1]}x{img.shape[0]} px) is too small to hold one")
            tiny.searched = "window"
            return tiny
        win = Window(origin[0], origin[1], origin[0] + img.shape[1], origin[1] + img.shape[0])
        bg = None if background is None else _window_of(np.asarray(background), img, win)
        frame = prepare_frame(img, params, bg, size_px, origin, stats)
        if name == "gaussian":
            w, h = size_px or (win.u1, win.v1)
            ring = tuple(_CROP_RING_PX if inner else 0
                         for inner in (win.u0 > 0, win.v0 > 0, win.u1 < w, win.v1 < h))
            centres = extract_gaussian(frame, params, ring_px=ring)
        else:
            centres = METHODS[name](frame, params)
        centres.searched, centres.window, centres.stats = "window", win, stats
        return centres
    if band is not None and name == "gaussian" and band.area_px() < img.size:
        stats = frame_stats(img, params, background)
        bg = None if background is None else band.of(np.asarray(background))
        frame = prepare_frame(band.of(img), params, bg, size_px, band.origin, stats)
        centres = extract_gaussian(frame, params, _guard_px(band, size_px or img.shape[::-1], params))
        if len(centres):
            centres.searched, centres.window = "band", band
            centres.stats = dataclasses.replace(stats, reduced_level_dn=centres.reduced_level_dn)
            return centres
    centres = METHODS[name](prepare_frame(img, params, background, size_px), params)
    centres.searched = "frame"
    return centres


def _window_of(background: np.ndarray, img: np.ndarray, win: Window) -> np.ndarray:
    """The laser-off pixels under a window: the background as given when it is the window's size."""
    if background.shape == img.shape:
        return background
    if background.ndim != 2 or background.shape[0] < win.v1 or background.shape[1] < win.u1:
        raise VisionError(f"background frame {list(background.shape)} does not cover the window "
                          f"{img.shape[1]}x{img.shape[0]} at {[win.u0, win.v0]}")
    return win.of(background)
