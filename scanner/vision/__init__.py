"""Vision: laser-line centres, triangulation, two-camera fusion, the organised cloud.

Pure functions over numpy arrays (pixels ``_px``, millimetres ``_mm``,
degrees ``_deg``); the only I/O is :func:`build_cloud` reading frames of a
recorded scan and :func:`write_ply`. Method choices and their measured
reasons: ``docs/vision.md``.
"""
from scanner.vision.cloud_builder import (CloudAccumulator, build_cloud, keep_frame_memory, process_step, process_steps,
                                          record_cropped, recorded_form, step_lines)
from scanner.vision.extract import METHODS, band_around, extract_line
from scanner.vision.fusion import FusionCounts, fuse_lines, order_along_sheet
from scanner.vision.line import LineCentres, Window
from scanner.vision.params import VISION_SCHEMA, VisionError, VisionParams, load_vision_params, vision_params
from scanner.vision.ply import write_ply
from scanner.vision.triangulation import rz, triangulate_eq1, triangulate_line

__all__ = ["CloudAccumulator", "build_cloud", "keep_frame_memory", "process_step", "process_steps", "record_cropped", "recorded_form",
           "step_lines", "METHODS", "band_around", "extract_line", "Window", "FusionCounts", "fuse_lines",
           "order_along_sheet", "LineCentres", "VISION_SCHEMA", "VisionError", "VisionParams",
           "load_vision_params", "vision_params", "write_ply", "rz", "triangulate_eq1", "triangulate_line"]
