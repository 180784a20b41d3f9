"""``calibrate``: a ``regrind-calib/1`` capture in, a ``regrind-calibration/1`` document out.

1. **Corners** in every ambient frame (:mod:`scanner.calibrate.target`).
2. **Intrinsics per camera** by Zhang's method (``cv2.calibrateCamera``) over
   its free and axis views; views far off the others are left out, and a set
   of views whose target planes are all parallel to one line is refused.
3. **The axis per camera** in closed form from its axis views: the turn
   between two views is ``-(theta2 - theta1)`` about the axis (the contract's
   turning sense, checked), the axis is the line the target origin circles.
   Cameras that see the target clamped on the axis differently (seen through
   the free views both share) are refused.
4. **Joint fit**: one non-linear least squares over every camera's
   intrinsics, distortion and pose, the target's pose on the axis and each
   free view's pose; every axis view's target is ``Rz(-theta)`` of the one
   clamped pose with the readings as given (``scipy.optimize.least_squares``,
   sparse Jacobian). The frame's gauge is fixed by the target origin: at
   reading 0 it lies in the ``x``-``z`` half plane ``x > 0`` at
   ``z = target_origin_z_mm``.
5. **Laser plane**: the line's centres by the product's extractor, each
   centre's ray met with the target's face at that step (where the camera
   sees the printed face, on white print away from black), a robust plane
   fit over all steps and cameras.
6. The frame turned about ``z`` so that ``x`` lies in the laser plane
   (:mod:`scanner.calibrate.frame`).
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from scanner.calibrate.capture import Capture
from scanner.calibrate.frame import FrameError, contract_frame, rz_deg
from scanner.calibrate.model import project, rotation, rotvec
from scanner.calibrate.target import Detection, Target
from scanner.calibration import Camera, HeadCalibration, LaserPlane

__all__ = ["CalibrationRefused", "Limits", "calibrate_capture"]

FORMAT = "regrind-calibration/1"


class CalibrationRefused(ValueError):
    """The capture cannot give a calibration (one line saying why)."""


@dataclass(frozen=True)
class Limits:
    """What a capture must give, and the tolerances of the refusals (units in the names)."""

    min_views: int = 4                 # views with the target found, per camera (free and axis)
    min_axis_views: int = 3            # axis views with the target found, per camera
    min_axis_span_deg: float = 20.0    # spread of the axis readings among those
    degenerate_deg: float = 2.0        # rms angle of the target normals out of a common plane: below, refused
    outlier_view_factor: float = 4.0   # a view whose rms is this many times the median is left out ...
    outlier_view_px: float = 0.5       # ... when it is also above this
    max_rms_px: float = 1.0            # a camera's rms in the joint fit above this: refused
    axis_ratio_tol: float = 0.05       # |turn seen| / |reading change| within 1 +- this
    disagree_deg: float = 1.0          # cameras' views of the clamped target: orientation
    disagree_mm: float = 0.5           # ... and position of its origin, through the shared free views
    plane_disagree_mm: float = 0.05    # per-camera laser planes over the field seen
    min_laser_points: int = 50
    min_laser_steps: int = 2
    white_margin_px: float = 4.0       # laser points this far (image px) from black print are used; nearer, the
    #                                    line's profile is cut (2 px costs a chessboard 1 um of plane and 0.1 deg)
    charuco_white_margin_px: float = 2.0  # ... on ChArUco, whose white borders are ~5 px wide at 1280 x 960


@dataclass
class _View:
    camera: str
    kind: str          # "free" | "axis"
    index: int         # free view index or axis step index
    det: Detection
    theta_deg: float | None = None
    rvec: np.ndarray | None = None  # camera-from-target, from Zhang's fit
    tvec: np.ndarray | None = None


@dataclass
class _Report:
    left_out: list[dict] = field(default_factory=list)

    def leave_out(self, camera: str, kind: str, index: int, reason: str) -> None:
        self.left_out.append({"camera": camera, "kind": kind, "index": index, "reason": reason})


def calibrate_capture(capture: Capture, limits: Limits = Limits(),
                      say: Callable[[str], None] | None = None) -> dict:
    """The ``regrind-calibration/1`` document of ``capture``; :class:`CalibrationRefused` if it cannot be had."""
    say = say or (lambda msg: None)
    t0 = time.perf_counter()
    report = _Report()
    views = _detect(capture, report)
    cams = sorted(capture.sizes_px)
    say(f"corners found in {len(views)} frames")
    intr, views = _intrinsics(capture, views, cams, limits, report)
    axes = {c: _axis_of(capture, [v for v in views if v.camera == c and v.kind == "axis"], intr[c], limits, c)
            for c in cams}
    ref = max(cams, key=lambda c: sum(v.camera == c and v.kind == "axis" for v in views))
    _check_agreement(views, intr, axes, ref, limits)
    start = _initial_state(capture, views, intr, axes, ref)
    state, rms, counts = _bundle_adjust(capture, views, start, cams)  # known intrinsics held
    views_rms = state["view_rms"]
    med = float(np.median(views_rms))
    bad = (views_rms > limits.outlier_view_factor * med) & (views_rms > limits.outlier_view_px)
    if bad.any():  # views the cameras do not agree on (a free view's frames of different poses): out, refit
        for v, e in zip(views, views_rms):
            if e > limits.outlier_view_factor * med and e > limits.outlier_view_px:
                report.leave_out(v.camera, v.kind, v.index, f"outlier in the joint fit: {e:.2f} px rms "
                                                            f"(median {med:.2f} px)")
        views = [v for v, b in zip(views, bad) if not b]
        for c in cams:
            mine = [v for v in views if v.camera == c]
            if len(mine) < limits.min_views or sum(v.kind == "axis" for v in mine) < limits.min_axis_views:
                raise CalibrationRefused(f"target not found in enough views of camera {c} once "
                                         f"{int(bad.sum())} outlier view(s) of the joint fit are left out")
        state, rms, counts = _bundle_adjust(capture, views, _initial_state(capture, views, intr, axes, ref), cams)
    for c in cams:
        if rms[c] > limits.max_rms_px:
            raise CalibrationRefused(f"camera {c} disagrees with the others: its corners are {rms[c]:.2f} px rms "
                                     f"off the joint fit (at most {limits.max_rms_px} px)")
    say(f"joint fit ({state['evaluations']} evaluations): "
        + ", ".join(f"{c} {rms[c]:.3f} px over {counts[c]} views" for c in cams))
    points, plane_cams = _laser_points(capture, state, limits, report)
    plane, inliers = _fit_plane(points, plane_cams, limits)
    provisional = HeadCalibration(state["cameras"], plane)
    try:
        calib, _ = contract_frame(provisional)
    except FrameError as exc:
        raise CalibrationRefused(str(exc)) from None
    dist = points[inliers] @ plane.normal - plane.d_mm
    axis_mm = _axis_residual(views, state)
    residuals = {c: {"reprojection_px": round(float(rms[c]), 6), "views": int(counts[c])} for c in cams}
    residuals.update({"laser_plane_mm": float(np.sqrt(np.mean(dist ** 2))), "axis_mm": axis_mm,
                      "laser_points": int(inliers.sum()), "left_out": report.left_out,
                      "time_s": round(time.perf_counter() - t0, 2)})
    doc = {"format": FORMAT, **calib.to_dict(), "residuals": residuals}
    doc["laser"]["plane"] = [float(v) for v in calib.laser.to_list()]
    return doc


# ---------------------------------------------------------------------------------------------- corners

#: Corners found per (frame bytes, target): a capture calibrated again in the same process (a service
#: engineer's retries, the tests' edited copies of one capture) is not searched again.
_DETECTIONS: dict = {}
_DETECTIONS_MAX = 4096


def _detect_frame(capture: Capture, rel: str, camera: str, key: str) -> Detection | None:
    try:
        digest = hashlib.sha1((capture.folder / rel).read_bytes()).digest()
    except OSError:
        digest = None  # capture.read names the file and the problem
    memo = (digest, capture.target)
    if digest is not None and memo in _DETECTIONS:
        return _DETECTIONS[memo]
    det = capture.target.detect(capture.read(rel, camera, key))
    if digest is not None:
        if len(_DETECTIONS) >= _DETECTIONS_MAX:
            _DETECTIONS.clear()
        _DETECTIONS[memo] = det
    return det


def _detect(capture: Capture, report: _Report) -> list[_View]:
    views = []
    jobs = [("free", i, None, frames) for i, frames in enumerate(capture.free)]
    jobs += [("axis", i, st.theta_deg, st.frames) for i, st in enumerate(capture.steps)]
    for kind, i, theta, frames in jobs:
        for cam, rel in sorted(frames.items()):
            key = f"{kind}[{i}].frames.{cam}" if kind == "free" else f"axis.steps[{i}].frames.{cam}"
            det = _detect_frame(capture, rel, cam, key)
            if det is None:
                report.leave_out(cam, kind, i, "target not found")
            else:
                views.append(_View(cam, kind, i, det, theta))
    return views


# ---------------------------------------------------------------------------------------------- intrinsics

def _zhang(views: list[_View], size: tuple[int, int], known=None):
    """Zhang's fit of one camera's views; with ``known = (K, dist)`` only each view's pose (PnP)."""
    obj = [v.det.object_mm.astype(np.float32) for v in views]
    img = [v.det.image_px.astype(np.float32) for v in views]
    if known is not None:
        K, dist = known
        rvecs, tvecs, per_view = [], [], []
        for o, i in zip(obj, img):
            _, r, t = cv2.solvePnP(o, i, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
            uv, _ = cv2.projectPoints(o, r, t, K, dist)
            rvecs.append(r)
            tvecs.append(t)
            per_view.append(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - i) ** 2, axis=1))))
        return K, dist, rvecs, tvecs, np.array(per_view)
    flags = cv2.CALIB_FIX_K3
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(obj, img, size, None, None,
                                                                             flags=flags, criteria=crit)
    return K, dist.ravel(), rvecs, tvecs, per_view.ravel()


def _intrinsics(capture: Capture, views: list[_View], cams: list[str], limits: Limits, report: _Report):
    intr, kept = {}, []
    for c in cams:
        mine = [v for v in views if v.camera == c]
        n_axis = sum(v.kind == "axis" for v in mine)
        if len(mine) < limits.min_views or n_axis < limits.min_axis_views:
            raise CalibrationRefused(
                f"target not found in enough views of camera {c}: {len(mine)} views "
                f"({n_axis} on the axis), at least {limits.min_views} ({limits.min_axis_views} on the axis) needed")
        known = capture.known_intrinsics.get(c)
        try:
            K, dist, rvecs, tvecs, per_view = _zhang(mine, capture.sizes_px[c], known)
        except cv2.error as exc:
            raise CalibrationRefused(f"camera {c}: the intrinsics cannot be fitted from its views "
                                     f"({str(exc).strip().splitlines()[-1]})") from None
        if known is None:
            _check_degenerate(c, rvecs, limits)
        med = float(np.median(per_view))
        bad = (per_view > limits.outlier_view_factor * med) & (per_view > limits.outlier_view_px)
        if bad.any():
            for v, e in zip(mine, per_view):
                if e > limits.outlier_view_factor * med and e > limits.outlier_view_px:
                    report.leave_out(c, v.kind, v.index, f"outlier view: {e:.2f} px rms (median {med:.2f} px)")
            mine = [v for v, b in zip(mine, bad) if not b]
            if len(mine) < limits.min_views or sum(v.kind == "axis" for v in mine) < limits.min_axis_views:
                raise CalibrationRefused(f"target not found in enough views of camera {c} once "
                                         f"{int(bad.sum())} outlier view(s) are left out")
            K, dist, rvecs, tvecs, per_view = _zhang(mine, capture.sizes_px[c], known)
            if known is None:
                _check_degenerate(c, rvecs, limits)
        for v, r, t in zip(mine, rvecs, tvecs):
            v.rvec, v.tvec = r.ravel(), t.ravel()
        intr[c] = (K, dist)
        kept += mine
    return intr, kept


def _check_degenerate(camera: str, rvecs, limits: Limits) -> None:
    """Refuse views whose target planes are all parallel to one line (normals all in one plane)."""
    normals = np.array([cv2.Rodrigues(r)[0][:, 2] for r in rvecs])
    s = np.linalg.svd(normals, compute_uv=False)
    spread = s[-1] / np.sqrt(len(normals))  # rms sine of the normals' angle out of their best common plane
    if spread < np.sin(np.radians(limits.degenerate_deg)):
        raise CalibrationRefused(
            f"views too alike for the intrinsics of camera {camera}: every target plane is parallel to one line "
            f"(normals {np.degrees(np.arcsin(spread)):.2f} deg rms out of one plane, at least "
            f"{limits.degenerate_deg} deg needed); present the target tilted about different lines in the free views")


# ---------------------------------------------------------------------------------------------- the axis per camera

@dataclass(frozen=True)
class _Axis:
    """One camera's own view of the clamped target, in its camera frame."""

    a: np.ndarray       # axis direction (along the target's object x)
    c: np.ndarray       # a point on the axis
    R0: np.ndarray      # camera-from-target rotation at reading 0
    o0: np.ndarray      # target origin at reading 0


def _rot_about(a: np.ndarray, angle_deg: float) -> np.ndarray:
    return rotation(a * np.radians(angle_deg))


def _axis_of(capture: Capture, views: list[_View], intr, limits: Limits, camera: str) -> _Axis:
    thetas = np.array([v.theta_deg for v in views])
    if np.ptp(thetas) < limits.min_axis_span_deg:
        raise CalibrationRefused(f"target not found in enough axis views of camera {camera}: its views span "
                                 f"{np.ptp(thetas):.1f} deg of axis readings, at least {limits.min_axis_span_deg} needed")
    Rs = [cv2.Rodrigues(v.rvec)[0] for v in views]
    ts = [v.tvec for v in views]
    est, seen, read = [], [], []
    for i in range(len(views)):
        for j in range(i + 1, len(views)):
            dth = thetas[j] - thetas[i]
            if abs(dth) < 0.25 * limits.min_axis_span_deg:
                continue
            w = rotvec(Rs[j] @ Rs[i].T)
            est.append(-w / np.radians(dth))  # the contract: the turn is -(theta2 - theta1) about R e_z
            seen.append(np.linalg.norm(w))
            read.append(abs(np.radians(dth)))
    if not est:
        raise CalibrationRefused(f"camera {camera}: no two axis views far enough apart to see the axis")
    est = np.array(est)
    ratio = float(np.median(np.array(seen) / np.array(read)))
    if abs(ratio - 1) > limits.axis_ratio_tol:
        raise CalibrationRefused(f"axis readings do not match the turns camera {camera} sees: the target turns "
                                 f"{ratio:.3f} deg per degree of reading (units or gearing wrong?)")
    a = est.mean(axis=0)
    a /= np.linalg.norm(a)
    x_obj = np.mean([R[:, 0] for R in Rs], axis=0)
    x_obj /= np.linalg.norm(x_obj)
    cos = float(a @ x_obj)
    if cos < -np.cos(np.radians(30)):
        raise CalibrationRefused(
            f"axis reading turning the wrong way: camera {camera} sees the target turn counter-clockwise seen "
            "from +z (its object x) as the reading increases; the contract's turning sense is reversed")
    if cos < np.cos(np.radians(30)):
        raise CalibrationRefused(f"camera {camera}: the target's object x is {np.degrees(np.arccos(cos)):.0f} deg "
                                 "off the axis (clamp it with x from the holder towards the tip, within 10 deg)")
    # the axis: every target origin is Rot(a, -theta) of the one at reading 0 about a point c on it
    rows, rhs = [], []
    for i in range(len(views)):
        for j in range(i + 1, len(views)):
            Q = _rot_about(a, -(thetas[j] - thetas[i]))
            rows.append(np.eye(3) - Q)
            rhs.append(ts[j] - Q @ ts[i])
    c = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    c = c - a * (a @ c)  # the point of the line nearest the camera centre
    o0 = np.mean([c + _rot_about(a, th) @ (t - c) for th, t in zip(thetas, ts)], axis=0)
    R0 = _mean_rotation([_rot_about(a, th) @ R for th, R in zip(thetas, Rs)])
    return _Axis(a, c, R0, o0)


def _mean_rotation(Rs) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.sum(Rs, axis=0))
    R = u @ vt
    if np.linalg.det(R) < 0:
        R = u @ np.diag([1, 1, -1]) @ vt
    return R


def _check_agreement(views: list[_View], intr, axes: dict[str, _Axis], ref: str, limits: Limits) -> None:
    """Each camera's view of the clamped target against the reference camera's, through shared free views."""
    free = {(v.camera, v.index): v for v in views if v.kind == "free"}
    for c in axes:
        if c == ref:
            continue
        shared = [i for (cam, i) in free if cam == ref and (c, i) in free]
        if not shared:
            continue
        # camera c from camera ref, from the free views both saw
        rel = []
        for i in shared:
            a, b = free[(ref, i)], free[(c, i)]
            Ra, Rb = cv2.Rodrigues(a.rvec)[0], cv2.Rodrigues(b.rvec)[0]
            rel.append((Rb @ Ra.T, b.tvec - Rb @ Ra.T @ a.tvec))
        # the medoid of the shared views' relative poses: a view whose two frames show different poses
        # (left out by the joint fit later) must not move it
        angles = np.array([[np.linalg.norm(rotvec(a @ b.T)) for b, _ in rel] for a, _ in rel])
        R_cr, t_cr = rel[int(np.argmin(np.median(angles, axis=1)))]
        mine, theirs = axes[c], axes[ref]
        R0_in_ref = R_cr.T @ mine.R0
        o0_in_ref = R_cr.T @ (mine.o0 - t_cr)
        angle = np.degrees(np.linalg.norm(rotvec(R0_in_ref @ theirs.R0.T)))
        dist = float(np.linalg.norm(o0_in_ref - theirs.o0))
        if angle > limits.disagree_deg or dist > limits.disagree_mm:
            raise CalibrationRefused(
                f"cameras disagree: camera {c} sees the target on the axis {angle:.2f} deg and {dist:.3f} mm away "
                f"from where camera {ref} sees it (at most {limits.disagree_deg} deg, {limits.disagree_mm} mm); "
                "were the frames of one camera taken at other readings, or a camera moved during the capture?")


# ---------------------------------------------------------------------------------------------- the joint fit

def _initial_state(capture: Capture, views: list[_View], intr, axes: dict[str, _Axis], ref: str) -> dict:
    """Machine frame from the reference camera's axis; other cameras placed from their own axis views."""
    ax = axes[ref]
    a = ax.a
    foot = ax.c + a * (a @ (ax.o0 - ax.c))
    origin = foot - capture.target_origin_z_mm * a
    x = ax.o0 - foot
    x /= np.linalg.norm(x)
    R_ref = np.column_stack([x, np.cross(a, x), a])  # columns: the machine axes in the camera frame
    t_ref = origin
    mount_R = R_ref.T @ ax.R0
    mount_t = R_ref.T @ (ax.o0 - t_ref)
    poses = {}
    for c, axc in axes.items():
        # R_c Rz(-theta) mount = camera-from-target at theta; at reading 0: R_c mount_R = R0_c
        R_c = axc.R0 @ mount_R.T
        t_c = axc.o0 - R_c @ mount_t
        poses[c] = (R_c, t_c)
    poses[ref] = (R_ref, t_ref)
    free = {}
    for v in views:
        if v.kind == "free" and v.index not in free:
            R_c, t_c = poses[v.camera]
            Rt = cv2.Rodrigues(v.rvec)[0]
            free[v.index] = (R_c.T @ Rt, R_c.T @ (v.tvec - t_c))
    return {"intr": {c: np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d[:4]]) for c, (K, d) in intr.items()},
            "poses": poses, "mount": (mount_R, float(mount_t[0])), "free": free}


def _bundle_adjust(capture: Capture, views: list[_View], start: dict, cams: list[str]):
    free_ids = sorted(start["free"])
    n_cam = 14
    off_cam = {c: k * n_cam for k, c in enumerate(cams)}
    off_mount = n_cam * len(cams)
    off_free = {f: off_mount + 4 + 6 * k for k, f in enumerate(free_ids)}
    x0 = np.zeros(off_mount + 4 + 6 * len(free_ids))
    for c in cams:
        R, t = start["poses"][c]
        x0[off_cam[c]:off_cam[c] + n_cam] = np.concatenate([start["intr"][c], rotvec(R), t])
    mR, mx = start["mount"]
    x0[off_mount:off_mount + 4] = np.concatenate([rotvec(mR), [mx]])
    for f in free_ids:
        R, t = start["free"][f]
        x0[off_free[f]:off_free[f] + 6] = np.concatenate([rotvec(R), t])
    z0 = capture.target_origin_z_mm
    rz = {v.theta_deg: rz_deg(-v.theta_deg) for v in views if v.kind == "axis"}
    n_res = sum(2 * len(v.det.ids) for v in views)
    sparsity = lil_matrix((n_res, len(x0)), dtype=np.uint8)
    row = 0
    for v in views:
        r = slice(row, row + 2 * len(v.det.ids))
        sparsity[r, off_cam[v.camera]:off_cam[v.camera] + n_cam] = 1
        if v.kind == "axis":
            sparsity[r, off_mount:off_mount + 4] = 1
        else:
            sparsity[r, off_free[v.index]:off_free[v.index] + 6] = 1
        row += 2 * len(v.det.ids)

    # every corner of every view stacked: which view, camera and pose it belongs to
    obj = np.vstack([v.det.object_mm for v in views])
    img = np.vstack([v.det.image_px for v in views])
    n_pts = [len(v.det.ids) for v in views]
    view_of = np.repeat(np.arange(len(views)), n_pts)
    cam_of = np.repeat([cams.index(v.camera) for v in views], n_pts)
    axis_views = np.array([v.kind == "axis" for v in views])
    q_axis = np.array([rz[v.theta_deg] if v.kind == "axis" else np.eye(3) for v in views])
    free_of_view = np.array([free_ids.index(v.index) if v.kind == "free" else 0 for v in views])

    # k3 is not fitted (0), except as known from an earlier calibration
    k3 = {c: float(capture.known_intrinsics[c][1][4]) if c in capture.known_intrinsics else 0.0 for c in cams}

    def unpack(x):
        intr = np.array([np.concatenate([x[off_cam[c]:off_cam[c] + 8], [k3[c]]]) for c in cams])
        Rc = np.array([rotation(x[off_cam[c] + 8:off_cam[c] + 11]) for c in cams])
        tc = np.array([x[off_cam[c] + 11:off_cam[c] + 14] for c in cams])
        mount = (rotation(x[off_mount:off_mount + 3]), np.array([x[off_mount + 3], 0.0, z0]))
        free = {f: (rotation(x[off_free[f]:off_free[f] + 3]), x[off_free[f] + 3:off_free[f] + 6]) for f in free_ids}
        return intr, Rc, tc, mount, free

    def residuals(x):
        intr, Rc, tc, (mR_, mt_), free = unpack(x)
        Rf = np.array([free[f][0] for f in free_ids]) if free_ids else np.zeros((1, 3, 3))
        tf = np.array([free[f][1] for f in free_ids]) if free_ids else np.zeros((1, 3))
        # each view's target pose in the machine frame: Rz(-theta) of the mount, or its own
        A = np.where(axis_views[:, None, None], q_axis @ mR_, Rf[free_of_view])
        b = np.where(axis_views[:, None], q_axis @ mt_, tf[free_of_view])
        X = np.einsum("pij,pj->pi", A[view_of], obj) + b[view_of]
        Xc = np.einsum("pij,pj->pi", Rc[cam_of], X) + tc[cam_of]
        return (project(Xc, intr[cam_of]) - img).ravel()

    # LSMR's default tolerances leave the steps inexact on this ill-conditioned problem (a principal point
    # trades against the poses): 100 evaluations without converging; tight ones converge in ~15
    # intrinsics known from an earlier calibration are held: only the other parameters are fitted
    fit = np.ones(len(x0), bool)
    for c in capture.known_intrinsics:
        if c in off_cam:
            fit[off_cam[c]:off_cam[c] + 8] = False

    def fitted(xv):
        x = x0.copy()
        x[fit] = xv
        return residuals(x)

    sol = least_squares(fitted, x0[fit], jac_sparsity=sparsity.tocsc()[:, fit], method="trf", x_scale="jac",
                        xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=100,
                        tr_options={"atol": 1e-14, "btol": 1e-14, "maxiter": 2000})
    x_best = x0.copy()
    x_best[fit] = sol.x
    intr, Rc_all, tc_all, (mR_, mt_), free = unpack(x_best)
    res = sol.fun.reshape(-1, 2)
    err = np.linalg.norm(res, axis=1)
    rms, counts, row = {}, {}, 0
    per_cam: dict[str, list] = {c: [] for c in cams}
    view_rms = []
    for v in views:
        e = err[row:row + len(v.det.ids)]
        per_cam[v.camera].append(e)
        view_rms.append(np.sqrt(np.mean(e ** 2)))
        row += len(v.det.ids)
    for c in cams:
        e = np.concatenate(per_cam[c])
        rms[c] = float(np.sqrt(np.mean(e ** 2)))
        counts[c] = len(per_cam[c])
    cameras = {}
    for k, c in enumerate(cams):
        intr_ = intr[k]
        K = np.array([[intr_[0], 0, intr_[2]], [0, intr_[1], intr_[3]], [0, 0, 1]])
        cameras[c] = Camera(c, capture.sizes_px[c], K, intr_[4:9].copy(), Rc_all[k], tc_all[k].copy())
    return ({"cameras": cameras, "mount": (mR_, mt_), "free": free, "evaluations": int(sol.nfev),
             "view_rms": np.array(view_rms)}, rms, counts)


def _axis_residual(views: list[_View], state: dict) -> float:
    """rms over axis frames: the target origin from that frame's own pose against the fitted axis's."""
    mR, mt = state["mount"]
    d = []
    for v in views:
        if v.kind != "axis":
            continue
        cam = state["cameras"][v.camera]
        ok, rvec, tvec = cv2.solvePnP(v.det.object_mm, v.det.image_px, cam.K, cam.dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        origin_m = cam.R.T @ (tvec.ravel() - cam.t)
        d.append(np.linalg.norm(origin_m - rz_deg(-v.theta_deg) @ mt))
    return float(np.sqrt(np.mean(np.square(d)))) if d else float("nan")


# ---------------------------------------------------------------------------------------------- the laser plane

def _laser_points(capture: Capture, state: dict, limits: Limits, report: _Report):
    from scanner.vision.extract import extract_line

    target: Target = capture.target
    mR, mt = state["mount"]
    pts, which = [], []
    for i, st in enumerate(capture.steps):
        q = rz_deg(-st.theta_deg)
        R, t = q @ mR, q @ mt
        normal_out = -R[:, 2]  # the printed face looks along object -z
        for c, rel in sorted(st.laser_frames.items()):
            cam = state["cameras"][c]
            C = cam.centre_mm
            to_cam = C - t
            if normal_out @ to_cam <= 0.17 * np.linalg.norm(to_cam):  # within 80 deg of edge-on, or the back
                report.leave_out(c, "laser", i, "the camera does not see the printed face at this reading")
                continue
            img = capture.read(rel, c, f"axis.steps[{i}].laser_frames.{c}")
            line = extract_line(img, size_px=capture.sizes_px[c])
            if len(line) == 0:
                report.leave_out(c, "laser", i, f"no laser line ({line.reason})")
                continue
            dirs = cam.rays(line.uv_px)
            s = ((t - C) @ normal_out) / (dirs @ normal_out)
            X = C + s[:, None] * dirs
            obj = (X - t) @ R
            depth = np.linalg.norm(X - C, axis=1)
            margin_px = limits.charuco_white_margin_px if target.kind == "charuco" else limits.white_margin_px
            margin = margin_px * float(np.median(depth)) / cam.K[0, 0]
            ok = target.white_mask(obj[:, :2], margin) & (s > 0)
            if ok.sum() < 5:
                report.leave_out(c, "laser", i, "no laser line on the target's white print")
                continue
            pts.append(X[ok])
            which += [c] * int(ok.sum())
    total = sum(len(p) for p in pts)
    if total < limits.min_laser_points or len(pts) < limits.min_laser_steps:
        raise CalibrationRefused(f"no laser line: {total} laser-line points on the target's white print in "
                                 f"{len(pts)} frames (at least {limits.min_laser_points} points in "
                                 f"{limits.min_laser_steps} frames needed)")
    return np.vstack(pts), np.array(which)


def _plane_tls(P: np.ndarray, w: np.ndarray | None = None) -> LaserPlane:
    w = np.ones(len(P)) if w is None else w
    c = (P * w[:, None]).sum(axis=0) / w.sum()
    _, s, vt = np.linalg.svd((P - c) * np.sqrt(w)[:, None], full_matrices=False)
    n = vt[-1]
    return LaserPlane(n, float(n @ c)), s


def _fit_plane(points: np.ndarray, cams: np.ndarray, limits: Limits):
    """Robust total least squares: refit on the points within 4 robust sigmas, until the set settles."""
    inl = np.ones(len(points), bool)
    for _ in range(10):
        plane, s = _plane_tls(points[inl])
        if s[1] < 1e-3 * s[0]:
            raise CalibrationRefused("no laser line spread over the target: the laser points lie on one line, "
                                     "the plane is not fixed (turn the axis further)")
        r = points @ plane.normal - plane.d_mm
        sigma = 1.4826 * np.median(np.abs(r[inl])) + 1e-6
        new = np.abs(r) < 4 * sigma
        if np.array_equal(new, inl):
            break
        inl = new
    for c in np.unique(cams):
        mine = inl & (cams == c)
        if mine.sum() < limits.min_laser_points // 2:
            continue
        own, _ = _plane_tls(points[mine])
        P = points[inl]
        P = P - np.outer(P @ plane.normal - plane.d_mm, plane.normal)  # the joint plane over the field seen
        gap = np.abs(P @ own.normal - own.d_mm).max()
        if gap > limits.plane_disagree_mm:
            raise CalibrationRefused(f"cameras disagree on the laser plane: camera {c}'s own points give a plane "
                                     f"{gap:.3f} mm from the others' over the field (at most "
                                     f"{limits.plane_disagree_mm} mm)")
    if plane.normal[1] < 0:
        plane = LaserPlane(-plane.normal, -plane.d_mm)
    return plane, inl
