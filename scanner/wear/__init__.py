"""Wear against a reference and stock removal under the three regrinding strategies.

``docs/frames.md`` (stock removal and its strategies) defines every value;
``docs/wear.md`` explains how they are computed. Pure functions over the
measured sections (geometry's SectionFits or :class:`WornSection`).
"""
from scanner.wear.inputs import WornSection, WornTooth
from scanner.wear.reference import Reference, ReferenceMismatchError, WearError, load_reference
from scanner.wear.stock_removal import STRATEGIES, WearParams, measured_teeth, stock_removal, stock_removal_of
from scanner.wear.wear import wear_of, wear_per_tooth

__all__ = ["Reference", "ReferenceMismatchError", "WearError", "load_reference", "STRATEGIES",
           "WearParams", "measured_teeth", "stock_removal", "stock_removal_of", "wear_of", "wear_per_tooth",
           "WornSection", "WornTooth"]
