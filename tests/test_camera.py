"""The camera model against cv2.projectPoints (values, Jacobians) and finite differences."""

import cv2
import numpy as np

from pincal.camera import Intrinsics, project, project_with_jacobians

INTR = np.array([1060.0, 1058.0, 962.0, 541.0, 0.08, -0.15, 0.001, -0.0015, 0.05])


def _points(seed=0, n=60):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n),
                            rng.uniform(0.6, 1.8, n)])


def test_values_match_opencv():
    P = _points()
    K = Intrinsics.from_vector(INTR, (1920, 1080))
    uv_cv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.K, K.dist)
    # tolerance: both are double precision evaluations of the same polynomial
    np.testing.assert_allclose(project(P, INTR), uv_cv.reshape(-1, 2), atol=1e-9)


def test_jacobians_match_opencv():
    P = _points(1)
    K = Intrinsics.from_vector(INTR, (1920, 1080))
    _, jac = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.K, K.dist)
    _, d_point, d_intr = project_with_jacobians(P, INTR)
    # OpenCV's columns: rvec(3) tvec(3) fx fy cx cy k1 k2 p1 p2 k3; with R = I, d/dtvec = d/dP
    np.testing.assert_allclose(d_point.reshape(-1, 3), jac[:, 3:6], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(d_intr.reshape(-1, 9), jac[:, 6:15], rtol=1e-9, atol=1e-6)


def test_jacobians_match_finite_differences():
    P = _points(2)
    _, d_point, d_intr = project_with_jacobians(P, INTR)
    h = 1e-7
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        num = (project(P + e, INTR) - project(P - e, INTR)) / (2 * h)
        # [px/m]; entries are ~1e3, central differences good to ~1e-5 relative here
        np.testing.assert_allclose(d_point[:, :, k], num, rtol=1e-6, atol=1e-3)
    for k in range(9):
        e = np.zeros(9)
        e[k] = h
        num = (project(P, INTR + e) - project(P, INTR - e)) / (2 * h)
        np.testing.assert_allclose(d_intr[:, :, k], num, rtol=1e-6, atol=1e-4)


def test_intrinsics_vector_round_trip():
    K = Intrinsics.from_vector(INTR, (1920, 1080))
    np.testing.assert_array_equal(K.vector(), INTR)
    assert K.image_size == (1920, 1080)
