"""Parametric end mill with exact transverse sections and ground truth.

    tool = load_tool("endmill_4f_12")        # profiles/tools/NAME.toml, or a path to a TOML file
    section_mm(tool, z_mm)                   # (N,2) CCW polygon, TOOL frame, exact corners
    signed_distance_mm(tool, p_tool_mm)      # (N,) mm, < 0 inside; d / tool.lipschitz is safe
    tool.bounds_mm, tool.fluted_zone_mm      # (r_max, z_min, z_max), (z0, z1) in the TOOL frame
    truth(tool, z_list_mm)                   # regrind-result/1, exact (stock_removal null)
    truth_stock_removal(tool, z_list_mm)     # the exact stock_removal block against the unworn faces
    result_index(tool, z_first_mm)           # result index of each model tooth

Conventions are geometry.md's: the TOOL frame turns with the rotary axis, a
right-hand tool turns in +phi, the rake face leads (larger phi) and the
clearance face trails. Wear heights and tooth numbers in a tool file are the
model's (own frame along the tool axis, teeth in file order); results number
teeth by increasing edge angle at the first section (:func:`result_index`).
"""
from .model import EndMill, Runout, ToolModelError, ToothSpec, Wear, section_mm, signed_distance_mm
from .presets import list_tools, load_tool
from .truth import result_index, truth, truth_stock_removal

__all__ = ["EndMill", "ToothSpec", "Runout", "Wear", "ToolModelError", "load_tool", "list_tools",
           "section_mm", "signed_distance_mm", "truth", "truth_stock_removal", "result_index"]
