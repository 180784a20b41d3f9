"""Planar calibration targets of ``regrind-calib/1``: object points, detection, printed pattern.

Object coordinates are OpenCV's (``../shared/spec/formats.md``): on the printed
face ``z = 0``, object ``+z`` into the plate. A chessboard's inner corner
``(i, j)`` is at ``(i s, j s, 0)`` and the square ``[0, s] x [0, s]`` is
black; a ChArUco board's corners are ``board.getChessboardCorners()``.
Detection returns, per frame, the corners found (ids, object points and
sub-pixel image points) or None.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

__all__ = ["Detection", "Target", "target_from_doc"]

#: Fewest corners a view must show: eight spread over two rows at least fix a homography well.
MIN_CORNERS = 8
_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE  # not CALIB_CB_EXHAUSTIVE: that alone can take minutes per frame


@dataclass(frozen=True)
class Detection:
    """Corners of the target found in one frame."""

    ids: np.ndarray          # (N,) int corner ids (chessboard: j * cols + i)
    object_mm: np.ndarray    # (N, 3)
    image_px: np.ndarray     # (N, 2) sub-pixel (u, v)


@dataclass(frozen=True)
class Target:
    """A chessboard (``inner_corners``) or a ChArUco board (``squares``, ``marker_mm``, ``dictionary``)."""

    kind: str                     # "chessboard" | "charuco"
    grid: tuple[int, int]         # chessboard: inner corners (cols, rows); charuco: squares (cols, rows)
    square_mm: float
    marker_mm: float = 0.0
    dictionary: str = ""

    @cached_property
    def board(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.grid, self.square_mm, self.marker_mm, d)

    @cached_property
    def corners_mm(self) -> np.ndarray:
        """Object points of every corner id (N, 3)."""
        if self.kind == "charuco":
            return np.asarray(self.board.getChessboardCorners(), float).reshape(-1, 3)
        cols, rows = self.grid
        j, i = np.mgrid[0:rows, 0:cols]
        return np.column_stack([i.ravel() * self.square_mm, j.ravel() * self.square_mm, np.zeros(cols * rows)])

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        """The printed pattern's box on the face: (x0, y0, x1, y1)."""
        s = self.square_mm
        if self.kind == "charuco":
            return 0.0, 0.0, self.grid[0] * s, self.grid[1] * s
        return -s, -s, self.grid[0] * s, self.grid[1] * s

    def reflectance(self, xy_mm: np.ndarray, footprint_mm: np.ndarray | None = None) -> np.ndarray:
        """1 on white print, 0 on black, at object points (N, 2); NaN outside the pattern.

        The squares are exact: with ``footprint_mm`` (N, 2), the widths of a
        box about each point along object x and y, their average over that
        box (what an area sample sees; the twin renders with it). A ChArUco
        marker's cells come from OpenCV's own ``generateImage`` (nearest texel).
        """
        x, y = xy_mm[:, 0], xy_mm[:, 1]
        x0, y0, x1, y1 = self.extent_mm
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        s = self.square_mm
        w = np.zeros_like(xy_mm) if footprint_mm is None else footprint_mm
        # squares: white where floor(x/s) + floor(y/s) is odd, i.e. where the two square waves differ
        white = 0.5 * (1.0 - _box_square_wave(x, s, w[:, 0]) * _box_square_wave(y, s, w[:, 1]))
        if self.kind == "charuco":
            # markers sit centred in the white squares
            cx, cy = (np.floor(x / s) + 0.5) * s, (np.floor(y / s) + 0.5) * s
            in_marker = (np.abs(x - cx) < 0.5 * self.marker_mm) & (np.abs(y - cy) < 0.5 * self.marker_mm)
            tex = self._texture(40.0 * max(1.0, 2.5 / s))
            c = np.clip((x * tex.shape[1] / (self.grid[0] * s)).astype(int), 0, tex.shape[1] - 1)
            r = np.clip((y * tex.shape[0] / (self.grid[1] * s)).astype(int), 0, tex.shape[0] - 1)
            white = np.where(in_marker & (white > 0.5), tex[r, c], white)
        return np.where(inside, white, np.nan)

    def white_mask(self, xy_mm: np.ndarray, margin_mm: float) -> np.ndarray:
        """True at object points (N, 2) on white print at least ``margin_mm`` from any black."""
        ok = self.reflectance(xy_mm) == 1.0
        angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
        for r in (0.5 * margin_mm, margin_mm):
            for a in angles:
                ok &= self.reflectance(xy_mm + r * np.array([np.cos(a), np.sin(a)])) == 1.0
        return ok

    def _texture(self, pixels_per_mm: float) -> np.ndarray:
        key = round(pixels_per_mm, 6)
        cache = self.__dict__.setdefault("_textures", {})
        if key not in cache:
            w = int(round(self.grid[0] * self.square_mm * pixels_per_mm))
            h = int(round(self.grid[1] * self.square_mm * pixels_per_mm))
            cache[key] = (self.board.generateImage((w, h), marginSize=0, borderBits=1) > 127).astype(float)
        return cache[key]

    def detect(self, image: np.ndarray) -> Detection | None:
        """The target's corners in a frame (8 or 16 bit), or None where it is not seen well enough."""
        img = image if image.dtype == np.uint8 else (image.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
        if self.kind == "charuco":
            return self._detect_charuco(img)
        return self._detect_chessboard(img)

    def _detect_charuco(self, img: np.ndarray) -> Detection | None:
        detector = cv2.aruco.CharucoDetector(self.board)
        corners, ids, _, _ = detector.detectBoard(img)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        ids = ids.ravel().astype(int)
        obj = self.corners_mm[ids]
        if _collinear(obj):
            return None
        return Detection(ids, obj, self._refine(img, corners.reshape(-1, 2), ids))

    def _refine(self, img: np.ndarray, uv: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """Corners refined by ``cv2.cornerSubPix`` over a window of 0.3 square each side.

        The detectors' own corners are ~0.2 px rms off on the twin's frames;
        the saddle-point refinement brings them to the noise's ~0.05 px. The
        window stays inside the four squares about the corner and, on a
        ChArUco board, off the markers (their edges would pull the saddle).
        """
        square_px = self._square_px(uv, ids)
        half = 0.3 * square_px
        if self.kind == "charuco":
            half = min(half, 0.8 * 0.5 * (self.square_mm - self.marker_mm) / self.square_mm * square_px)
        win = max(2, int(half))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        out = cv2.cornerSubPix(img, np.ascontiguousarray(uv, np.float32).reshape(-1, 1, 2), (win, win), (-1, -1),
                               crit)
        return out.reshape(-1, 2).astype(np.float64)

    def _square_px(self, uv: np.ndarray, ids: np.ndarray) -> float:
        """Median image distance between corners one square apart."""
        obj = self.corners_mm[ids][:, :2]
        d_obj = np.linalg.norm(obj[:, None] - obj[None], axis=2)
        near = np.isclose(d_obj, self.square_mm)
        d_img = np.linalg.norm(uv[:, None] - uv[None], axis=2)
        return float(np.median(d_img[near])) if near.any() else 10.0

    def _detect_chessboard(self, img: np.ndarray) -> Detection | None:
        cols, rows = self.grid
        found, corners = cv2.findChessboardCornersSB(img, (cols, rows), flags=_SB_FLAGS)
        if not found:
            return None
        uv = corners.reshape(rows, cols, 2).astype(np.float64)
        uv = self._orient(img, uv)
        if uv is None:
            return None
        ids = np.arange(cols * rows)
        return Detection(ids, self.corners_mm, self._refine(img, uv.reshape(-1, 2), ids))

    def _orient(self, img: np.ndarray, uv: np.ndarray) -> np.ndarray | None:
        """The detector's grid (rows, cols, 2) put in object order, or None if it cannot be told.

        The detector may start at any corner. The printed face seen from the
        front keeps the object frame's handedness in the image (object ``+z``
        points away from the camera), and the square between corners (0, 0)
        and (1, 1) is black; a board with ``cols + rows`` even looks the same
        turned by 180 degrees and is refused on load.
        """
        for cand in (uv, uv[::-1, ::-1], uv[::-1, :], uv[:, ::-1]):
            ex, ey = cand[0, 1] - cand[0, 0], cand[1, 0] - cand[0, 0]
            if ex[0] * ey[1] - ex[1] * ey[0] <= 0:
                continue
            centre = cand[:2, :2].reshape(-1, 2).mean(axis=0)
            out = cand[-2:, -2:].reshape(-1, 2).mean(axis=0)  # the last quad: opposite colour when flipped
            v_in, v_out = _sample(img, centre), _sample(img, out)
            if v_in < v_out:  # the first quad's square is the darker one: black
                return cand
        return None


def _box_square_wave(x: np.ndarray, period_half: float, width: np.ndarray) -> np.ndarray:
    """``+1`` on even squares, ``-1`` on odd ones along one axis, averaged over a box of ``width`` about ``x``.

    Exact for a box narrower than a square: only the nearest edge is in it, and
    a step averaged over a box is a linear ramp.
    """
    edge = np.round(x / period_half) * period_half
    right = 1.0 - 2.0 * (np.round(x / period_half) % 2)  # the value just right of that edge
    with np.errstate(divide="ignore", invalid="ignore"):
        ramp = np.where(width > 0, np.clip(2.0 * (x - edge) / width, -1.0, 1.0), np.where(x >= edge, 1.0, -1.0))
    return right * ramp


def _sample(img: np.ndarray, uv: np.ndarray) -> float:
    u, v = int(round(uv[0])), int(round(uv[1]))
    patch = img[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2]
    return float(patch.mean()) if patch.size else 0.0


def _collinear(obj: np.ndarray) -> bool:
    centred = obj[:, :2] - obj[:, :2].mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[-1] < 1e-6 * max(s[0], 1e-12))


def target_from_doc(doc: dict, fail) -> Target:
    """The ``target`` object of ``capture.json``; ``fail(key, problem)`` raises the caller's error."""
    if not isinstance(doc, dict):
        fail("target", "must be an object")
    kind = doc.get("type")
    if kind not in ("chessboard", "charuco"):
        fail("target.type", f"must be 'chessboard' or 'charuco', got {kind!r}")
    grid_key = "inner_corners" if kind == "chessboard" else "squares"
    grid = doc.get(grid_key)
    if (not isinstance(grid, list) or len(grid) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 2 for v in grid)):
        fail(f"target.{grid_key}", "must be [cols, rows], integers >= 2")
    if max(grid) > 200:
        fail(f"target.{grid_key}", "more than 200 per side is not a printed target")
    square = _positive(doc, "square_mm", fail)
    if kind == "chessboard":
        if (grid[0] + grid[1]) % 2 == 0:
            fail("target.inner_corners", f"{grid} looks the same turned by 180 degrees (cols + rows even): "
                                         "its x axis cannot be told; use one odd and one even count")
        return Target("chessboard", (grid[0], grid[1]), square)
    marker = _positive(doc, "marker_mm", fail)
    if marker >= square:
        fail("target.marker_mm", f"must be smaller than square_mm ({square}), got {marker}")
    name = doc.get("dictionary")
    if not isinstance(name, str) or not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        fail("target.dictionary", f"must name a cv2.aruco predefined dictionary (e.g. DICT_4X4_100), got {name!r}")
    target = Target("charuco", (grid[0], grid[1]), square, marker, name)
    needed = (grid[0] * grid[1]) // 2
    size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
    if needed > size:
        fail("target.dictionary", f"{name} has {size} markers, the board needs {needed}")
    return target


def _positive(doc: dict, key: str, fail) -> float:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
        fail(f"target.{key}", f"must be a positive number (mm), got {v!r}")
    return float(v)
