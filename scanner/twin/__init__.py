"""The optical twin: rigs and ray-cast laser frames of a tool model (``docs/twin.md``)."""
from scanner.twin.render import LitCurve, lit_curve, render_frame, true_stripe_px
from scanner.twin.rig import DEFAULT_RIG, Optics, Rig, list_rigs, load_rig, offset_rig
from scanner.twin.trace import Surface

__all__ = ["DEFAULT_RIG", "LitCurve", "Optics", "Rig", "Surface", "lit_curve", "list_rigs", "load_rig",
           "offset_rig", "render_frame", "true_stripe_px"]
