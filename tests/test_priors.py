"""The robot's tolerances as a prior (identify/tolerances.py), each pose's own error
(identify/pose_noise.py), the error a pose will show (expected_mm), and ``fit --prior``: a
calibration updated from a few new images after one joint's zero moved."""

import csv
import json

import numpy as np
import pytest
import yaml

from conftest import run_cli
from pincal.identify.prior import Prior
from pincal.identify.tolerances import Tolerances, prior_widths
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.model.parameters import ParameterMap
from pincal.outputs.urdf import write_corrected_urdf
from pincal.simulate.rig import SimulationOptions, simulate


def _offset7():
    spec = robot("offset7")
    return spec, KinematicModel.from_urdf(spec.urdf, spec.tool_frame)


def test_prior_rows_and_their_jacobian_agree_with_finite_differences():
    rng = np.random.default_rng(0)
    C = rng.normal(size=(3, 3))
    C = C @ C.T + 0.1 * np.eye(3)
    p = Prior.from_covariance([1, 4, 2], C, mean=rng.normal(size=3))
    x = rng.normal(size=6)
    free = np.array([0, 1, 2, 4])
    r, J = p.rows(x, free, 0.7)
    # r^T r / 0.7^2 is the Mahalanobis distance of x[cols] from the mean
    d = x[[1, 4, 2]] - p.mean
    assert r @ r / 0.49 == pytest.approx(d @ np.linalg.solve(C, d), rel=1e-10)
    h = 1e-6
    for k, i in enumerate(free):
        e = np.zeros(6)
        e[i] = h
        fd = (p.rows(x + e, free, 0.7)[0] - p.rows(x - e, free, 0.7)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, atol=1e-8)
    # joined with an independent one: block-diagonal, its means kept
    q = Prior.from_widths([0, 1], np.array([2.0, 3.0]))
    j = p.joined(q)
    assert list(j.cols) == [1, 4, 2, 0] and j.centre()[3] == 0.0
    np.testing.assert_allclose(j.precision(6)[0, 0], 0.25)


def test_widths_by_kind_joint_and_parameter_and_bad_values_name_the_key():
    _, kin = _offset7()
    pm = ParameterMap(kin.joint_names)
    w = prior_widths(pm, kin, Tolerances())
    j2 = kin.joint_names[1]
    names = list(pm.names)
    # offset7's axes are z: rz is each joint's zero (10 mrad), rx/ry across it (3), t* 2 mm
    assert w[names.index(f"{j2}.rz")] == pytest.approx(0.010)
    assert w[names.index(f"{j2}.rx")] == pytest.approx(0.003)
    assert w[names.index(f"{j2}.tx")] == pytest.approx(0.002)
    assert np.all(np.isinf(w[pm.frame_indices()]))  # placements: no prior
    t = Tolerances.parse({"translation_mm": 0.5, "joints": {j2: {"offset_mrad": 1.0}},
                          "parameters": {f"{j2}.ty": 4.0}}, "capture.yaml")
    w = prior_widths(pm, kin, t.with_command_line(None, 6.0))
    assert w[names.index(f"{j2}.tx")] == pytest.approx(5e-4)
    assert w[names.index(f"{j2}.ty")] == pytest.approx(4e-3)
    assert w[names.index(f"{j2}.rz")] == pytest.approx(1e-3)  # the joint's own, over all
    assert w[names.index(f"{kin.joint_names[0]}.rx")] == pytest.approx(6e-3)
    from pincal.errors import InputError

    for bad, key in (({"translation_mm": -1}, "tolerances.translation_mm"),
                     ({"scale": 1e-3}, "tolerances.scale"),
                     ({"joints": {j2: {"tz": 1}}}, f"tolerances.joints.{j2}")):
        with pytest.raises(InputError) as e:
            Tolerances.parse(bad, "capture.yaml")
        assert e.value.culprit == key
    with pytest.raises(InputError, match="nearest"):
        prior_widths(pm, kin, Tolerances(parameters={f"{j2}.tq": 1.0}))


def test_what_the_data_cannot_see_keeps_its_tolerance_and_counts(fit_offset7):
    fo, rep, _ = fit_offset7
    fine = fo.fine
    ident = rep["identifiability"]
    # every kinematic parameter is estimated; the data's own set is smaller
    assert ident["n_estimated"] > ident["n_identifiable"]
    by = {p["name"]: p for p in rep["parameters"]}
    # the slide of the last joint along its axis merges into the board's mount: the data give
    # none of its precision, its posterior is its prior (the simulator's drawn 3 mm)
    last = f"{fo.kin.joint_names[-1]}.tz"
    assert by[last]["prior_std"] == pytest.approx(0.003)
    assert by[last]["data_share"] < 1e-3
    # (the per-pose sandwich is joined to the fit's own covariance as never below either in
    # any direction, which lifts this marginal by 1%: 3.03 mm)
    assert by[last]["std"] == pytest.approx(0.003, rel=2e-2)
    assert "bounded only by its tolerance" in ident["fixed"][last]
    bounded = {b["parameter"]: b for b in ident["bounded_by_tolerance"]}
    assert last in bounded and bounded[last]["tool_mm"] > 0.5  # it moves the flange
    # a parameter the images see: its data share is near 1
    seen = next(p for p in rep["parameters"] if p["identifiable"] and p["kind"] == "joint")
    assert seen["data_share"] > 0.9
    # each pose's own error: the simulated rig has none beyond the corner noise
    noise = rep["noise"]
    assert noise["per_observation"]["unit"].startswith("px")
    assert 0.002 < noise["per_observation"]["value"] < 0.05
    assert noise["per_pose"]["translation_mm"] < 0.05
    assert fine.pose_noise is not None


def test_never_below_holds_both_covariances_also_from_a_singular_one():
    """The union of the per-pose sandwich and the fit's own covariance is at least each in
    every direction, also when the fit's has a null direction whose roundoff is negative (a
    Cholesky factor fails there, and the union had been dropped for the sandwich alone); where
    the sandwich is the larger everywhere it is the sandwich."""
    from pincal.identify.pose_noise import never_below

    rng = np.random.default_rng(4)
    G = rng.normal(size=(6, 5)) * [1e-3, 1e-3, 2e-4, 1e-5, 1e-5]
    base = G @ G.T - 3e-15 * np.eye(6)  # rank 5, its null direction's eigenvalue -3e-15
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(base)
    H = rng.normal(size=(6, 6)) * 1e-3
    cov = 0.5 * (G @ G.T) + H @ H.T * 1e-2 + 1e-9 * np.eye(6)
    out = never_below(cov, base)
    scale = np.abs(base).max()
    assert np.linalg.eigvalsh(out - base).min() > -1e-9 * scale
    assert np.linalg.eigvalsh(out - cov).min() > -1e-9 * scale
    assert np.linalg.eigvalsh(out - base).max() > 1e-3 * 1e-9  # it is not base alone
    null = np.linalg.eigh(base)[1][:, 0]
    assert null @ out @ null == pytest.approx(null @ cov @ null, rel=1e-3)
    bigger = base + 1e-6 * np.eye(6)
    np.testing.assert_allclose(never_below(bigger, base), bigger, rtol=1e-6,
                               atol=1e-12 * np.abs(bigger).max())


def test_predict_gives_the_error_a_pose_will_show(fit_offset7, sim_offset7, tmp_path, capsys):
    fo, rep, out = fit_offset7
    spec = robot("offset7")
    held = list(csv.reader((sim_offset7 / "heldout" / "joints.csv").open()))
    task = tmp_path / "task.csv"
    task.write_text("\n".join(",".join(["id", *held[0][1:]]) if k == 0 else ",".join(r)
                              for k, r in enumerate(held)) + "\n")
    code, text, _ = run_cli(capsys, "predict", spec.urdf, task, "--calibration",
                            out / "report.json", "--point", "target", "-o", tmp_path / "p.csv")
    assert code == 0
    assert text.startswith("at the task poses the point will be within")
    rows = list(csv.DictReader((tmp_path / "p.csv").open()))
    for r in rows:
        tool, exp, p95 = float(r["tool_mm"]), float(r["expected_mm"]), float(r["expected_p95_mm"])
        assert exp >= tool and p95 > exp
        assert float(r["expected_px"]) > 0.0
    acc = rep["accuracy"]["captured"]
    assert acc["expected_rms_mm"] >= acc["tool_rms_mm"]


def test_held_intrinsics_count_in_the_image_error(sim_offset7, tmp_path, capsys):
    """Intrinsics held at calibrateCamera's estimate (--hold-intrinsics): the free parameters
    follow their error (report.json covariance.held_intrinsics), and the image of the board's
    centre at a task pose sees the intrinsics move against them. predict's target_px is then
    within 2x of the calibration's own error there (the board's centre by the calibration
    against the truth, no detection noise); counted without the intrinsics' own part it had
    been many times the error (the parameters' share alone, with nothing to cancel it)."""
    from pincal.commands.predict import predict
    from pincal.model.camera import Intrinsics, project

    spec = robot("offset7")
    out = tmp_path / "held"
    code, _, _ = run_cli(capsys, "fit", spec.urdf, sim_offset7 / "captures", "-o", out,
                         "--hold-intrinsics")
    assert code in (0, 3)
    rep = json.loads((out / "report.json").read_text())
    assert "held_intrinsics" in rep["covariance"]
    held = list(csv.reader((sim_offset7 / "heldout" / "joints.csv").open()))
    task = tmp_path / "task.csv"
    task.write_text("\n".join(",".join(["id", *held[0][1:]]) if k == 0 else ",".join(r)
                              for k, r in enumerate(held)) + "\n")
    _, Q, acc, _ = predict(spec.urdf, task, out / "report.json", "target")
    without = json.loads(json.dumps(rep))
    del without["covariance"]["held_intrinsics"]
    _, _, bare, _ = predict(spec.urdf, task, without, "target")
    t = json.loads((sim_offset7 / "truth" / "truth.json").read_text())
    b = rep["board"]
    from pincal.board import BoardSpec

    c = BoardSpec("chessboard", *b["inner_corners"], b["square_size"]).centre()

    def image(urdf, placements, K, dist):
        kin = KinematicModel.from_urdf(urdf, spec.tool_frame)
        T = (np.array(placements["camera_T_base"]) @ kin.forward(Q)
             @ np.array(placements["tool_T_board"]))
        return project(T[:, :3, :3] @ c + T[:, :3, 3],
                       Intrinsics(np.array(K), np.array(dist), (1, 1)).vector())

    error = np.linalg.norm(
        image(out / "calibrated.urdf", rep, rep["intrinsics"]["K"], rep["intrinsics"]["dist"])
        - image(sim_offset7 / "truth" / "truth.urdf", t, t["K"], t["dist"]), axis=1)
    observed, predicted = (float(np.sqrt(np.mean(v ** 2))) for v in (error, acc.target_px))
    assert 0.5 < observed / predicted < 2.0, (observed, predicted)
    assert float(np.sqrt(np.mean(bare.target_px ** 2))) > 3 * predicted


@pytest.fixture(scope="module")
def repaired(tmp_path_factory):
    """offset7 whose only error is in its joints' zeros, calibrated with --params offsets (30
    random poses); then joint 4's zero moved by 0.3 degree (a motor changed) and 10 new images
    from a camera set up anew."""
    root = tmp_path_factory.mktemp("repaired")
    spec, kin = _offset7()
    zeros = (0.2, -0.15, 0.1, -0.25, 0.3, -0.1, 0.2)
    truth = {c.name: np.r_[0, 0, 0, 0, 0, np.radians(d)]
             for c, d in zip(kin.chain, zeros, strict=True)}
    before = write_corrected_urdf(spec.urdf, root / "truth1.urdf", truth)
    j4 = kin.joint_names[3]
    truth[j4] = truth[j4] + np.r_[0, 0, 0, 0, 0, np.radians(0.3)]
    after = write_corrected_urdf(spec.urdf, root / "truth2.urdf", truth)
    for urdf, name, seed, n in ((before, "a", 6, 30), (after, "b", 19, 10)):
        simulate(urdf, root / name, SimulationOptions(
            seed=seed, tool_frame=spec.tool_frame, sweep_count=0, n_random=n, n_heldout=1,
            joint_error_m=0.0, joint_error_rad=0.0))
    from pincal.cli import main

    assert main(["fit", "offset7", str(root / "a" / "captures"), "-o", str(root / "cal"),
                 "--params", "offsets"]) == 0
    return root, j4


def test_prior_recalibration_recovers_the_moved_zero_and_check_names_it(repaired, capsys):
    root, j4 = repaired
    capsys.readouterr()
    spec = robot("offset7")
    cal = root / "cal" / "report.json"
    code, text, _ = run_cli(capsys, "fit", "offset7", root / "b" / "captures", "-o",
                            root / "upd", "--params", "offsets", "--prior", cal)
    assert code == 0, text
    rep = json.loads((root / "upd" / "report.json").read_text())
    released = {r["parameter"]: r for r in rep["prior"]["released"]}
    assert list(released) == [f"{j4}.rz"], rep["prior"]
    assert released[f"{j4}.rz"]["sigma"] > 4
    assert f"{j4}.rz moved by 0.3" in text
    a = json.loads(cal.read_text())["joint_offsets"]
    b = rep["joint_offsets"]
    std = {p["name"]: p["std"] for p in rep["parameters"]}[f"{j4}.rz"]
    assert abs(b[j4] - a[j4] - np.radians(0.3)) < 2 * std, (np.degrees(b[j4] - a[j4]), std)
    # the others stay with the calibration's
    for nm in a:
        if nm != j4:
            assert abs(b[nm] - a[nm]) < np.radians(0.02), nm
    # check on the same images: changed, naming the joint and the command that updates it
    code, text, _ = run_cli(capsys, "check", spec.urdf, root / "b" / "captures",
                            "--calibration", cal, "-o", root / "chk")
    assert code == 3
    chk = json.loads((root / "chk" / "check.json").read_text())
    assert chk["verdict"] == "changed"
    assert [c["parameter"] for c in chk["changed"]] == [f"{j4}.rz"]
    assert "--prior" in chk["update"] and f"{j4}.rz by 0.3" in text


def test_capture_tolerances_reach_the_fit_and_observations_json(fit_offset7, sim_offset7,
                                                                tmp_path, capsys):
    doc = yaml.safe_load((sim_offset7 / "captures" / "capture.yaml").read_text())
    assert doc["tolerances"]["translation_mm"] == pytest.approx(3.0)  # the simulator's drawn
    obs = json.loads((fit_offset7[2] / "observations.json").read_text())
    assert obs["tolerances"]["translation_mm"] == pytest.approx(3.0)
    code, _, err = run_cli(capsys, "fit", "offset7", "--observations",
                           fit_offset7[2] / "observations.json", "-o", tmp_path / "o",
                           "--tolerance-mm", "0")
    assert code == 2 and "--tolerance-mm" in err


def test_plan_says_when_each_poses_own_error_is_above_the_target():
    """plan --task's expected error has a floor no new pose lowers: each pose's own error."""
    from pincal.plan.task import greedy_task, limits

    rng = np.random.default_rng(1)
    F = 4
    A0 = np.eye(F) * 1e6
    S = rng.normal(size=(20, 6, F)) * 1000
    W = np.eye(F) * 0.0025  # the model's part now: 0.1 mm RMS
    pose = 0.05  # mm
    tp = greedy_task(A0, S, W, 1.0, 0.04, 10, pose ** 2)
    assert not tp.reached and tp.floor_mm >= pose and tp.now_mm > tp.floor_mm
    why = limits(tp, 0.04, 10, 20, W, A0, S, 1.0, ["a", "b", "c", "d"], pose ** 2)
    assert "each pose's own error at the task point is 0.05 mm" in why
    tp = greedy_task(A0, S, W, 1.0, 0.06, 10, pose ** 2)
    assert tp.reached and tp.predicted_mm[-1] <= 0.06


def test_images_of_unlike_noise_carry_no_pose_error():
    """pose_error_present judges each image against its own noise level. Over 300 seeded sets
    of 60 images whose noise variances spread as a rendered tree's do (log-normal, a relative
    spread near 2.5) and that carry no pose error, it raises a false alarm in at most 2% (a 3
    sigma test: 0.1%), where one common level (the spread of the levels then counts as a pose
    error) raised it in more than 5%; with a rigid error of each pose's own it finds it."""
    from pincal.identify.pose_noise import POSE_TEST_SIGMA, pose_error_present

    rng = np.random.default_rng(4)
    n, f = 60, np.full(60, 102.0)
    own_alarm = common_alarm = 0
    for _ in range(300):
        level = rng.lognormal(0.0, 1.4, n)  # each image's noise variance [px^2]
        u2 = np.sum(rng.normal(size=(n, 6)) ** 2, axis=1) * level
        left = level * rng.chisquare(f)
        own_alarm += pose_error_present(u2, left, f)
        s2 = left.sum() / f.sum()
        common_alarm += u2.sum() / s2 - 6 * n > POSE_TEST_SIGMA * np.sqrt(12 * n)
    assert own_alarm <= 6 and common_alarm >= 15, (own_alarm, common_alarm)
    level = rng.lognormal(0.0, 1.2, n)
    u = rng.normal(size=(n, 6)) * np.sqrt(level)[:, None]
    d = rng.normal(size=(n, 6)) * np.sqrt(np.median(level))
    assert pose_error_present(np.sum((u + d) ** 2, axis=1), level * rng.chisquare(f), f)
    assert not pose_error_present(np.ones(1), np.ones(1) * 100, np.full(1, 100.0))
