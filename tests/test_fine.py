"""Fine identification: recovery of known errors, the identifiable set, outliers, export."""

import json

import numpy as np
import pytest

from benchmarking import synthetic_rig
from pincal.identify.fine import fine_fit
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel, exp6
from pincal.model.observations import CornerObservations
from pincal.model.parameters import ParameterMap
from pincal.model.predict import CornerModel
from pincal.options import FitOptions
from pincal.simulate.evaluation import robot_frame_corner_error


def _synthetic(name, seed=0, n_images=60, noise=0.05, corrupt=()):
    """Corners of a perturbed arm seen by the synthetic rig; the model starts from nominal."""
    spec = robot(name)
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(seed)
    camera_T_base, tool_T_board, intr, pts = synthetic_rig(kin, distance=2.0)
    pm = ParameterMap(kin.joint_names)
    x_true = pm.with_joint_corrections(pm.zeros(), np.column_stack(
        [rng.normal(0, 2e-3, (kin.n, 3)), rng.normal(0, np.radians(0.3), (kin.n, 3))]))
    x_true[pm.joint_slice.start:pm.joint_slice.start + 6] = 0.0  # the root frame: not seen
    truth = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    Q = kin.random_joint_values(rng, n_images, span=1.2)
    obs = CornerObservations.full_board(Q, pts)
    px = truth.predict(x_true, obs) + rng.normal(0, noise, (len(obs.board_points), 2))
    Qread = Q.copy()
    for i in corrupt:
        Qread[i, i % kin.n] += np.radians(3.0)
    obs = CornerObservations(Qread, obs.image_index, obs.board_points, px)
    # start: nominal kinematics, camera and board a few mm and mrad off
    start = CornerModel(kin, pm, camera_T_base @ exp6(rng.normal(0, 3e-3, 6)),
                        tool_T_board @ exp6(rng.normal(0, 3e-3, 6)), intr)
    return kin, pm, truth, x_true, start, obs, Q, pts


@pytest.mark.parametrize("name", ["offset7", "panda", "ur5"])
def test_recovers_known_errors(name):
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic(name)
    res = fine_fit(start, obs, pm.zeros(), FitOptions())
    # the equivalent kinematics: board corners in the root frame after one rigid alignment
    cal, C, B, _ = start.state(res.x)
    _, _, B_true, _ = truth.state(x_true)
    err = robot_frame_corner_error(cal, B, kin.with_corrections(pm.joint_corrections(x_true)),
                                   B_true, Q, pts)
    assert err.mean() < 5e-5, err.mean()  # [m]: the 0.05 mm bar, at 0.05 px noise from 2 m
    assert res.sigma_px == pytest.approx(0.05, rel=0.1)  # residuals at the noise level
    assert not res.rejected_images


def test_identifiable_set_of_offset7():
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic("offset7", n_images=40)
    res = fine_fit(start, obs, pm.zeros(), FitOptions(robust=False))
    ident = res.identifiability
    # 4 per revolute joint + 6 (camera) = 34 (Everett and Hollerbach's count for a pose-measuring
    # rig); the paper's 36 (28 D-H + 6 + 2) holds two the images cannot tell apart
    assert len(ident.free) == 34
    fixed = [pm.names[i] for i in ident.fixed]
    assert all(f"joint1.{c}" in fixed for c in ("tx", "ty", "tz", "rx", "ry", "rz"))
    assert "camera_T_base" in ident.explanations["joint1.tz"]
    assert "slide of joint1 along its axis" in ident.explanations["joint1.tz"]
    # joint 7's slide along its own axis is the board's offset along it (the paper's d7 / d_tz)
    assert "joint7.tz" in fixed and "tool_T_board" in ident.explanations["joint7.tz"]
    # every joint after the first gives up two of its six, the last one four (two to the board)
    for j in range(2, 7):
        assert sum(n.startswith(f"joint{j}.") for n in fixed) == 2, fixed
    assert sum(n.startswith("joint7.") for n in fixed) == 4


def test_bad_joint_readings_are_rejected_and_named():
    corrupt = (3, 17, 29, 41)
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic("offset7", seed=2, corrupt=corrupt)
    res = fine_fit(start, obs, pm.zeros(), FitOptions())
    assert sorted(res.rejected_images) == list(corrupt)
    assert all(v > 1.0 for v in res.rejected_images.values())  # [px]
    clean = _synthetic("offset7", seed=2)
    ref = fine_fit(clean[4], clean[5], pm.zeros(), FitOptions())
    cal, _, B, _ = start.state(res.x)
    cal_ref, _, B_ref, _ = clean[4].state(ref.x)
    _, _, B_true, _ = truth.state(x_true)
    true_kin = kin.with_corrections(pm.joint_corrections(x_true))
    e = robot_frame_corner_error(cal, B, true_kin, B_true, Q, pts).mean()
    e_ref = robot_frame_corner_error(cal_ref, B_ref, true_kin, B_true, Q, pts).mean()
    print(f"3-D error with 4 bad readings {e * 1e3:.5f} mm, clean {e_ref * 1e3:.5f} mm")
    assert e < 1.25 * e_ref  # measured: 1.04x


def test_single_bad_corners_are_rejected():
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic("offset7", seed=3)
    px = obs.pixels.copy()
    bad = [100, 1000, 2500]
    px[bad] += 3.0
    obs = CornerObservations(obs.joint_values, obs.image_index, obs.board_points, px)
    res = fine_fit(start, obs, pm.zeros(), FitOptions(), corner_ids=np.arange(len(px)))
    assert sorted(c for _, c, _ in res.rejected_corners) == bad
    assert not res.rejected_images


def test_fit_outputs(fit_offset7, sim_offset7):
    fo, rep, out = fit_offset7
    for key in ("camera_T_base", "tool_frame", "tool_T_board", "intrinsics", "parameters",
                "residuals_px", "images", "seconds"):
        assert key in rep
    for key in ("rms_before", "mean_before", "rms_after", "mean_after"):
        assert np.isfinite(rep["residuals_px"][key])
    p = rep["parameters"][0]
    assert set(p) >= {"name", "joint", "kind", "nominal", "rough", "estimate", "delta", "std",
                      "identifiable"}
    assert rep["residuals_px"]["mean_after"] < 0.1
    assert rep["residuals_px"]["mean_after"] < 0.2 * rep["residuals_px"]["mean_before"]
    # the corrected URDF reloads to the calibrated kinematics
    cal, *_ = fo.model.state(fo.fine.x)
    back = KinematicModel.from_urdf(out / "calibrated.urdf", "flange")
    q = cal.random_joint_values(np.random.default_rng(0), 20)
    np.testing.assert_allclose(back.forward(q), cal.forward(q), atol=1e-9)
    assert json.loads((out / "report.json").read_text())["tool_frame"] == "flange"


def test_same_inputs_same_bytes(fit_offset7, sim_offset7, tmp_path):
    from pincal.options import FitOptions
    from pincal.outputs.fit_files import write_outputs
    from pincal.pipeline import fit_outcome

    fo, rep, out = fit_offset7
    spec = robot("offset7")
    fo2 = fit_outcome(spec.urdf, sim_offset7 / "captures", FitOptions())
    rep2 = write_outputs(fo2, FitOptions(), spec.urdf, tmp_path)
    for name in ("calibrated.urdf", "observations.json"):
        assert (out / name).read_bytes() == (tmp_path / name).read_bytes(), name
    a = json.loads((out / "report.json").read_text())
    b = json.loads((tmp_path / "report.json").read_text())
    a.pop("seconds")
    b.pop("seconds")
    assert a == b  # everything but the wall times
    assert rep2["residuals_px"] == rep["residuals_px"]


def test_paper_parameters_recover_and_merge():
    """--params paper: 36 parameters, of which theta1, d1 merge into the camera and the last
    row's a into the board's dx; the fit reaches the noise as the full set does."""
    from pincal.model.paper_params import PaperParameterMap

    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic("offset7", seed=4)
    paper = PaperParameterMap(kin, start.target_ref)
    model = CornerModel(kin, paper, start.sensor_ref, start.target_ref, start.intrinsics_ref)
    res = fine_fit(model, obs, paper.zeros(), FitOptions())
    fixed = set(res.identifiability.explanations)
    assert paper.size == 36 and {"joint1.theta", "joint1.d", "joint7.a"} == fixed
    assert "camera_T_base" in res.identifiability.explanations["joint1.d"]
    # against the truth: the board corners in the root frame. D-H rows cannot hold a 6-D board
    # mount error or every 6-D joint error, so the paper's set ends above the full set's error,
    # but far below the nominal model's
    _, _, B_true, _ = truth.state(x_true)
    true_kin = kin.with_corrections(pm.joint_corrections(x_true))
    cal, _, B, _ = model.state(res.x)
    err = robot_frame_corner_error(cal, B, true_kin, B_true, Q, pts).mean()
    nominal = robot_frame_corner_error(kin, start.target_ref, true_kin, B_true, Q, pts).mean()
    print(f"paper set: {err * 1e3:.4f} mm, nominal {nominal * 1e3:.4f} mm")
    assert err < 0.1e-3 and err < 0.02 * nominal, (err, nominal)  # measured 0.069 of 7.1 mm


def test_rerun_from_observations_without_images(fit_offset7, tmp_path):
    """observations.json carries what a fit needs: the same result with no image at hand."""
    from pincal.commands.fit import fit

    _, rep, out = fit_offset7
    rep2 = fit(robot("offset7").urdf, None, tmp_path / "out", FitOptions(),
               observations=out / "observations.json")
    assert rep2["residuals_px"] == rep["residuals_px"]
    for name in ("calibrated.urdf", "observations.json"):
        assert (tmp_path / "out" / name).read_bytes() == (out / name).read_bytes(), name


@pytest.mark.parametrize("name", ["offset7", "ur5"])
def test_compressed_solve_takes_the_same_steps(name):
    """The per-image compression gives LM the same sum of squares and Gauss-Newton model: the
    same iterates as on all the pixel rows, weighted or not, full board or partial views."""
    from pincal.identify.fine import solve

    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic(name, n_images=30)
    keep = np.random.default_rng(0).random(len(obs.board_points)) < 0.7  # partial views
    for o in (obs, obs.subset(keep)):
        free = fine_fit(start, o, pm.zeros(), FitOptions(robust=False)).free
        w = np.random.default_rng(1).uniform(0.3, 1.0, len(o.board_points))
        for weights in (None, w):
            a = solve(start, o, pm.zeros(), free, FitOptions(), weights=weights, compress=False)
            b = solve(start, o, pm.zeros(), free, FitOptions(), weights=weights, compress=True)
            assert a.nfev == b.nfev
            # rounding differs (a 35-row QR, not a 3000-row one): equal to ~1e-9 relative
            np.testing.assert_allclose(b.x, a.x, atol=1e-8)
            assert b.cost == pytest.approx(a.cost, rel=1e-7)
    # the compressed residual carries the whole sum of squares
    r_c, J_c, rr = start.compressed(pm.zeros(), obs, free)
    r = start.residuals(pm.zeros(), obs)
    assert r_c @ r_c == pytest.approx(r @ r, rel=1e-10) and rr == pytest.approx(r @ r)
    _, J = start.evaluate(pm.zeros(), obs)
    np.testing.assert_allclose(J_c.T @ J_c, J[:, free].T @ J[:, free], rtol=1e-8,
                               atol=1e-6 * np.abs(J[:, free].T @ J[:, free]).max())


def test_detection_weights():
    """Unit weights change nothing; a noisy image weighed down pulls the fit less."""
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic("offset7", seed=6, n_images=40)
    rng = np.random.default_rng(7)
    px = obs.pixels.copy()
    noisy = np.isin(obs.image_index, [4, 9, 21])
    px[noisy] += rng.normal(0, 0.6, (noisy.sum(), 2))  # three blurred images
    obs = CornerObservations(obs.joint_values, obs.image_index, obs.board_points, px)
    opts = FitOptions(robust=False)
    plain = fine_fit(start, obs, pm.zeros(), opts)
    ones = fine_fit(start, obs, pm.zeros(), opts, weights=np.ones(len(px)))
    np.testing.assert_allclose(ones.x, plain.x, atol=1e-10)
    w = np.where(noisy, (0.05 / 0.6) ** 2, 1.0)
    weighted = fine_fit(start, obs, pm.zeros(), opts, weights=w)
    _, _, B_true, _ = truth.state(x_true)
    true_kin = kin.with_corrections(pm.joint_corrections(x_true))

    def err3d(res):
        cal, _, B, _ = start.state(res.x)
        return robot_frame_corner_error(cal, B, true_kin, B_true, Q, pts).mean()

    assert err3d(weighted) < err3d(plain)


def test_compression_with_the_intrinsics_refined():
    """With the camera's intrinsics among the parameters (fit --refine-intrinsics) the
    compression folds them into each image's factor: the same LM iterates and cost as on all
    the pixel rows, full boards and partial views, and the same information factor."""
    from pincal.identify.fine import solve

    kin, _, _, _, _, obs, Q, pts = _synthetic("ur5", n_images=30)
    pm = ParameterMap(kin.joint_names, intrinsics=True)
    camera_T_base, tool_T_board, intr, _ = synthetic_rig(kin, distance=2.0)
    rng = np.random.default_rng(3)
    model = CornerModel(kin, pm, camera_T_base @ exp6(rng.normal(0, 3e-3, 6)),
                        tool_T_board @ exp6(rng.normal(0, 3e-3, 6)), intr)
    assert model.compressible
    x0 = pm.zeros()
    keep = rng.random(len(obs.board_points)) < 0.7
    for o in (obs, obs.subset(keep)):
        free = fine_fit(model, o, x0, FitOptions(robust=False)).free
        assert any(pm.names[i].startswith("intrinsics") or "fx" in pm.names[i] for i in free)
        # no chord steps: the compressed solve evaluates where the full one does
        a = solve(model, o, x0, free, FitOptions(chord_steps=0), compress=False)
        b = solve(model, o, x0, free, FitOptions(chord_steps=0), compress=True)
        assert a.nfev == b.nfev
        # the focal lengths and centre [px] and distortion beside metres and radians: the
        # rounding of a worse-conditioned problem, 1e-5 of a pixel
        np.testing.assert_allclose(b.x, a.x, atol=1e-5)
        assert b.cost == pytest.approx(a.cost, rel=1e-7)
        _, J = model.residual_jacobian(x0, o)
        R = model.information_factor(x0, o)
        np.testing.assert_allclose(R.T @ R, J.T @ J, rtol=1e-8, atol=1e-7 * np.abs(J.T @ J).max())


def test_greedy_fixing_without_an_svd_per_candidate():
    """The Schur-complement test takes the same rows as an SVD of every trial set would."""
    from pincal.identify.identifiability import _greedy_rows

    def by_svd(N, order, thresholds):
        taken, rows = [], np.zeros((0, N.shape[1]))
        for t in thresholds:
            for i in order:
                if len(taken) == N.shape[1]:
                    break
                if i not in taken:
                    trial = np.vstack([rows, N[i]])
                    if np.linalg.svd(trial, compute_uv=False)[-1] > t:
                        rows, taken = trial, taken + [i]
        return taken

    rng = np.random.default_rng(3)
    thresholds = (0.3, 0.1, 1e-2, 1e-3, 1e-5)
    checked = 0
    for _ in range(300):
        c = int(rng.integers(3, 40))
        m = int(rng.integers(1, min(c, 12) + 1))
        A = rng.normal(size=(c, m))
        A[rng.random(c) < 0.4] *= rng.choice([1e-6, 1e-3, 0.05])  # weak rows
        N = np.linalg.qr(A)[0]
        order = [int(i) for i in rng.permutation(c)]
        got = _greedy_rows(N, order, thresholds)
        assert got == by_svd(N, order, thresholds)
        checked += len(got) < m  # some sets end short of m: the thresholds ran out
    assert checked < 300


def test_spread_units_keeps_a_spread_share_of_each_image():
    from pincal.identify.fine import spread_units

    idx = np.repeat([0, 1, 2], [54, 10, 17])
    obs = CornerObservations(np.zeros((3, 1)), idx, np.zeros((len(idx), 3)),
                             np.zeros((len(idx), 2)))
    keep = spread_units(obs, 16)
    assert [int(keep[idx == i].sum()) for i in range(3)] == [16, 10, 16]
    picked = np.flatnonzero(keep[:54])
    assert picked[0] == 0 and picked[-1] >= 50 and np.diff(picked).max() <= 4


def test_intrinsics_prior_pulls_as_its_covariance_says():
    """A prior on the refined intrinsics (calibrateCamera's estimate and covariance): compressed
    and on every pixel row the same solve; its rows' Jacobian matches finite differences; a
    tight prior holds K at its mean, a loose one leaves the fit where no prior puts it, and a
    1.5 px error of fx in the prior's mean is undone by the pixels, which see fx better."""
    from pincal.identify.fine import solve
    from pincal.identify.prior import Prior

    kin, _, _, _, _, obs, Q, pts = _synthetic("ur5", n_images=30)
    pm = ParameterMap(kin.joint_names, intrinsics=True)
    camera_T_base, tool_T_board, intr, _ = synthetic_rig(kin, distance=2.0)
    sl = pm.slice("intrinsics")
    cols = np.arange(sl.start, sl.stop)
    std = np.array([2.0, 2.0, 2.0, 2.0, 1e-3, 1e-3, 1e-4, 1e-4, 1e-3])
    C = np.diag(std ** 2)
    C[0, 1] = C[1, 0] = 0.99 * std[0] * std[1]  # fx and fy, as calibrateCamera has them
    prior = Prior.from_covariance(cols, C)
    np.testing.assert_allclose(prior.W.T @ prior.W, np.linalg.inv(C), rtol=1e-8)
    rng = np.random.default_rng(5)
    x = pm.zeros()
    x[cols] = rng.normal(0, std)
    free = np.arange(pm.size)
    r0, J = prior.rows(x, free, 0.05)
    h = 1e-7
    for j in cols[:3]:
        dx = np.zeros(pm.size)
        dx[j] = h
        np.testing.assert_allclose((prior.rows(x + dx, free, 0.05)[0] - r0) / h, J[:, j],
                                   rtol=1e-5, atol=1e-9)
    # the prior's mean is calibrateCamera's estimate (x = 0): fx off by 1.5 px in the reference
    biased = CornerModel(kin, pm, camera_T_base, tool_T_board,
                         type(intr)(intr.K + np.diag([1.5, 1.5, 0.0]), intr.dist,
                                    intr.image_size))
    free = fine_fit(biased, obs, pm.zeros(), FitOptions(robust=False), prior=prior).free
    assert {pm.index("intrinsics.fx"), pm.index("intrinsics.fy")} <= set(free)
    opts = FitOptions()
    same = FitOptions(chord_steps=0)  # the compressed solve evaluates where the full one does
    a = solve(biased, obs, pm.zeros(), free, same, compress=False, prior=prior, prior_scale=0.05)
    b = solve(biased, obs, pm.zeros(), free, same, compress=True, prior=prior, prior_scale=0.05)
    np.testing.assert_allclose(b.x, a.x, atol=1e-5)
    fx = pm.index("intrinsics.fx")
    # the pixels (0.05 px noise) see fx far better than the prior's 2 px: they win
    assert b.x[fx] == pytest.approx(-1.5, abs=0.1)
    tight = Prior.from_covariance(cols, C * 1e-8)
    t = solve(biased, obs, pm.zeros(), free, opts, prior=tight, prior_scale=0.05)
    assert abs(t.x[fx]) < 1e-3
    loose = Prior.from_covariance(cols, C * 1e8)
    free_all = fine_fit(biased, obs, pm.zeros(), FitOptions(robust=False)).free
    lo = solve(biased, obs, pm.zeros(), free_all, opts, prior=loose, prior_scale=0.05)
    no = solve(biased, obs, pm.zeros(), free_all, opts)
    assert lo.x[fx] == pytest.approx(no.x[fx], abs=0.02)


def test_per_image_median_against_numpy():
    from pincal.identify.fine import per_image_median

    rng = np.random.default_rng(7)
    for _ in range(100):
        N = int(rng.integers(1, 8))
        idx = np.repeat(np.arange(N), rng.integers(0, 6, N))
        obs = CornerObservations(np.zeros((N, 1)), idx, np.zeros((len(idx), 3)),
                                 np.zeros((len(idx), 2)))
        r = rng.normal(size=2 * len(idx))
        d = np.linalg.norm(r.reshape(-1, 2), axis=1)
        want = [np.median(d[idx == i]) if np.any(idx == i) else np.nan for i in range(N)]
        np.testing.assert_allclose(per_image_median(r, obs), want)


def test_intrinsics_refined_by_default_only_when_calibrated_from_the_images():
    """K and dist found by calibrateCamera (a covariance known) are refined with a prior by
    default; given ones are held unless asked; --hold-intrinsics and the paper's set hold them;
    poses and points have none."""
    from types import SimpleNamespace

    from pincal.identify.models import refines_intrinsics

    def obs(kind="images", cov=True):
        return SimpleNamespace(kind=kind, camera=SimpleNamespace(
            covariance=np.eye(9) if cov else None))

    assert refines_intrinsics(obs(), FitOptions())
    assert not refines_intrinsics(obs(cov=False), FitOptions())
    assert refines_intrinsics(obs(cov=False), FitOptions(refine_intrinsics=True))
    assert not refines_intrinsics(obs(), FitOptions(hold_intrinsics=True))
    assert not refines_intrinsics(obs(), FitOptions(intrinsics_prior=False))
    assert not refines_intrinsics(obs(), FitOptions(params="paper"))
    assert not refines_intrinsics(obs("poses"), FitOptions())


def _off_the_solution(name):
    """A synthetic rig's fine model and observations, its fit (no robust passes) and a start 5
    std off that fit in every free parameter, as the robust passes leave it."""
    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic(name, n_images=40)
    res = fine_fit(start, obs, pm.zeros(), FitOptions(robust=False))
    z = res.x.copy()
    z[res.free] += 5.0 * np.sqrt(np.diag(res.covariance)) * np.random.default_rng(2).choice(
        [-1.0, 1.0], len(res.free))
    return start, obs, res, res.free, z


@pytest.mark.parametrize("name", ["offset7", "ur5"])
def test_the_final_solve_stops_when_the_step_left_is_negligible(name):
    """The final solve stops where the Gauss-Newton step left would move the estimate by less
    than step_tol of its std: against MINPACK's own tests alone (step_tol 0) it saves
    evaluations, and the two estimates differ by under step_tol standard deviations in every
    combination of the parameters (the Mahalanobis length of their difference)."""
    from pincal.identify.fine import solve

    start, obs, res, free, z = _off_the_solution(name)
    settling = solve(start, obs, z, free, FitOptions())
    minpack = solve(start, obs, z, free, FitOptions(step_tol=0.0))
    assert settling.nfev < minpack.nfev
    assert "step_tol" in settling.message
    d = (settling.x - minpack.x)[free]
    assert float(np.sqrt(d @ np.linalg.solve(res.covariance, d))) < 0.02
    # a coarse solve stops by the same test, at coarse_tol of the cost
    coarse = solve(start, obs, z, free, FitOptions(), tol=1e-3)
    assert coarse.cost <= settling.cost * (1 + 1e-3)


@pytest.mark.parametrize("name", ["offset7", "ur5"])
def test_trial_points_are_tested_and_stepped_with_the_last_jacobian(name, monkeypatch):
    """At a trial point the settling test is made with the last Jacobian (the residuals
    alone evaluated), and a step left within 100 step_tol is taken with that Jacobian too:
    from 5 std off, one Jacobian for the solve (two without chord steps, four for MINPACK's
    tests), the estimate within step_tol std of MINPACK's. A chord's Jacobian is that of the
    point a step before, so the solve keeps none for the covariance (fine_fit takes it at the
    estimate: test_the_covariance_is_the_posterior_at_the_estimate); without chord steps the
    solve's last Jacobian is at its estimate, and kept."""
    from pincal.identify.fine import solve

    start, obs, res, free, z = _off_the_solution(name)
    jacobians = []
    whole = CornerModel.compressed
    monkeypatch.setattr(CornerModel, "compressed",
                        lambda self, *a, **k: jacobians.append(1) or whole(self, *a, **k))

    def run(opts):
        jacobians.clear()
        s = solve(start, obs, z, free, opts)
        return s, len(jacobians)

    (chordal, n_chordal), (tested, n_tested), (minpack, n_minpack) = (
        run(FitOptions()), run(FitOptions(chord_steps=0)), run(FitOptions(step_tol=0.0)))
    assert (n_chordal, n_tested) == (1, 2) and n_minpack >= 4
    for s in (chordal, tested):
        d = (s.x - minpack.x)[free]
        assert float(np.sqrt(d @ np.linalg.solve(res.covariance, d))) < 0.02
    assert chordal.information is None and tested.information is None


@pytest.mark.parametrize("name,seed", [("scara4", 1), ("offset7", 2), ("ur5", 2)])
def test_the_covariance_is_the_posterior_at_the_estimate(name, seed):
    """With the tolerance prior, the covariance C is (J^T J / sigma^2 + P)^-1 with J at the
    estimate itself: then no change of the parameters C allows at one sigma (any unit vector
    u, C^1/2 u) moves the captured corners by more than their noise allows, the eigenvalues
    of C^1/2 J^T J C^1/2 / sigma^2 at most 1. Taken from the Jacobian of the point a chord
    step before, it had been up to 14 on these rigs (2.3 on the SCARA): the directions only
    the prior bounds had turned into what the data see, and a SCARA's hand camera's predicted
    target_px came out 5x the truth's error at 0.05 px of corner noise."""
    from pincal.identify.tolerances import prior_widths
    from pincal.inputs.tolerances import Tolerances

    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic(name, seed=seed, n_images=40)
    res = fine_fit(start, obs, pm.zeros(), FitOptions(),
                   tolerance=prior_widths(pm, kin, Tolerances()))
    J = start.residual_jacobian(res.x, obs)[1][:, res.free]
    L = np.linalg.cholesky(res.covariance)
    seen = np.linalg.eigvalsh(L.T @ (J.T @ J) @ L) / res.sigma_px ** 2
    assert seen.max() <= 1.0 + 1e-6, seen.max()
    assert seen.max() > 0.99  # the data do see some direction: the test can fail both ways


def test_a_final_solve_stopped_at_max_nfev_is_said(fit_offset7, tmp_path, capsys):
    """A fit whose final solve stops at --max-nfev before its step settles says so
    (report.json ``warnings`` and the summary's warning line); the same fit settled says
    nothing of it."""
    from pincal.cli import main
    from pincal.identify.fine import unsettled

    _, rep, out = fit_offset7
    assert rep["convergence"]["solves"][-1][0] == "final"
    assert not unsettled(rep["convergence"]["solves"], 200)
    assert not [w for w in rep["warnings"] if "--max-nfev" in w]
    stopped = tmp_path / "stopped"
    code = main(["fit", "offset7", "--observations", str(out / "observations.json"), "-o",
                 str(stopped), "--max-nfev", "3", "--step-tol", "0"])
    text = capsys.readouterr().out
    got = json.loads((stopped / "report.json").read_text())
    final = got["convergence"]["solves"][-1]
    assert final[0] == "final" and final[1] == 3 and "maximum number" in final[2]
    said = [w for w in got["warnings"] if "--max-nfev 3" in w]
    assert code in (0, 3) and len(said) == 1 and "before its step settled" in said[0]
    assert f"warning: {said[0]}" in text


@pytest.mark.parametrize("name", ["scara4", "offset7"])
def test_held_intrinsics_sensitivity_against_refits(name):
    """dx_F = -A dk (pincal.identify.models.intrinsics_sensitivity), the free parameters'
    response to the intrinsics a fit holds, against the fit made again with each of fx, cx
    and k1 moved (central differences of the whole MAP solve, tolerance prior and all): within
    1% of the largest response (0.14-0.25% on fx). Without the prior's part of the normal
    matrix A was 50-56% off: it had no answer along what only the prior bounds."""
    from pincal.identify.models import intrinsics_sensitivity
    from pincal.identify.tolerances import prior_widths
    from pincal.inputs.tolerances import Tolerances
    from pincal.model.camera import Intrinsics

    kin, pm, truth, x_true, start, obs, Q, pts = _synthetic(name, seed=1, n_images=40)
    widths = prior_widths(pm, kin, Tolerances())
    opts = FitOptions(step_tol=0.0, ftol=1e-15, xtol=1e-15, gtol=1e-15)
    res = fine_fit(start, obs, pm.zeros(), opts, tolerance=widths)
    A = intrinsics_sensitivity(start, res, obs)
    k0 = start.intrinsics_ref.vector()
    for k, step in ((0, 0.5), (2, 0.5), (4, 1e-3)):
        x = []
        for sign in (1, -1):
            v = k0.copy()
            v[k] += sign * step
            K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
            intr = Intrinsics(K, v[4:], start.intrinsics_ref.image_size)
            moved = CornerModel(kin, pm, start.sensor_ref, start.target_ref, intr)
            again = fine_fit(moved, obs, pm.zeros(), opts, tolerance=widths,
                             candidates=res.free)
            assert np.array_equal(again.free, res.free)
            x.append(again.x[res.free])
        fd = (x[0] - x[1]) / (2 * step)
        np.testing.assert_allclose(fd, -A[:, k], atol=0.01 * np.abs(A[:, k]).max())
