"""The reference paper's robust route: threshold, then Zhang-Suen thinning to a 1-px line.

scikit-image's ``skeletonize`` (Zhang-Suen, its 2-D default) is used rather
than OpenCV contrib's ``ximgproc.thinning``: measured on the same full-frame
masks it gives the same skeleton (RMS to the true line within 0.01 px of
each other) about 5x faster (bench/bench_vision.py, docs/vision.md).
Centres are the skeleton's pixel centres: integer positions, so the
accuracy is bounded by the pixel grid and the stripe's threshold shape.
"""
from __future__ import annotations

import cv2
import numpy as np
from skimage.morphology import skeletonize

from scanner.vision.line import LineCentres, order_along_line
from scanner.vision.params import VisionParams
from scanner.vision.preprocess import Frame, line_threshold, otsu_threshold

__all__ = ["extract_thinning", "threshold_mask"]


def threshold_mask(frame: Frame, params: VisionParams) -> np.ndarray:
    """Binary (uint8 0/255) line mask: median-filtered frame above max(Otsu, noise threshold).

    Otsu alone is kept as the lower bound the paper used; on a frame where the
    line is a tiny fraction of the pixels it lands inside the background noise,
    so the noise threshold of :func:`line_threshold` decides there.
    """
    img = frame.image
    if params.median_px:
        img = cv2.medianBlur(img, params.median_px)
    thr = max(otsu_threshold(img), line_threshold(frame, params))
    return (img > thr).astype(np.uint8) * 255


def extract_thinning(frame: Frame, params: VisionParams) -> LineCentres:
    """Centres as the Zhang-Suen skeleton of the thresholded line (pieces < ``min_chain_px`` dropped)."""
    if frame.problem:
        return LineCentres.empty(frame.problem)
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
    uv = np.column_stack([uu, vv]).astype(np.float64)
    # quality from the contrast of each skeleton pixel: the method has no fit to judge by
    snr = (frame.image[vv, uu].astype(np.float64) - frame.level_dn) / max(frame.noise_dn, 0.5)
    weight = np.clip(snr ** 2 / (snr ** 2 + 100.0), 0.0, 1.0)
    order = order_along_line(uv)
    return LineCentres(uv[order], weight[order])
