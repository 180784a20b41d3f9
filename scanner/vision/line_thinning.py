"""The reference paper's robust route: threshold, then Zhang-Suen thinning to a 1-px line.

scikit-image's ``skeletonize`` (Zhang-Suen, its 2-D default) is used rather
than OpenCV contrib's ``ximgproc.thinning`` (also Zhang-Suen): measured on the
same full-frame masks, RMS to the true line 0.31 vs 0.35 px, about 6x faster
(bench/bench_vision.py, docs/vision.md).
Centres are the skeleton's pixel centres: integer positions, so the
accuracy is bounded by the pixel grid and the stripe's threshold shape.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from scanner.vision.line import LineCentres, order_along_line
from scanner.vision.params import VisionParams
from scanner.vision.preprocess import Frame, background_stats, line_threshold, otsu_threshold

__all__ = ["extract_thinning", "threshold_mask"]


def threshold_mask(frame: Frame, params: VisionParams) -> np.ndarray:
    """Binary (uint8 0/255) line mask: median-filtered frame above max(Otsu, noise threshold).

    Otsu is the paper's threshold and works on a frame with a line; on a frame
    without one it splits the noise (half the pixels pass, measured), so the
    noise threshold of :func:`line_threshold` is its lower bound.
    """
    if params.median_px:
        img = cv2.medianBlur(frame.image, params.median_px)
        # the filter lowers the noise (and a thin line's peak): threshold on the filtered frame's own
        level, noise = background_stats(img)
        frame = dataclasses.replace(frame, image=img, level_dn=level, noise_dn=noise)
    thr = max(otsu_threshold(frame.image), line_threshold(frame, params))
    return (frame.image > thr).astype(np.uint8) * 255


def extract_thinning(frame: Frame, params: VisionParams) -> LineCentres:
    """Centres as the Zhang-Suen skeleton of the thresholded line (pieces < ``min_chain_px`` dropped)."""
    if frame.problem:
        return LineCentres.empty(frame.problem)
    # imported here: scikit-image brings scipy.ndimage (~0.3 s per pool worker), which the
    # default Gaussian method never needs
    from skimage.morphology import skeletonize

    mask = threshold_mask(frame, params)
    skel = skeletonize(mask > 0).view(np.uint8)
    count, lab, stats, _ = cv2.connectedComponentsWithStats(skel, connectivity=8)
    if count <= 1:
        return LineCentres.empty("no line: nothing above the threshold")
    long_enough = stats[:, cv2.CC_STAT_AREA] >= params.min_chain_px
    long_enough[0] = False
    vv, uu = np.nonzero(long_enough[lab])
    if len(vv) == 0:
        return LineCentres.empty(f"no line: only pieces shorter than {params.min_chain_px} px")
    uv = np.column_stack([uu, vv]).astype(np.float64) + frame.origin  # full-frame positions
    # quality from the contrast of each skeleton pixel: the method has no fit to judge by
    snr = (frame.image[vv, uu].astype(np.float64) - frame.level_dn) / max(frame.noise_dn, 0.5)
    weight = np.clip(snr ** 2 / (snr ** 2 + 100.0), 0.0, 1.0)
    order = order_along_line(uv)
    return LineCentres(uv[order], weight[order])
