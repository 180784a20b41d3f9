"""The camera model in NumPy for the bundle adjustment: OpenCV's pinhole and 5-term distortion.

Identical in formula to ``cv2.projectPoints`` with ``rvec``, ``tvec``, ``K``
(no skew) and ``[k1, k2, p1, p2, k3]`` (tests/calibrate check it against
OpenCV to 1e-9 px); written out because the least-squares residual function
projects thousands of corners per call and needs only arrays.
"""
from __future__ import annotations

import numpy as np

__all__ = ["rotation", "rotvec", "project"]


def rotation(rvec: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (3,) to matrix (3, 3)."""
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-12:
        k = np.array([[0, -rvec[2], rvec[1]], [rvec[2], 0, -rvec[0]], [-rvec[1], rvec[0], 0]])
        return np.eye(3) + k
    a = rvec / theta
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * (k @ k)


def rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to rotation vector (the inverse of :func:`rotation`)."""
    c = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    theta = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-6:
        # half a turn: the axis is the eigenvector of R with eigenvalue 1
        vals, vecs = np.linalg.eigh(0.5 * (R + R.T))
        return np.pi * vecs[:, np.argmax(vals)]
    return theta / (2 * np.sin(theta)) * w


def project(X_cam: np.ndarray, intr: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) to distorted pixels (N, 2).

    ``intr = [fx, fy, cx, cy, k1, k2, p1, p2, k3]``, one (9,) for all points or one row (N, 9) per point.
    """
    fx, fy, cx, cy, k1, k2, p1, p2, k3 = np.moveaxis(np.asarray(intr), -1, 0)
    x = X_cam[:, 0] / X_cam[:, 2]
    y = X_cam[:, 1] / X_cam[:, 2]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([fx * xd + cx, fy * yd + cy])
