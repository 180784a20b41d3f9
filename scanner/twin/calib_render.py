"""Twin calibration captures (``regrind-calib/1``): a planar target seen by a rig's cameras.

Image formation, per frame:

1. **Where each pixel looks.** ``ss x ss`` sub-pixel rays per pixel through
   the rig's own camera model (:meth:`scanner.calibration.Camera.rays`, i.e.
   OpenCV's distortion inverted by ``cv2.undistortPoints``), cast only inside
   the box the plate's image covers, met with the plate's printed face or,
   for a camera behind the plate, its back face.
2. **What it sees.** The printed pattern's reflectance at each hit (white
   0.9, black 0.05, a white border around the pattern, the bare back face
   0.3), averaged over the pixel, then the lens PSF (Gaussian). The target
   is lit by the head's illumination (``illumination_e`` electrons on white
   at the image centre, the rig's vignetting).
3. **Laser frames.** The laser sheet on the plate is the twin's own laser
   renderer (:func:`scanner.twin.render.laser_signal`: fan rays, the sheet's
   Gaussian, Lambert, shadows, sub-pixel sampling and PSF) with the plate as
   the surface, times the pixel's reflectance (exact on white and black,
   blurred over the pixel at the pattern's edges, where a calibration must
   not use the line anyway), ambient light off.
4. **Sensor.** The rig's speckle, shot and read noise, saturation and bit
   depth (:func:`scanner.twin.render.sensor`).

The target is clamped as the contract says: printed face parallel to the
axis, 3 to 5 mm from it, object ``x`` along ``+z``; :func:`clamped_mount`
adds the misalignment of a real fixture. Everything is deterministic per seed.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scanner.calibrate.capture import CaptureWriter
from scanner.calibrate.frame import contract_frame, rz_deg
from scanner.calibrate.target import Target
from scanner.calibration import Camera, HeadCalibration
from scanner.twin.render import _ambient, laser_signal, sensor, speckle
from scanner.twin.rig import Rig
from scanner.twin.trace import Surface

__all__ = ["Mount", "CalibrationScene", "clamped_mount", "free_poses", "axis_pose", "render_target_frame",
           "render_capture", "write_truth", "scaled_rig", "WHITE", "BLACK", "BACK"]

WHITE, BLACK, BACK = 0.9, 0.05, 0.3
_BORDER_MM = 1.5       # white border printed round the pattern
_THICKNESS_MM = 3.0    # the plate


@dataclass(frozen=True)
class Mount:
    """The target's pose on the axis at reading 0: object point ``p`` is at ``R @ p + t`` (machine frame)."""

    R: np.ndarray
    t: np.ndarray


def _rot(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    r, _ = cv2.Rodrigues(np.asarray(axis, float) / np.linalg.norm(axis) * np.radians(angle_deg))
    return r


#: Object axes of the nominal clamping at reading 0: object x along +z, the face looking to +x (object
#: +z, into the plate, along -x) and object y = z x x along +y.
_NOMINAL_R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def clamped_mount(target: Target, face_offset_mm: float = 4.0, origin_z_mm: float = 35.0,
                  tilt_deg: float = 0.3, skew_deg: float = 0.2, offset_mm: float = 0.04) -> Mount:
    """The target clamped on the axis: face ``face_offset_mm`` off it, centred across the sheet.

    ``tilt_deg`` turns the face about machine ``y`` (its x no longer quite
    along the axis), ``skew_deg`` about its own normal, and ``offset_mm``
    shifts it sideways (machine ``y``) on top of the centring.
    """
    x0, y0, x1, y1 = target.extent_mm
    R = _rot([0, 1, 0], tilt_deg) @ _rot([1, 0, 0], skew_deg) @ _NOMINAL_R
    t = np.array([face_offset_mm, -0.5 * (y0 + y1) + offset_mm, origin_z_mm])
    return Mount(R, t)


def axis_pose(mount: Mount, theta_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The target's pose (object -> machine) at axis reading ``theta_deg``: ``Rz(-theta)`` of the mount."""
    q = rz_deg(-theta_deg)
    return q @ mount.R, q @ mount.t


def _aim_point(calib: HeadCalibration) -> np.ndarray:
    """The point nearest to every camera's optical axis (least squares)."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam in calib.cameras.values():
        d = cam.R[2]
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.centre_mm
    return np.linalg.solve(A, b)


def free_poses(rig: Rig, target: Target, n: int, seed: int, max_tilt_deg: float = 28.0,
               about_one_line: bool = False, spread_mm=(5.0, 12.0, 15.0)) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` hand-held poses (object -> machine) in front of all cameras, the face towards them.

    Tilts up to ``max_tilt_deg`` about random lines in the face, any turn in
    the face, centred within ``spread_mm`` (x, y, z) of the cameras' aim
    point, so the corners cover the field. ``about_one_line``: every
    tilt about the machine ``z`` only, so every target plane is parallel to
    ``z`` (the degenerate set Zhang's method cannot use).
    """
    rng = np.random.default_rng(seed)
    aim = _aim_point(rig.calibration)
    x0, y0, x1, y1 = target.extent_mm
    centre_obj = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0])
    out = []
    for k in range(n):
        spin = rng.uniform(-25, 25) if about_one_line else rng.uniform(-180, 180)
        if about_one_line:
            tilt = _rot([0, 0, 1], rng.uniform(-max_tilt_deg, max_tilt_deg))
            spin_r = _rot([1, 0, 0], 180.0 * (k % 2))  # the face turned in its own plane keeps the plane
        else:
            a = rng.uniform(0, 2 * np.pi)
            tilt = _rot([0, np.cos(a), np.sin(a)], rng.uniform(0.3, 1.0) * max_tilt_deg)
            spin_r = _rot([1, 0, 0], spin)
        R = tilt @ spin_r @ _NOMINAL_R
        centre = aim + rng.uniform(-1, 1, 3) * spread_mm
        out.append((R, centre - R @ centre_obj))
    return out


def _plate_surface(target: Target, mount: Mount) -> Surface:
    """The plate as a box SDF in the tool frame (the tool frame is the machine frame at reading 0)."""
    x0, y0, x1, y1 = target.extent_mm
    lo = np.array([x0 - _BORDER_MM, y0 - _BORDER_MM, 0.0])
    hi = np.array([x1 + _BORDER_MM, y1 + _BORDER_MM, _THICKNESS_MM])
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    R, t = mount.R, mount.t

    def sdf(p: np.ndarray) -> np.ndarray:
        q = np.abs((p - t) @ R - c) - half  # object coordinates, box-centred
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)

    corners = np.array([[a, b, e] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for e in (lo[2], hi[2])])
    world = corners @ R.T + t
    return Surface(sdf, 1.0, float(np.hypot(world[:, 0], world[:, 1]).max()), float(world[:, 2].min()),
                   float(world[:, 2].max()))


def _reflectance_image(target: Target, cam: Camera, R: np.ndarray, t: np.ndarray, ss: int,
                       psf_sigma_px: float) -> np.ndarray:
    """Reflectance (H, W) float32 each pixel of ``cam`` sees of the plate at pose (R, t), PSF-blurred."""
    w, h = cam.size_px
    out = np.zeros((h, w), np.float32)
    x0, y0, x1, y1 = target.extent_mm
    b = _BORDER_MM
    C = cam.centre_mm
    normal = R[:, 2]  # object +z in the machine frame: into the plate
    front = float(normal @ (C - t)) < 0
    face_z = 0.0 if front else _THICKNESS_MM
    box = np.array([[x, y, face_z] for x in (x0 - b, x1 + b) for y in (y0 - b, y1 + b)])
    Xc = (box @ R.T + t) @ cam.R.T + cam.t
    if np.any(Xc[:, 2] <= 1.0):
        return out  # the plate reaches behind the camera: not a view anyone records
    uv = cam.project(box @ R.T + t)
    pad = 3 + int(np.ceil(4 * psf_sigma_px))
    u0, v0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - pad, 0)
    u1, v1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + pad + 1, (w, h))
    if u1 <= u0 or v1 <= v0:
        return out
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    vv, uu = np.mgrid[v0:v1, u0:u1]
    su = (uu[:, :, None, None] + offs[None, None, None, :]).repeat(ss, axis=2)
    sv = (vv[:, :, None, None] + offs[None, None, :, None]).repeat(ss, axis=3)
    dirs = cam.rays(np.column_stack([su.ravel(), sv.ravel()]))
    p0 = t + face_z * normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((p0 - C) @ normal) / (dirs @ normal)
    X = C + s[:, None] * dirs
    obj = (X - t) @ R
    inside = (s > 0) & (obj[:, 0] >= x0 - b) & (obj[:, 0] < x1 + b) & (obj[:, 1] >= y0 - b) & (obj[:, 1] < y1 + b)
    if front:
        # each sample's box on the face: the bounding box of its footprint, from its grid neighbours
        grid = obj[:, :2].reshape(v1 - v0, u1 - u0, ss, ss, 2).transpose(0, 2, 1, 3, 4).reshape(
            (v1 - v0) * ss, (u1 - u0) * ss, 2)
        d_v, d_u = np.gradient(np.nan_to_num(grid), axis=(0, 1))
        foot = (np.abs(d_u) + np.abs(d_v)).reshape(v1 - v0, ss, u1 - u0, ss, 2).transpose(0, 2, 1, 3, 4).reshape(-1, 2)
        white = target.reflectance(obj[:, :2], foot)
        refl = np.where(np.isnan(white), WHITE, BLACK + (WHITE - BLACK) * np.nan_to_num(white))
    else:
        refl = np.full(len(obj), BACK)
    refl = np.where(inside, refl, 0.0).reshape(v1 - v0, u1 - u0, ss * ss).mean(axis=2)
    out[v0:v1, u0:u1] = refl
    return cv2.GaussianBlur(out, (0, 0), psf_sigma_px)


def render_target_frame(rig: Rig, camera: str, target: Target, pose: tuple[np.ndarray, np.ndarray], seed: int,
                        illumination_e: float, ss: int = 4, laser: tuple[Mount, float, float] | None = None
                        ) -> np.ndarray:
    """One frame of ``camera``: the target at ``pose`` (object -> machine) under the head's illumination.

    ``laser = (mount, theta_deg, gain)``: the laser frame instead, the target
    clamped on the axis at that reading, the sheet's light scaled by ``gain``
    (the exposure), ambient light off but the rig's dark level.
    """
    cam = rig.calibration.cameras[camera]
    opt = rig.optics
    rng = np.random.default_rng(seed)
    refl = _reflectance_image(target, cam, pose[0], pose[1], ss, opt.psf_sigma_px)
    if laser is None:
        signal = _ambient(cam.size_px, illumination_e, opt.vignetting) * refl
        return sensor(signal, rng, opt)
    mount, theta, gain = laser
    signal = _ambient(cam.size_px, opt.ambient_e, opt.vignetting).copy()
    lit = laser_signal(_plate_surface(target, mount), rig, camera, theta)
    if lit is not None:
        patch, (u0, v0) = lit
        speckle(patch, rng, opt)
        h, w = patch.shape
        signal[v0:v0 + h, u0:u0 + w] += gain * patch * refl[v0:v0 + h, u0:u0 + w]
    return sensor(signal, rng, opt)


def scaled_rig(rig: Rig, factor: float) -> Rig:
    """The rig with every camera's sensor scaled by ``factor`` (same field of view, fewer pixels).

    For tests and quick runs: ``K`` scales about the top-left pixel's corner,
    so the pixel grid covers the same field.
    """
    cams = {}
    for name, c in rig.calibration.cameras.items():
        K = c.K.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 1] *= factor
        K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
        size = (int(round(c.size_px[0] * factor)), int(round(c.size_px[1] * factor)))
        cams[name] = dataclasses.replace(c, K=K, size_px=size)
    return dataclasses.replace(rig, name=f"{rig.name}@x{factor:g}",
                               calibration=HeadCalibration(cams, rig.calibration.laser))


def render_capture(rig: Rig, target: Target, target_doc: dict, out: str | Path, *, n_free: int = 8,
                   thetas_deg=tuple(np.arange(-45.0, 45.1, 7.5)), mount: Mount | None = None, seed: int = 0,
                   illumination_frac: float = 0.6, laser_gain: float = 1.0, ss: int = 4,
                   missed_frac: float = 0.0, free_about_one_line: bool = False) -> Path:
    """Render a whole capture into the folder ``out`` with ``truth.json`` beside ``capture.json``.

    ``truth.json`` holds the rig's calibration in the contract's frame (what a
    perfect calibration writes), the turn that took the rig's frame there, and
    the mount. ``missed_frac`` of the frames are dropped at random (missed
    triggers); steps where a camera sees the plate edge-on or from the back
    are rendered as such.
    """
    mount = mount or clamped_mount(target)
    rng = np.random.default_rng([seed, 0xCA1])
    writer = CaptureWriter(out, target_doc, {n: c.size_px for n, c in rig.calibration.cameras.items()},
                           target_origin_z_mm=float(mount.t[2]))
    illum = illumination_frac * rig.optics.full_well_e / WHITE
    cams = list(rig.calibration.cameras)
    frame_seed = iter(range(10 ** 6))

    def keep() -> bool:
        return rng.uniform() >= missed_frac

    for pose in free_poses(rig, target, n_free, seed, about_one_line=free_about_one_line):
        writer.add_free({c: render_target_frame(rig, c, target, pose, seed * 100003 + next(frame_seed), illum, ss)
                         if keep() else None for c in cams})
    for theta in thetas_deg:
        pose = axis_pose(mount, float(theta))
        frames = {c: render_target_frame(rig, c, target, pose, seed * 100003 + next(frame_seed), illum, ss)
                  if keep() else None for c in cams}
        lasers = {c: render_target_frame(rig, c, target, pose, seed * 100003 + next(frame_seed), illum, ss,
                                         laser=(mount, float(theta), laser_gain)) if keep() else None for c in cams}
        writer.add_step(float(theta), frames, lasers)
    folder = writer.close()
    write_truth(folder, rig, mount)
    return folder


def write_truth(folder: Path, rig: Rig, mount: Mount) -> None:
    """``truth.json`` beside a capture: the rig's calibration in the contract's frame, the turn there, the mount."""
    calib, beta = contract_frame(rig.calibration)
    (Path(folder) / "truth.json").write_text(json.dumps({
        "rig": rig.name, "calibration": calib.to_dict(), "beta_deg": beta,
        "mount": {"R": mount.R.tolist(), "t": mount.t.tolist()}}, indent=1) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class CalibrationScene:
    """What the sim station's cameras see during ``scanhead capture-calibration``.

    The target clamped on the axis (at the drive's physical angle), or, while
    the simulated engineer holds free view ``k`` up (``held = k``), at
    ``free[k]``; lit by the head's illumination when the trigger asks for it,
    by the laser when the strobe is on (the clamped target only), else dark.
    """

    target_doc: dict
    mount: Mount
    free: tuple
    illumination_e: float
    laser_gain: float = 1.0
    ss: int = 2

    @classmethod
    def make(cls, rig: Rig, target_doc: dict, n_free: int = 8, seed: int = 0, **kw) -> "CalibrationScene":
        from scanner.calibrate.target import target_from_doc

        def fail(key, problem):
            raise ValueError(f"target: {key}: {problem}")

        target = target_from_doc(target_doc, fail)
        return cls(target_doc, clamped_mount(target), tuple(free_poses(rig, target, n_free, seed)),
                   0.6 * rig.optics.full_well_e / WHITE, **kw)

    def frame(self, rig: Rig, camera: str, theta_deg: float, laser_on: bool, illuminated: bool, held,
              seed: int) -> np.ndarray:
        from scanner.calibrate.target import target_from_doc

        target = target_from_doc(self.target_doc, None)
        pose = self.free[held] if held is not None else axis_pose(self.mount, theta_deg)
        if laser_on and held is None:
            return render_target_frame(rig, camera, target, pose, seed, 0.0, self.ss,
                                       laser=(self.mount, theta_deg, self.laser_gain))
        return render_target_frame(rig, camera, target, pose, seed, self.illumination_e if illuminated else 0.0,
                                   self.ss)
