"""Geometry of a scanned end mill: sections, recovered edges, teeth, helix (pure functions).

Conventions and the meaning of every value: ``docs/frames.md`` (the contract's geometry, restated).
"""
from scanner.geometry.analyse import GeometryError, GeometryParams, SectionFit, analyse_geometry, fit_section
from scanner.geometry.edges import EdgeParams, FaceFit, ToothFit, fit_tooth
from scanner.geometry.helix import helix_deg
from scanner.geometry.sections import CloudIndex, Section, section_cloud
from scanner.geometry.teeth import CoarseEdge, find_coarse_edges, track_teeth

__all__ = ["GeometryError", "GeometryParams", "SectionFit", "analyse_geometry", "EdgeParams", "FaceFit",
           "ToothFit", "fit_tooth", "fit_section", "helix_deg", "CloudIndex", "Section", "section_cloud",
           "CoarseEdge", "find_coarse_edges", "track_teeth"]
