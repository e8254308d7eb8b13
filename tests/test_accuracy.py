"""The accuracy at task poses (identify/accuracy.py): the alignment of the root frame, the 95%
radius, the tool point, and what the data cannot see."""

import numpy as np
import pytest

from pincal.errors import InputError
from pincal.identify.accuracy import PointSpec, aligned, p95, radial, task_accuracy


def test_a_rigid_motion_of_every_point_is_aligned_away():
    rng = np.random.default_rng(0)
    P = rng.uniform(-0.5, 0.5, (12, 3))
    w, v = rng.normal(size=3), rng.normal(size=3)
    rigid = (v + np.cross(w, P))[:, :, None]  # one parameter moving every point rigidly
    other = rng.normal(size=(12, 3, 1))
    Jp = np.concatenate([rigid, other], axis=2)
    Jr = np.tile(np.concatenate([w[:, None], rng.normal(size=(3, 1))], axis=1), (12, 1, 1))
    Jp_a, Jr_a = aligned(P, Jp, Jr)
    assert np.abs(Jp_a[:, :, 0]).max() < 1e-12 and np.abs(Jr_a[:, :, 0]).max() < 1e-12
    # what is not rigid stays, less its own best rigid part
    assert np.linalg.norm(Jp_a[:, :, 1]) > 0.5 * np.linalg.norm(other)


def test_the_95_percent_radius_of_an_isotropic_error():
    J = np.tile(np.eye(3)[None], (4, 1, 1))
    C = np.diag([1e-6, 1e-6, 1e-6])  # 1 mm per axis
    assert np.allclose(radial(J, C), np.sqrt(3e-6))
    assert np.allclose(p95(J, C) / 1e-3, np.sqrt(7.8147), rtol=0.02)  # chi(3) at 95%
    flat = np.diag([4e-6, 0.0, 0.0])  # all of it along one axis: 1.96 sigma
    assert np.allclose(p95(J, flat) / 2e-3, 1.96, rtol=0.03)


def test_the_95_percent_radii_of_many_poses_are_drawn_a_chunk_at_a_time():
    """Per pose: the same draws for each pose, P95_CHUNK poses at a time, the same numbers as
    all at once; pooled over 12,000 poses: fewer draws per pose (memory bounded) and the same
    radius to the sampling's precision, chi(3) at 95% for an isotropic error."""
    from pincal.identify import accuracy as acc

    rng = np.random.default_rng(1)
    J = rng.normal(size=(700, 3, 4))
    C = np.diag([1e-6, 4e-6, 2e-6, 1e-6])
    cov = np.einsum("nkf,fg,nlg->nkl", J, C, J)
    lam = np.maximum(np.linalg.eigvalsh(cov), 0.0)
    z2 = np.random.default_rng(0).standard_normal((acc.P95_DRAWS, 3)) ** 2
    assert np.allclose(acc.p95(J, C), np.quantile(np.sqrt(z2 @ lam.T), 0.95, axis=0),
                       rtol=1e-12, atol=0)
    iso = np.tile(np.eye(3)[None], (12000, 1, 1))
    r = acc.pooled_p95(iso, np.diag([1e-6] * 3), np.zeros((3, 3)))
    assert r / 1e-3 == pytest.approx(np.sqrt(7.8147), rel=0.01)


@pytest.mark.parametrize("text", ["1,2", "a,b,c", "nan,0,0", "0,0,0,0", "tool"])
def test_a_point_that_is_not_three_numbers_is_bad_input(text):
    with pytest.raises(InputError, match="--point"):
        PointSpec.parse(text)


def test_points_parse():
    assert PointSpec.parse(None).kind == "origin" and PointSpec.parse("target").kind == "target"
    assert PointSpec.parse("0.1, 0, -0.05").xyz == (0.1, 0.0, -0.05)


def test_the_tool_point_and_the_unseen_directions(fit_offset7, sim_offset7):
    """On the paper's rig (board on the flange): the flange's slide along its own axis and the
    last joint's zero merge into the board's placement. Predicted at the board, nothing is
    unseen; at the flange, the slide is named; at a point off the last axis, the zero too; and
    the board's predicted error is the fit's own covariance pushed through (not zero, not the
    root frame's)."""
    import json

    fo = fit_offset7[0]
    t = json.loads((sim_offset7 / "truth" / "truth.json").read_text())
    Q = np.array(list(t["heldout"].values()))
    ident = fo.fine.identifiability
    names = list(fo.model.parameters.names)
    common = (fo.model, fo.fine.x, fo.fine.free, fo.fine.covariance, Q)

    def acc(point):
        return task_accuracy(*common, PointSpec.parse(point), "images",
                             fo.observations.board.centre(), ident.directions,
                             ident.explanations, names)

    board, flange, off = acc("target"), acc(None), acc("0.1,0,0.05")
    assert not any(board.unseen)
    assert {p for row in flange.unseen for p, _ in row} == {"joint7.tz"}
    assert {p for row in off.unseen for p, _ in row} == {"joint7.tz", "joint7.rz"}
    rz = max(v for row in off.unseen for p, v in row if p == "joint7.rz")
    assert 0.01 < rz < 0.1001  # 0.1 m off the axis: at most 0.1 mm per mrad, less the alignment
    s = board.summary()
    assert 1e-4 < s["tool_rms_mm"] < 0.02 and s["target_rms_px"] < 0.01
    assert np.all(board.tool_p95_mm > board.tool_mm)


def test_the_image_position_jacobian_agrees_with_finite_differences(fit_offset7):
    """task_accuracy's target_px rests on the model's analytic Jacobian of the board centre's
    image (PoseFunctions.centre_observations): against central differences of the projected
    centre (PoseFunctions.pixels)."""
    import numpy as np

    from pincal.identify.accuracy import STEP, PointSpec, PoseFunctions, sensitivities

    fo = fit_offset7[0]
    Q = fo.data.observations.joint_values[:4]
    fns = PoseFunctions(fo.model, Q, PointSpec("target"), "images",
                        fo.observations.board.centre())
    x, free = fo.fine.x, fo.fine.free
    Ju = sensitivities(fns, x, free)[3]
    for k, i in enumerate(free):
        e = np.zeros_like(x)
        e[i] = STEP
        fd = (fns.pixels(x + e) - fns.pixels(x - e)) / (2 * STEP)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(Ju[:, :, k] - fd).max() < 2e-2 * scale, fo.model.parameters.names[i]


def test_four_points_carry_a_boards_mean_square_error():
    """board_spread's four points: for any error field affine in the board point, the mean of
    |e|^2 over them is the mean over every corner (chessboard and ChArUco)."""
    from pincal.board import BoardSpec
    from pincal.identify.accuracy import board_spread

    rng = np.random.default_rng(3)
    for b in (BoardSpec("chessboard", 9, 6, 0.03),
              BoardSpec("charuco", 7, 5, 0.04, 0.03, "DICT_5X5_100")):
        pts, n = board_spread(b, b.centre())
        o = b.object_points()
        assert n[0] == len(o) and np.allclose(pts[0].mean(axis=0), o.mean(axis=0))
        for _ in range(5):
            a, M = rng.normal(size=2), rng.normal(size=(2, 3))
            every = np.mean(np.sum((a + (o - o.mean(axis=0)) @ M.T) ** 2, axis=1))
            four = np.mean(np.sum((a + (pts[0] - o.mean(axis=0)) @ M.T) ** 2, axis=1))
            assert abs(four - every) < 1e-12 * max(every, 1.0)


def test_a_new_images_rms_against_every_corner_drawn(fit_offset7):
    """image_error's expected_px and expected_p95_px against a brute-force draw over every
    corner of the board at the task poses (their own Jacobians, perspective and all): the
    model's error (the fit's covariance), a pose error (a twist covariance S given here) and
    the corner noise with a spread of its level between images, each of a size that moves the
    95% value by 5-12%."""
    from dataclasses import replace

    from pincal.identify.accuracy import PoseFunctions, image_error
    from pincal.model.observations import CornerObservations

    fo = fit_offset7[0]
    board = fo.observations.board
    Q = fo.data.observations.joint_values[:5]
    x, free, C = fo.fine.x, np.asarray(fo.fine.free), fo.fine.covariance
    S = np.diag([2e-5, 1e-5, 3e-5, 4e-5, 2e-5, 1e-5]) ** 2  # [m, rad]
    noise = replace(fo.fine.pose_noise, twist_cov=S, unit_sigma=0.06, unit_spread=0.6)
    fns = PoseFunctions(fo.model, Q, PointSpec("target"), "images", board.centre(), None, board)
    expected, p95_px = image_error(fns, x, free, C * 2500.0, noise)
    o = board.object_points()
    K, N = len(o), len(Q)
    every = CornerObservations(Q, np.repeat(np.arange(N), K), np.tile(o, (N, 1)),
                               np.zeros((N * K, 2)))
    _, J = fo.model.residual_jacobian(x, every)
    J = J.reshape(N, 2 * K, -1)[:, :, free]
    _, B = fo.model.twist_rows(x, every)
    B = np.asarray(B).reshape(N, 2 * K, 6)
    rng = np.random.default_rng(7)
    D = 20000
    dx = rng.multivariate_normal(np.zeros(len(free)), C * 2500.0, D)
    d = rng.multivariate_normal(np.zeros(6), S, D)
    level = rng.gamma(1 / 0.6 ** 2, 0.6 ** 2, D)
    for i in range(N):
        n = rng.normal(size=(D, 2 * K)) * 0.06 * np.sqrt(level)[:, None]
        e = dx @ J[i].T + d @ B[i].T + n
        rms = np.sqrt(np.mean(e ** 2, axis=1) * 2)  # per corner: both axes
        assert abs(expected[i] / np.sqrt(np.mean(rms ** 2)) - 1) < 0.03, (i, expected[i])
        assert abs(p95_px[i] / np.quantile(rms, 0.95) - 1) < 0.04, (i, p95_px[i])
        assert p95_px[i] > expected[i]


def test_an_images_noise_level_from_detections_own_std(fit_offset7):
    """by_detection: images whose noise variances are sigma^2 d_i / D (d_i their detection's
    predicted variance) give sigma back, where one common level is off; image_error then takes
    a held image's level from its own d, its spread the captures' one (a brute-force draw)."""
    from dataclasses import replace

    from pincal.identify.accuracy import PoseFunctions, image_error
    from pincal.identify.pose_noise import by_detection, image_spread

    rng = np.random.default_rng(5)
    f = rng.integers(60, 200, 300).astype(float)
    d = 1e-4 * rng.lognormal(0.0, 0.6, 300)
    D = float(np.sum(f * d) / np.sum(f))
    left = 0.004 ** 2 * (d / D) * rng.chisquare(f)
    got_D, sigma = by_detection(np.c_[left, f], d)
    assert got_D == pytest.approx(D) and sigma == pytest.approx(0.004, rel=0.02)
    assert image_spread(np.c_[left, f], float(left.sum() / f.sum())) > 0.4  # about one level
    assert by_detection(np.c_[left, f][:2], d[:2]) == (0.0, 0.0)
    assert by_detection(np.c_[left, f], np.r_[np.nan, d[1:]]) == (0.0, 0.0)

    fo = fit_offset7[0]
    board = fo.observations.board
    Q = fo.data.observations.joint_values[:4]
    x, free, C = fo.fine.x, np.asarray(fo.fine.free), fo.fine.covariance
    noise = replace(fo.fine.pose_noise, twist_cov=np.zeros((6, 6)), unit_sigma=0.05,
                    unit_spread=0.5, detection_var=2e-4, detection_sigma=0.04)
    fns = PoseFunctions(fo.model, Q, PointSpec("target"), "images", board.centre(), None, board)
    held = np.array([1e-4, 2e-4, 8e-4, np.nan])  # the last: detection gave none
    expected, p95_px = image_error(fns, x, free, C, noise, detection=held)
    plain, plain95 = image_error(fns, x, free, C, noise)
    model = plain ** 2 - 2 * 0.05 ** 2  # the model's part, the same either way
    level = np.r_[0.04 ** 2 * held[:3] / 2e-4, 0.05 ** 2]
    np.testing.assert_allclose(expected ** 2, model + 2 * level, rtol=1e-9)
    assert expected[3] == plain[3] and p95_px[3] == plain95[3]
    K = board.n_corners
    draws = rng.gamma(1 / 0.5 ** 2, 0.5 ** 2, 40000) * rng.chisquare(2 * K, 40000) / K
    for i in range(3):  # the model's part is far below the noise here
        brute = np.quantile(np.sqrt(model[i] + level[i] * draws), 0.95)
        assert p95_px[i] == pytest.approx(brute, rel=0.03), i


def test_the_images_noise_levels_spread():
    """image_spread: images of one noise level show none beyond the chi-square's spread; images
    whose variances spread by 50% about their mean show that (each of 100 corners, 2 axes, a
    twist taken)."""
    from pincal.identify.pose_noise import image_spread

    rng = np.random.default_rng(11)
    f = np.full(400, 194.0)
    same = 0.01 * rng.chisquare(f)
    level = rng.gamma(1 / 0.5 ** 2, 0.5 ** 2, 400)
    spread = 0.01 * level * rng.chisquare(f)
    assert image_spread(np.c_[same, f], float(same.sum() / f.sum())) < 0.05
    assert 0.42 < image_spread(np.c_[spread, f], float(spread.sum() / f.sum())) < 0.58
    assert image_spread(np.c_[same[:2], f[:2]], 0.01) == 0.0
