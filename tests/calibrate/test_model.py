"""The bundle adjustment's camera model is OpenCV's, and its rotations Rodrigues'."""
import cv2
import numpy as np

from scanner.calibrate.model import project, rotation, rotvec


def test_projection_is_opencvs_to_a_nanopixel():
    rng = np.random.default_rng(1)
    X = rng.uniform([-20, -15, 80], [20, 15, 120], (200, 3))
    intr = np.array([1685.0, 1690.0, 641.2, 478.9, -0.15, 0.05, 3e-4, 2e-4, 0.01])
    K = np.array([[intr[0], 0, intr[2]], [0, intr[1], intr[3]], [0, 0, 1]])
    ref, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, intr[[4, 5, 6, 7, 8]])
    assert np.abs(project(X, intr) - ref.reshape(-1, 2)).max() < 1e-9


def test_rotation_round_trip_and_rodrigues():
    for w in (np.array([0.3, -0.2, 0.9]), np.array([1e-9, 0, 0]), np.array([0, np.pi - 1e-9, 0])):
        R = rotation(w)
        assert np.allclose(R, cv2.Rodrigues(w)[0], atol=1e-12)
        assert np.allclose(rotation(rotvec(R)), R, atol=1e-9)
