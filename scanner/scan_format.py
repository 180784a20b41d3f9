"""Recorded scans: the ``regrind-scan/1`` folder format (``docs/formats.md``).

Reading is lazy: :func:`open_scan` parses and validates ``scan.json`` and the
header of every frame (existence, PNG signature, size, bit depth, single
channel) up front, so a broken scan is refused before any analysis starts,
but pixels are decoded only when :meth:`Scan.frame` asks for them.

Every refusal is a :class:`ScanFormatError` whose message is one line naming
the file, the key and the problem.

Project extensions (optional, other tools need not write them): a top-level
``"background": {"cam0": "cam0/background.png", ...}`` object names laser-off
frames used for background subtraction; a cropped frame's entry may carry the
whole frame's statistics, ``"level_dn"``, ``"noise_dn"`` and
``"saturated_share"`` (background subtracted, from every 16th pixel: what the
line search of the whole frame judged by), and ``"reduced_level_dn"`` (the
level of the line search's 4x-reduced frame), so that the crop gives the line
the whole frame gave.
"""
from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, NamedTuple

import cv2
import deflate
import numpy as np

from scanner.calibration import CalibrationError, Camera, HeadCalibration, LaserPlane
from scanner.result_format import read_folder_json
from scanner.toml_schema import one_line, short_repr

__all__ = ["FORMAT", "ScanFormatError", "Step", "Scan", "RecordedCrop", "CROP_STATS", "open_scan", "ScanWriter"]

FORMAT = "regrind-scan/1"
_PNG_SIG = b"\x89PNG\r\n\x1a\n"


class ScanFormatError(ValueError):
    """A recorded scan breaks the contract: ``file: key: problem``."""

    def __init__(self, file: str | Path, key: str, problem: str):
        self.file, self.key, self.problem = str(file), key, problem
        super().__init__(f"{file}: {one_line(key)}: {one_line(problem)}")


# the whole frame's statistics a cropped frame's entry may carry (project extension)
CROP_STATS = ("level_dn", "noise_dn", "saturated_share", "reduced_level_dn")


class RecordedCrop(NamedTuple):
    """A frame recorded as a crop: its pixels, where they start in the whole frame (u0, v0), and the
    whole frame's statistics (:data:`CROP_STATS` -> value; None when the scan does not carry them)."""

    pixels: np.ndarray
    origin: tuple[int, int]
    stats: dict[str, float] | None


@dataclass(frozen=True)
class Step:
    """One axis position: the axis reading and the frame path per camera."""

    index: int
    theta_deg: float
    frames: dict[str, str]  # camera name -> path relative to the scan folder
    origins: dict[str, tuple[int, int]] = field(default_factory=dict)  # camera -> (u0, v0) of a cropped frame
    crop_stats: dict[str, dict[str, float]] = field(default_factory=dict)  # camera -> CROP_STATS of its crop


@dataclass
class Scan:
    """An opened, validated recorded scan. Frames are decoded on demand."""

    folder: Path
    tool_id: str | None
    calibration: HeadCalibration
    steps: list[Step]
    background: dict[str, str] = field(default_factory=dict)
    raw: dict = field(default_factory=dict)  # the parsed scan.json, extra keys included

    @property
    def cameras(self) -> dict[str, Camera]:
        return self.calibration.cameras

    @property
    def laser(self) -> LaserPlane:
        return self.calibration.laser

    def frame(self, step: int, camera: str) -> np.ndarray | None:
        """The image (H, W) uint8 or uint16 of ``camera`` at step index ``step``; None if missing."""
        st = self.steps[step]
        rel = st.frames.get(camera)
        if rel is None:
            return None
        return self._read(rel, f"steps[{step}].frames.{camera}", camera, st.origins.get(camera))

    def frame_window(self, step: int, camera: str) -> np.ndarray | RecordedCrop | None:
        """What was recorded of ``camera`` at step ``step``: the whole image, a :class:`RecordedCrop`,
        or None if missing (the line search reads crops as they are: see ``extract_line``)."""
        st = self.steps[step]
        rel = st.frames.get(camera)
        if rel is None:
            return None
        key = f"steps[{step}].frames.{camera}"
        origin = st.origins.get(camera)
        if origin is None:
            return self._read(rel, key, camera)
        return RecordedCrop(self._read(rel, key, camera, origin, place=False), origin, st.crop_stats.get(camera))

    def background_frame(self, camera: str) -> np.ndarray | None:
        """The laser-off frame of ``camera`` if the scan has one."""
        rel = self.background.get(camera)
        return None if rel is None else self._read(rel, f"background.{camera}", camera)

    def iter_frames(self) -> Iterator[tuple[Step, str, np.ndarray]]:
        """(step, camera, image) in acquisition order, one image in memory at a time."""
        for st in self.steps:
            for cam in st.frames:
                yield st, cam, self.frame(st.index, cam)

    def _read(self, rel: str, key: str, camera: str, origin: tuple[int, int] | None = None,
              place: bool = True) -> np.ndarray:
        """The frame at ``rel``, full size: a crop recorded at ``origin`` is placed on a black frame
        (``place=False``: the crop as recorded)."""
        path = self.folder / rel
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ScanFormatError(path, key, f"frame unreadable ({exc.strerror})") from None
        size = self.cameras[camera].size_px
        ihdr = _ihdr(data)
        if ihdr is not None:  # before decoding: a wrong size never allocates its buffer
            _check_extent(ihdr[:2], size, origin, path, key)
        img = _decode_unfiltered_png(data)
        if img is None:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ScanFormatError(path, key, "frame cannot be decoded as PNG")
        _check_image(img, size, path, key, origin)
        if origin is None or not place:
            return img
        full = np.zeros((size[1], size[0]), img.dtype)  # outside the crop: no laser light worth keeping
        u0, v0 = origin
        full[v0:v0 + img.shape[0], u0:u0 + img.shape[1]] = img
        return full


def _decode_unfiltered_png(data: bytes) -> np.ndarray | None:
    """Decode a greyscale PNG whose rows all use filter type 0, else None.

    Written by hand because decoding is most of the offline analysis' time:
    libpng with zlib takes ~21-30 ms per noisy 2560x1920 frame; inflating the
    unfiltered rows (the scans scanhead writes are unfiltered, see
    :class:`ScanWriter`) with libdeflate 6.6 ms, zlib-ng 8.5, ISA-L 7.6
    (measured with the heap kept, ``keep_frame_memory``). Any other PNG
    (filtered, interlaced, colour: other tools' scans) returns None and goes
    to OpenCV. Integrity: the deflate stream's Adler-32 is checked by the inflate.
    """
    ihdr = _ihdr(data)
    if ihdr is None:
        return None
    w, h, depth, colour, interlace = ihdr
    if colour != 0 or depth not in (8, 16) or interlace != 0:
        return None
    view, parts, i = memoryview(data), [], 8
    while i + 8 <= len(data):
        n = int.from_bytes(data[i:i + 4], "big")
        kind = data[i + 4:i + 8]
        if kind == b"IDAT":
            parts.append(view[i + 8:i + 8 + n])
        elif kind == b"IEND":
            break
        i += 12 + n
    row = 1 + w * depth // 8
    try:  # libdeflate inflates into one buffer of the size given (a longer stream is an error)
        raw = deflate.zlib_decompress(b"".join(parts), h * row)
    except deflate.DeflateError:
        return None
    if len(raw) != h * row:
        return None
    rows = np.frombuffer(raw, np.uint8).reshape(h, row)
    if rows[:, 0].any():
        return None  # filtered rows: leave them to libpng
    pixels = rows[:, 1:]
    if depth == 16:
        return pixels.view(">u2").astype(np.uint16)
    return pixels.copy()  # contiguous, like every other frame


def _check_image(img: np.ndarray, size_px: tuple[int, int], path: Path, key: str,
                 origin: tuple[int, int] | None = None) -> None:
    if img.ndim != 2:
        raise ScanFormatError(path, key, f"frame must be single-channel, has {img.shape[2]} channels")
    if img.dtype not in (np.uint8, np.uint16):
        raise ScanFormatError(path, key, f"frame must be 8 or 16 bit, is {img.dtype}")
    _check_extent((img.shape[1], img.shape[0]), size_px, origin, path, key)


def _check_extent(wh: tuple[int, int], size_px: tuple[int, int], origin: tuple[int, int] | None,
                  path: Path, key: str) -> None:
    """A full frame is the camera's size; a crop at ``origin`` lies inside it."""
    (w, h), (W, H) = wh, size_px
    if origin is None:
        if (w, h) != (W, H):
            raise ScanFormatError(path, key, f"frame is {w}x{h}, camera size is {W}x{H}")
    elif origin[0] + w > W or origin[1] + h > H:
        raise ScanFormatError(path, key, f"crop of {w}x{h} at {list(origin)} reaches outside the camera's {W}x{H}")


def _ihdr(data: bytes) -> tuple[int, int, int, int, int] | None:
    """(width, height, bit depth, colour type, interlace) from a PNG's first 33 bytes; None if not a PNG."""
    if len(data) < 33 or data[:8] != _PNG_SIG or data[12:16] != b"IHDR":
        return None
    w, h, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", data[16:29])
    return w, h, depth, colour, interlace


def _check_png_header(path: Path, key: str, size_px: tuple[int, int], origin: tuple[int, int] | None = None) -> None:
    """Validate a frame from its PNG IHDR only (33 bytes), without decoding pixels."""
    try:
        with open(path, "rb") as f:
            head = f.read(33)
    except FileNotFoundError:
        raise ScanFormatError(path, key, "frame file missing") from None
    except OSError as exc:
        raise ScanFormatError(path, key, f"frame unreadable ({exc.strerror})") from None
    ihdr = _ihdr(head)
    if ihdr is None:
        raise ScanFormatError(path, key, "frame is not a PNG file")
    w, h, depth, colour, _ = ihdr
    if colour != 0:
        raise ScanFormatError(path, key, "frame must be single-channel greyscale PNG")
    if depth not in (8, 16):
        raise ScanFormatError(path, key, f"frame must be 8 or 16 bit, is {depth} bit")
    _check_extent((w, h), size_px, origin, path, key)


def _finite_everywhere(doc: Any, file: Path) -> None:
    """Reject NaN/Infinity anywhere in the document (Python's json accepts them).

    Iterative: a document nested as deep as json allows must not exhaust the stack here.
    """
    stack = [("", doc)]
    while stack:
        key, obj = stack.pop()
        if isinstance(obj, float) and not math.isfinite(obj):
            raise ScanFormatError(file, key or "<top>", f"must be a finite number, got {obj}")
        if isinstance(obj, Mapping):
            stack += [(f"{key}.{k}" if key else str(k), v) for k, v in obj.items()]
        elif isinstance(obj, list):
            stack += [(f"{key}[{i}]", v) for i, v in enumerate(obj)]


def _relative_path(folder: Path, rel: Any, key: str, file: Path) -> str:
    if not isinstance(rel, str) or not rel:
        raise ScanFormatError(file, key, "frame path must be a non-empty string")
    try:
        os.fsencode(rel)  # a lone surrogate cannot name a file
    except UnicodeEncodeError:
        raise ScanFormatError(file, key, f"frame path is not valid unicode, got {rel!r}") from None
    if "\x00" in rel:
        raise ScanFormatError(file, key, f"frame path must not contain NUL, got {rel!r}")
    if os.path.isabs(rel) or ".." in Path(rel).parts:
        raise ScanFormatError(file, key, f"frame path must be relative to the scan folder, got {rel!r}")
    return rel


def _frame_entry(entry: Any, key: str, file: Path) -> tuple[Any, tuple[int, int] | None, dict[str, float] | None]:
    """A step's frame: a path, or a crop ``{"file": path, "origin": [u0, v0]}`` (with, optionally, the
    whole frame's :data:`CROP_STATS`, all or none); (path, origin or None, statistics or None)."""
    if not isinstance(entry, dict):
        return entry, None, None
    if "file" not in entry:
        raise ScanFormatError(file, f"{key}.file", "missing (a cropped frame is {\"file\": path, \"origin\": [u0, v0]})")
    origin = entry.get("origin")
    if (not isinstance(origin, list) or len(origin) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in origin)):
        raise ScanFormatError(file, f"{key}.origin", f"must be [u0, v0], integers >= 0, got {short_repr(origin)}")
    given = [k for k in CROP_STATS if k in entry]
    if given and len(given) < len(CROP_STATS):
        missing = [k for k in CROP_STATS if k not in entry]
        raise ScanFormatError(file, f"{key}.{missing[0]}", f"missing (a crop's frame statistics are all of "
                                                            f"{', '.join(CROP_STATS)} or none)")
    for k in given:
        v = entry[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise ScanFormatError(file, f"{key}.{k}", f"must be a number >= 0, got {short_repr(v)}")
    stats = {k: float(entry[k]) for k in CROP_STATS} if given else None
    return entry["file"], (origin[0], origin[1]), stats


def open_scan(folder: str | Path, check_frames: bool = True) -> Scan:
    """Open and validate a ``regrind-scan/1`` folder (or its ``scan.json``)."""
    folder, file, doc = read_folder_json(folder, "scan.json", ScanFormatError, "a scan folder")
    _finite_everywhere(doc, file)
    for k in ("format", "laser", "cameras", "steps"):
        if k not in doc:
            raise ScanFormatError(file, k, "missing")
    if doc["format"] != FORMAT:
        raise ScanFormatError(file, "format", f"must be {FORMAT!r}, got {short_repr(doc['format'])}")
    tool_id = doc.get("tool_id")
    if tool_id is not None and not isinstance(tool_id, str):
        raise ScanFormatError(file, "tool_id", "must be a string")
    try:
        calib = HeadCalibration.from_dict(doc["laser"], doc["cameras"])
    except CalibrationError as exc:
        raise ScanFormatError(file, exc.key, exc.problem) from None

    steps_doc = doc["steps"]
    if not isinstance(steps_doc, list) or not steps_doc:
        raise ScanFormatError(file, "steps", "must be a non-empty list")
    steps: list[Step] = []
    for i, st in enumerate(steps_doc):
        key = f"steps[{i}]"
        if not isinstance(st, dict):
            raise ScanFormatError(file, key, "must be an object")
        if "theta_deg" not in st:
            raise ScanFormatError(file, f"{key}.theta_deg", "missing")
        theta = st["theta_deg"]
        if isinstance(theta, bool) or not isinstance(theta, (int, float)):
            raise ScanFormatError(file, f"{key}.theta_deg", "must be a number")
        if "frames" not in st:
            raise ScanFormatError(file, f"{key}.frames", "missing")
        frames = st["frames"]
        if not isinstance(frames, dict):
            raise ScanFormatError(file, f"{key}.frames", "must be an object camera -> path")
        paths, origins, crop_stats = {}, {}, {}
        for cam, entry in frames.items():
            if cam not in calib.cameras:
                raise ScanFormatError(file, f"{key}.frames.{cam}", "names a camera not in 'cameras'")
            rel, origin, stats = _frame_entry(entry, f"{key}.frames.{cam}", file)
            paths[cam] = _relative_path(folder, rel, f"{key}.frames.{cam}" + (".file" if origin else ""), file)
            if origin is not None:
                origins[cam] = origin
            if stats is not None:
                crop_stats[cam] = stats
        steps.append(Step(i, float(theta), paths, origins, crop_stats))

    background = doc.get("background", {})
    if not isinstance(background, dict) or any(c not in calib.cameras for c in background):
        raise ScanFormatError(file, "background", "must be an object camera -> path of known cameras")
    for cam, rel in background.items():
        _relative_path(folder, rel, f"background.{cam}", file)

    if check_frames:
        for st in steps:
            for cam, rel in st.frames.items():
                _check_png_header(folder / rel, f"steps[{st.index}].frames.{cam}", calib.cameras[cam].size_px,
                                  st.origins.get(cam))
        for cam, rel in background.items():
            _check_png_header(folder / rel, f"background.{cam}", calib.cameras[cam].size_px)
    return Scan(folder, tool_id, calib, steps, dict(background), doc)


class ScanWriter:
    """Write a ``regrind-scan/1`` folder step by step; ``scan.json`` appears on :meth:`close`.

    Frames go to disk as they arrive (nothing is held in memory); the JSON is
    written to a temporary file and renamed, so a crash never leaves a
    ``scan.json`` that names frames that were not written. Rows are stored
    unfiltered (PNG filter 0): a little smaller than adaptive filtering on
    noisy laser frames and about three times faster to read back.
    """

    def __init__(self, folder: str | Path, calibration: HeadCalibration, tool_id: str | None = None,
                 extra: Mapping[str, Any] | None = None, png_compression: int = 1):
        self.folder = Path(folder)
        self.calibration = calibration
        self.tool_id = tool_id
        self.extra = dict(extra or {})
        self._steps: list[dict] = []
        self._background: dict[str, str] = {}
        self._png = [cv2.IMWRITE_PNG_COMPRESSION, png_compression,
                     cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
        self.folder.mkdir(parents=True, exist_ok=True)
        for cam in calibration.cameras:
            (self.folder / cam).mkdir(exist_ok=True)

    def _write(self, rel: str, img: np.ndarray, camera: str, origin: tuple[int, int] | None = None) -> None:
        _check_image(img, self.calibration.cameras[camera].size_px, self.folder / rel, camera, origin)
        if not cv2.imwrite(str(self.folder / rel), np.ascontiguousarray(img), self._png):
            raise OSError(f"{self.folder / rel}: cannot write frame")

    def add_step(self, theta_deg: float, frames: Mapping[str, np.ndarray | RecordedCrop]) -> int:
        """Write one step's frames (a camera may be absent: a missed trigger).

        A frame is the whole image or a :class:`RecordedCrop` (its pixels written
        as they are, with the ``origin`` form and its statistics, if any).
        """
        i = len(self._steps)
        rels: dict[str, Any] = {}
        for cam, img in frames.items():
            rel = f"{cam}/{i:05d}.png"
            if isinstance(img, RecordedCrop):
                self._write(rel, img.pixels, cam, img.origin)
                rels[cam] = {"file": rel, "origin": [int(img.origin[0]), int(img.origin[1])],
                             **{k: float(img.stats[k]) for k in CROP_STATS if img.stats is not None}}
            else:
                self._write(rel, img, cam)
                rels[cam] = rel
        self._steps.append({"theta_deg": float(theta_deg), "frames": rels})
        return i

    def set_background(self, frames: Mapping[str, np.ndarray]) -> None:
        """Laser-off frames (project extension key ``background``)."""
        for cam, img in frames.items():
            rel = f"{cam}/background.png"
            self._write(rel, img, cam)
            self._background[cam] = rel

    def close(self) -> Path:
        doc: dict[str, Any] = {"format": FORMAT}
        if self.tool_id is not None:
            doc["tool_id"] = self.tool_id
        doc.update(self.calibration.to_dict())
        doc["steps"] = self._steps
        if self._background:
            doc["background"] = self._background
        doc.update(self.extra)
        path = self.folder / "scan.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(doc, indent=1), encoding="utf-8")
        os.replace(tmp, path)
        return path

    def __enter__(self) -> "ScanWriter":
        return self

    def __exit__(self, exc_type, *_: Any) -> None:
        if exc_type is None:
            self.close()
