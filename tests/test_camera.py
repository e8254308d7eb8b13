"""The camera model against cv2.projectPoints (values, Jacobians) and finite differences."""

import cv2
import numpy as np

from pincal.model.camera import Intrinsics, project, project_with_jacobians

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


BOARD_K = np.array([[1050.0, 0, 955], [0, 1052.0, 545], [0, 0, 1]])
BOARD_DIST = np.array([-0.1, 0.05, 1e-3, -5e-4, 0.0])


def _board_views(seed: int, n: int, noise_px: float):
    """(board corners (54, 3), n views' pixels (54, 2)) of a 9 x 6 board seen by BOARD_K at
    random tilts and 0.6-1.1 m, with Gaussian pixel noise."""
    from pincal.board import BoardSpec

    rng = np.random.default_rng(seed)
    obj = BoardSpec("chessboard", 9, 6, 0.03).object_points()
    views = []
    for _ in range(n):
        rvec = rng.normal(0, 0.35, 3)
        tvec = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.1)])
        uv = cv2.projectPoints(obj, rvec, tvec, BOARD_K, BOARD_DIST)[0].reshape(-1, 2)
        views.append(uv + rng.normal(0, noise_px, uv.shape))
    return obj, views, rng


def test_intrinsics_std_match_calibrate_camera_extended():
    """calibrate's std (the square roots of its covariance's diagonal, from calibrateCamera and
    cv2.projectPoints' Jacobians) are calibrateCameraExtended's own, which cost 0.2 s more."""
    from pincal.vision.intrinsics import calibrate

    obj, views, _ = _board_views(4, 20, 0.1)
    res = calibrate([obj] * len(views), views, (1920, 1080))
    o32 = [obj.astype(np.float32).reshape(-1, 1, 3)] * len(views)
    p32 = [v.astype(np.float32).reshape(-1, 1, 2) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ext = cv2.calibrateCameraExtended(o32, p32, (1920, 1080), None, None, flags=0,
                                      criteria=crit)
    np.testing.assert_allclose(res.K, ext[1], rtol=1e-9)
    want = np.asarray(ext[5], float).ravel()[:9]
    got = np.array(list(res.std.values()))
    np.testing.assert_allclose(got, want, rtol=1e-4)
    assert abs(res.K[0, 0] - 1050.0) < 5 * res.std["fx"] + 1.0


def test_calibration_leaves_out_misread_corners_and_views():
    """A board view misread by pixels (a cable along a row, a glare) and a few stray corners
    would pull calibrateCamera's K by pixels: calibrate leaves them out and finds K as from
    the clean views; on clean views it leaves nothing out."""
    from pincal.vision.intrinsics import calibrate

    obj, views, rng = _board_views(8, 24, 0.05)
    K = BOARD_K
    clean = calibrate([obj] * len(views), views, (1920, 1080))
    assert clean.left_out == () and clean.corners_left_out == 0
    bad = [v.copy() for v in views]
    bad[3][9:18] += [0.0, 4.0]  # a row of corners pulled 4 px along v (a cable)
    bad[7] += rng.normal(0, 2.0, bad[7].shape)  # a view misread everywhere
    bad[11][[5, 30]] += [[3.0, -2.0], [-2.5, 3.0]]  # two stray corners
    naive = cv2.calibrateCamera([obj.astype(np.float32)] * len(bad),
                                [b.astype(np.float32) for b in bad], (1920, 1080), None, None)
    robust = calibrate([obj] * len(bad), bad, (1920, 1080))
    assert 7 in robust.left_out and robust.corners_left_out >= 2
    err_naive = abs(naive[1][0, 0] - K[0, 0]) + abs(naive[1][0, 2] - K[0, 2])
    err = abs(robust.K[0, 0] - K[0, 0]) + abs(robust.K[0, 2] - K[0, 2])
    assert err < 0.5 * err_naive
    assert abs(robust.K[0, 0] - clean.K[0, 0]) < 3 * clean.std["fx"]
    assert abs(robust.K[0, 2] - clean.K[0, 2]) < 3 * clean.std["cx"]


def _newton(u, v, intrinsics, iterations=6):
    """Newton's method on distort(), as its formulas read: the undistortion undistort()
    writes out in place."""
    from pincal.model.camera import distort

    fx, fy, cx, cy = intrinsics[:4]
    xt, yt = (u - cx) / fx, (v - cy) / fy
    x, y = xt.copy(), yt.copy()
    for _ in range(iterations):
        xd, yd, (a, b, c, d) = distort(x, y, intrinsics[4:9])
        ex, ey = xd - xt, yd - yt
        det = a * d - b * c
        x -= (d * ex - b * ey) / det
        y -= (a * ey - c * ex) / det
    return x, y


def test_undistort_is_newtons_method_bit_for_bit_and_inverts_the_lens():
    """undistort() (the renderer's table of every pixel) gives the very bits of Newton's method
    on distort() written plainly, for lenses with every coefficient; and distorting its answer
    gives the pixel back (1e-9 px)."""
    from pincal.model.camera import undistort

    U, V = np.meshgrid(np.arange(0.0, 1920.0, 7.0), np.arange(0.0, 1080.0, 5.0))
    for intr in (INTR, np.array([900.0, 905.0, 950.0, 530.0, -0.28, 0.09, -0.002, 0.003,
                                 -0.01]), np.r_[INTR[:4], np.zeros(5)]):
        x, y = undistort(U, V, intr)
        x0, y0 = _newton(U, V, intr)
        assert np.array_equal(x, x0) and np.array_equal(y, y0)
        uv = project(np.column_stack([x.ravel(), y.ravel(), np.ones(x.size)]), intr)
        assert np.abs(uv - np.column_stack([U.ravel(), V.ravel()])).max() < 1e-9
