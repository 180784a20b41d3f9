"""Frame preparation shared by both line methods: checks, background, noise, threshold.

Pure functions over numpy arrays. Intensities stay in the frame's own dtype
(uint8 or uint16) as long as possible: a float copy of a 2560x1920 frame costs
more than the whole Gaussian extraction.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scanner.vision.params import VisionError, VisionParams

__all__ = ["Frame", "FrameStats", "prepare_frame", "frame_stats", "background_stats", "otsu_threshold",
           "line_threshold"]

_NOISE_STRIDE = 16  # background statistics from every 16th pixel: ~19k samples, robust and cheap


@dataclass(frozen=True)
class Frame:
    """A checked frame and what the line methods need to know about it.

    ``image`` is background-subtracted (saturating), ``saturated`` the level
    at and above which a pixel of the *raw* frame is clipped, ``level_dn`` the
    background median and ``noise_dn`` its robust sigma (1.4826 MAD).
    ``problem`` is non-empty when the frame cannot hold a line (dark, washed out).
    ``clipped``: some raw pixel is at the clip level (else no sample can be saturated).
    ``origin`` (u0, v0): where ``image`` starts in the camera's full frame (a window of it:
    the band searched, or a recorded crop); the line methods return full-frame positions.
    ``reduced_level_dn``: the background level of the Gaussian method's reduced frame, when
    known (a recorded crop of a band: the band's); None: the method measures it.
    """

    image: np.ndarray
    raw: np.ndarray
    full_scale: float
    saturated: float
    level_dn: float
    noise_dn: float
    problem: str
    clipped: bool
    origin: tuple[int, int] = (0, 0)
    reduced_level_dn: float | None = None


@dataclass(frozen=True)
class FrameStats:
    """Whole-frame statistics a window of the frame cannot estimate by itself.

    ``level_dn`` and ``noise_dn`` as in :class:`Frame` (background subtracted),
    ``saturated_share``: the share of saturated raw pixels (every 16th).
    ``reduced_level_dn``: the Gaussian method's reduced-frame level where the
    line was searched (a band's; None: not known, measured by the method).
    """

    level_dn: float
    noise_dn: float
    saturated_share: float
    reduced_level_dn: float | None = None


def _check_frame(img: np.ndarray) -> None:
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise VisionError(f"frame must be a 2-D uint8 or uint16 array, got {img.dtype} {list(img.shape)}")


def _check_background(bg: np.ndarray, img: np.ndarray) -> None:
    if bg.shape != img.shape or bg.dtype != img.dtype:
        raise VisionError(f"background frame {bg.dtype} {list(bg.shape)} does not match frame "
                          f"{img.dtype} {list(img.shape)}")


def _full_scale(params: VisionParams, dtype) -> float:
    # full scale is where the sensor clips: a 12-bit camera in 16-bit PNGs clips at 4095, not 65535
    return params.saturation if params.saturation > 0 else float(np.iinfo(dtype).max)


def frame_stats(image: np.ndarray, params: VisionParams, background: np.ndarray | None = None) -> FrameStats:
    """The whole-frame statistics of :func:`prepare_frame`, from every 16th pixel only.

    Exactly the values ``prepare_frame`` finds on the whole frame (the same
    samples, the background subtracted at them alone): what a search of one
    window of the frame, or a recorded crop, needs to judge its pixels as the
    whole frame's search would.
    """
    img = np.asarray(image)
    _check_frame(img)
    sample = img[::_NOISE_STRIDE, ::_NOISE_STRIDE]
    work = sample
    if background is not None:
        bg = np.asarray(background)
        _check_background(bg, img)
        work = cv2.subtract(sample, bg[::_NOISE_STRIDE, ::_NOISE_STRIDE])
    level, noise = background_stats(work, stride=1)
    return FrameStats(level, noise, float(np.mean(sample >= _full_scale(params, img.dtype))))


def prepare_frame(image: np.ndarray, params: VisionParams, background: np.ndarray | None = None,
                  size_px: tuple[int, int] | None = None, origin: tuple[int, int] | None = None,
                  stats: FrameStats | None = None) -> Frame:
    """Check ``image`` (and ``background``), subtract the background, estimate level and noise.

    ``origin``: ``image`` is a window of the camera's frame starting there
    (``background`` then the same window of the laser-off frame), ``size_px``
    still the whole frame's size; ``stats`` the whole frame's
    (:func:`frame_stats`; None: estimated from ``image`` itself). Raises
    :class:`VisionError` for input no frame may be (wrong shape, dtype or
    size); returns a :class:`Frame` whose ``problem`` says why a valid frame
    holds no usable line (all dark, all white).
    """
    img = np.asarray(image)
    _check_frame(img)
    h, w = img.shape
    u0, v0 = origin or (0, 0)
    if size_px is not None:
        if origin is None and (w, h) != tuple(size_px):
            raise VisionError(f"frame is {w}x{h}, camera size is {size_px[0]}x{size_px[1]}")
        if u0 < 0 or v0 < 0 or u0 + w > size_px[0] or v0 + h > size_px[1]:
            raise VisionError(f"window {w}x{h} at {[u0, v0]} reaches outside the frame {size_px[0]}x{size_px[1]}")
    if min(h, w) < 32:
        raise VisionError(f"frame {w}x{h} is too small for line extraction")
    full = sat = _full_scale(params, img.dtype)
    work = img
    if background is not None:
        bg = np.asarray(background)
        _check_background(bg, img)
        work = cv2.subtract(img, bg)
    if stats is None:
        level, noise = background_stats(work)
        washed_out = float(np.mean(img[::_NOISE_STRIDE, ::_NOISE_STRIDE] >= sat))
    else:
        level, noise, washed_out = stats.level_dn, stats.noise_dn, stats.saturated_share
    reduced_level = None if stats is None else stats.reduced_level_dn
    problem = ""
    peak = float(work.max())
    clipped = (peak if work is img else float(img.max())) >= sat
    if washed_out > 0.25:
        problem = "no line: frame is washed out (more than 25% of pixels saturated)"
    elif peak - level < params.min_contrast * full:
        problem = (f"no line: frame has no contrast (background {level:.0f}, max {peak:.0f} of {full:.0f})"
                   if peak > params.min_contrast * full else f"no line: frame is dark (max {peak:.0f} of {full:.0f})")
    return Frame(work, img, full, sat, level, noise, problem, clipped, (int(u0), int(v0)), reduced_level)


def background_stats(image: np.ndarray, stride: int = _NOISE_STRIDE) -> tuple[float, float]:
    """Background median and noise sigma of an image from every ``stride``-th pixel.

    The noise comes from differences of neighbouring samples (1.4826 MAD / sqrt 2),
    so that vignetting or an ambient gradient is not mistaken for noise.
    """
    sample = image[::stride, ::stride].astype(np.float32)
    diff = sample[:, 1:] - sample[:, :-1]
    return float(np.median(sample)), 1.4826 / np.sqrt(2.0) * float(np.median(np.abs(diff)))


def otsu_threshold(image: np.ndarray) -> float:
    """Otsu's threshold of a uint8 or uint16 image (uint16 via a 256-bin histogram)."""
    if image.dtype == np.uint8:
        t, _ = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        return float(t)
    # cv2's Otsu takes uint8/uint16 only in some builds; a 256-bin reduction is exact enough for a threshold
    scale = 256.0 / 65536.0
    t, _ = cv2.threshold((image * scale).astype(np.uint8), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return float(t) / scale


def line_threshold(frame: Frame, params: VisionParams) -> float:
    """Intensity a line pixel must exceed: above background by ``min_snr`` noise sigmas and
    by ``min_contrast`` of full scale.

    Used instead of plain Otsu where the line covers well under 1% of the
    pixels: Otsu then splits the background distribution itself (measured in
    docs/vision.md).
    """
    return frame.level_dn + max(params.min_snr * frame.noise_dn, params.min_contrast * frame.full_scale)
