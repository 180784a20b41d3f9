"""How a head reads a worn corner: the corner fit's legs against the true ones, calibrated.

The corner fit (:mod:`scanner.wear.blur`) models the optics as an isotropic blur. The
laser sheet's thickness is not that (``docs/wear.md``): where the band straddles two
faces of a short chamfer, its image is lopsided, and the fitted legs come out off by
up to 15 um, the same way on every section and scan of that corner -- a bias, not
noise. It depends on the head (sheet, lens, camera angles), the tooth's faces and the
scan step (how far points are carried along the helix), and smoothly on the legs.

So, like any measuring instrument against a standard, the head is calibrated on an
artefact with known chamfers (a tool of the family with a chamfer of different legs in
every band of every tooth): the legs the analysis reads are fitted as

    read = true + bias(true),  bias = c . [1, u, v, u^2, uv, v^2],  u = s / a,  v = s / b

(``s``: the calibration's edge blur; the bias grows as a leg nears the blur), one
coefficient vector per leg. An analysis then takes the true legs as the solution of
``read(true) = fitted`` (:meth:`CornerResponse.true_legs_mm`). Outside the calibrated
legs the bias is held at the range's edge. Pure functions; lengths mm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from scanner.toml_schema import Field, ListOf, SchemaError, Table, load_toml

__all__ = ["CornerResponse", "CornerSample", "fit_corner_response", "load_corner_response",
           "corner_response_toml"]

_SE_FLOOR_MM = 0.001   # a sample's weight is at most that of a leg known to 1 um


@dataclass(frozen=True)
class CornerSample:
    """One calibration section of one tooth: the artefact's legs and what the fit read."""

    true_mm: tuple[float, float]
    read_mm: tuple[float, float]
    se_mm: tuple[float, float]
    z_mm: float = 0.0
    tooth: int = 0


@dataclass(frozen=True)
class CornerResponse:
    """The head's bias on a straight chamfer's legs ``(a, b)`` (a along the rake face, b along
    the clearance face), for one tooth form and scan step."""

    description: str
    step_deg: float
    edge_blur_mm: float               # the calibration scans' edge blur: the unit of u, v
    rake_deg: float                   # the artefact's tooth
    clearance_deg: float
    legs_mm: tuple[float, float]      # calibrated range of the true legs
    bias_a: tuple[float, ...]         # coefficients (mm) of [1, u, v, u^2, uv, v^2]
    bias_b: tuple[float, ...]
    rms_mm: tuple[float, float]       # the fit's residuals, per leg
    angle_tol_deg: float = 3.0        # applied to teeth this close to the artefact's angles
    blur_tol: float = 0.25            # and to scans whose edge blur is this close (relative)
    samples: tuple[CornerSample, ...] = ()

    def read_mm(self, a_mm: float, b_mm: float) -> tuple[float, float]:
        """The legs the corner fit reads, on average, of a chamfer ``(a_mm, b_mm)``."""
        f = _basis(np.array([[a_mm, b_mm]]), self.edge_blur_mm, self.legs_mm)[0]
        return a_mm + float(f @ self.bias_a), b_mm + float(f @ self.bias_b)

    def true_legs_mm(self, a_read_mm: float, b_read_mm: float,
                     se_mm: tuple[float | None, float | None] = (None, None)
                     ) -> tuple[float, float, float | None, float | None]:
        """The chamfer whose reading is ``(a_read_mm, b_read_mm)``, and the read legs' 1-sigma
        carried through the response (None stays None).

        Solved by fixed-point iteration ``x <- read - bias(x)``: a contraction where the bias
        changes by less than a change of the legs (the shipped responses: at most 0.25 of it).
        Raises ``ValueError`` where it does not converge or a leg comes out under half the
        shortest calibrated one (no chamfer the response knows reads so)."""
        m = np.array([a_read_mm, b_read_mm], float)
        x = m.copy()
        for _ in range(100):
            nxt = m - (np.array(self.read_mm(*x)) - x)
            step, x = float(np.abs(nxt - x).max()), nxt
            if step < 1e-8 or x.min() < 0.5 * self.legs_mm[0]:
                break
        else:
            step = math.inf
        if step >= 1e-8 or x.min() < 0.5 * self.legs_mm[0]:
            raise ValueError(f"no chamfer the response was calibrated on reads {1e3 * a_read_mm:.1f}/"
                             f"{1e3 * b_read_mm:.1f} um")
        a, b = float(x[0]), float(x[1])
        if se_mm[0] is None or se_mm[1] is None:
            return a, b, None, None
        h = 1e-5
        jac = np.column_stack([(np.array(self.read_mm(a + h, b)) - self.read_mm(a - h, b)) / (2 * h),
                               (np.array(self.read_mm(a, b + h)) - self.read_mm(a, b - h)) / (2 * h)])
        inv = np.linalg.inv(jac)
        cov = inv @ np.diag(np.square(se_mm)) @ inv.T
        return a, b, float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1]))

    def not_for_scan(self, step_deg: float | None = None, edge_blur_mm: float | None = None) -> str | None:
        """Why this response does not apply to a scan of that step and edge blur (None: not
        checked), or None."""
        # a scan's step is measured from its axis readings: within 1 % is the same step
        if step_deg is not None and abs(step_deg - self.step_deg) > 0.01 * self.step_deg:
            return f"it was calibrated at a {self.step_deg:g} deg step, the scan has {step_deg:g} deg"
        if edge_blur_mm is not None and abs(edge_blur_mm / self.edge_blur_mm - 1.0) > self.blur_tol:
            return (f"the scan's edge blur {1e3 * edge_blur_mm:.1f} um is more than {100 * self.blur_tol:g} % "
                    f"off the calibration's {1e3 * self.edge_blur_mm:.1f} um")
        return None

    def not_for_tooth(self, rake_deg: float, clearance_deg: float) -> str | None:
        """Why this response does not apply to a tooth of these angles, or None."""
        for name, got, own in (("rake", rake_deg, self.rake_deg), ("clearance", clearance_deg, self.clearance_deg)):
            if abs(got - own) > self.angle_tol_deg:
                return (f"its {name} {got:.1f} deg is more than {self.angle_tol_deg:g} deg off the calibration "
                        f"artefact's {own:g} deg")
        return None


def _basis(true: np.ndarray, blur_mm: float, legs_mm: tuple[float, float]) -> np.ndarray:
    """The model's terms for legs ``true`` (N, 2), each leg held inside the calibrated ``legs_mm``."""
    lo, hi = legs_mm
    u = blur_mm / np.clip(true[:, 0], lo, hi)
    v = blur_mm / np.clip(true[:, 1], lo, hi)
    return np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])


def fit_corner_response(samples: Sequence[CornerSample], edge_blur_mm: float, step_deg: float,
                        rake_deg: float, clearance_deg: float, description: str = "",
                        min_samples: int = 12) -> CornerResponse:
    """The response that fits the calibration samples (weighted by their legs' 1-sigma).

    Raises ``ValueError`` with fewer than ``min_samples`` samples or legs spanning less than
    a factor of 2: the six coefficients per leg would not be determined."""
    if len(samples) < min_samples:
        raise ValueError(f"a corner response needs at least {min_samples} calibration sections with a "
                         f"chamfer read, got {len(samples)}")
    if not edge_blur_mm > 0:
        raise ValueError(f"edge_blur_mm must be > 0, got {edge_blur_mm}")
    true = np.array([s.true_mm for s in samples], float)
    read = np.array([s.read_mm for s in samples], float)
    se = np.maximum(np.array([s.se_mm for s in samples], float), _SE_FLOOR_MM)
    legs = (float(true.min()), float(true.max()))
    if legs[1] < 2.0 * legs[0]:
        raise ValueError(f"the calibration legs span {1e3 * legs[0]:.0f}-{1e3 * legs[1]:.0f} um: "
                         "at least a factor of 2 is needed")
    basis = _basis(true, edge_blur_mm, legs)
    coef, rms = [], []
    for k in range(2):
        w = 1.0 / se[:, k]
        c, *_ = np.linalg.lstsq(basis * w[:, None], (read[:, k] - true[:, k]) * w, rcond=None)
        coef.append(tuple(float(v) for v in c))
        rms.append(float(np.sqrt(np.mean((basis @ c - (read[:, k] - true[:, k])) ** 2))))
    return CornerResponse(description, float(step_deg), float(edge_blur_mm), float(rake_deg),
                          float(clearance_deg), legs, coef[0], coef[1], (rms[0], rms[1]),
                          samples=tuple(samples))


_PAIR = Field(list, length=2, item=Field(float, min=0.0), unit="mm")
_SCHEMA = Table({
    "description": Field(str, default=""),
    "step_deg": Field(float, gt=0.0, max=90.0, unit="deg", doc="the scan step it was calibrated at"),
    "edge_blur_mm": Field(float, gt=0.0, max=1.0, unit="mm", doc="the calibration scans' edge blur"),
    "rake_deg": Field(float, min=-45.0, max=45.0, unit="deg"),
    "clearance_deg": Field(float, min=0.0, max=45.0, unit="deg"),
    "angle_tol_deg": Field(float, gt=0.0, max=45.0, default=3.0, unit="deg"),
    "blur_tol": Field(float, gt=0.0, max=1.0, default=0.25),
    "legs_mm": Field(list, length=2, item=Field(float, gt=0.0), unit="mm"),
    "bias_a_mm": Field(list, length=6, item=float, unit="mm"),
    "bias_b_mm": Field(list, length=6, item=float, unit="mm"),
    "rms_mm": _PAIR,
    "sample": ListOf(Table({"true_mm": _PAIR, "read_mm": _PAIR, "se_mm": _PAIR,
                            "z_mm": Field(float, default=0.0), "tooth": Field(int, min=0, default=0)}),
                     required=False),
})


def load_corner_response(path: str | Path) -> CornerResponse:
    """Read and validate a corner-response TOML (:func:`corner_response_toml` writes one)."""
    d = load_toml(path, _SCHEMA)
    if not d["legs_mm"][0] < d["legs_mm"][1]:
        raise SchemaError(str(path), "legs_mm", f"must be increasing, got {d['legs_mm']}")
    samples = tuple(CornerSample(tuple(s["true_mm"]), tuple(s["read_mm"]), tuple(s["se_mm"]), s["z_mm"], s["tooth"])
                    for s in d.get("sample", []))
    return CornerResponse(d["description"], d["step_deg"], d["edge_blur_mm"], d["rake_deg"], d["clearance_deg"],
                          tuple(d["legs_mm"]), tuple(d["bias_a_mm"]), tuple(d["bias_b_mm"]), tuple(d["rms_mm"]),
                          d["angle_tol_deg"], d["blur_tol"], samples)


def corner_response_toml(r: CornerResponse) -> str:
    """The response as TOML, its calibration samples included (what it was fitted on)."""
    def num(v: float) -> str:
        return repr(float(v))

    def arr(vs) -> str:
        return "[" + ", ".join(num(v) for v in vs) + "]"

    lines = [f"description = {_quote(r.description)}",
             "# read legs = true + bias; bias = c . [1, u, v, u^2, uv, v^2], u = edge_blur_mm / a, v = edge_blur_mm / b",
             f"step_deg = {num(r.step_deg)}", f"edge_blur_mm = {num(r.edge_blur_mm)}",
             f"rake_deg = {num(r.rake_deg)}", f"clearance_deg = {num(r.clearance_deg)}",
             f"angle_tol_deg = {num(r.angle_tol_deg)}", f"blur_tol = {num(r.blur_tol)}",
             f"legs_mm = {arr(r.legs_mm)}", f"bias_a_mm = {arr(r.bias_a)}", f"bias_b_mm = {arr(r.bias_b)}",
             f"rms_mm = {arr(r.rms_mm)}"]
    for s in r.samples:
        lines += ["", "[[sample]]", f"true_mm = {arr(s.true_mm)}", f"read_mm = {arr(s.read_mm)}",
                  f"se_mm = {arr(s.se_mm)}", f"z_mm = {num(s.z_mm)}", f"tooth = {int(s.tooth)}"]
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
