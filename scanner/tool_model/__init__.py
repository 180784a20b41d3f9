"""Parametric end mill with exact transverse sections and ground truth.

``load_tool(name)`` reads a preset from ``profiles/tools/``; ``section_mm`` gives
the exact section polygon at a TOOL-frame height, ``signed_distance_mm`` the
vectorised signed distance the twin ray-casts, and ``truth`` /
``truth_stock_removal`` what a perfect analysis reports (``regrind-result/1``).
"""
from .model import EndMill, Runout, ToolModelError, ToothSpec, Wear, section_mm, signed_distance_mm
from .presets import list_tools, load_tool

__all__ = ["EndMill", "ToothSpec", "Runout", "Wear", "ToolModelError", "load_tool", "list_tools",
           "section_mm", "signed_distance_mm"]
from .truth import result_index, truth, truth_stock_removal  # noqa: E402

__all__ += ["truth", "truth_stock_removal", "result_index"]
