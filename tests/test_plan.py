"""plan: poses within the joint limits that the simulator's own test calls visible, and more
information than random ones; simulate renders a plan's joints.csv."""

import csv
import json

import numpy as np

from pincal.cli import main
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.observe.record import observe
from pincal.options import PlanOptions
from pincal.plan.poses import load_rig, plan
from pincal.simulate.rig import SimulationOptions, build_rig, simulate, visible


def _rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array([[float(v) for v in r[1:]] for r in rows[1:]])


def test_plan_is_visible_and_informative(sim_offset7, fit_offset7, tmp_path, capsys):
    spec = robot("offset7")
    _, _, out = fit_offset7
    cap_yaml = sim_offset7 / "captures" / "capture.yaml"
    code = main(["plan", str(spec.urdf), "--capture", str(cap_yaml), "--calibration",
                 str(out / "report.json"), "-n", "8", "-o", str(tmp_path / "planned.csv"),
                 "--candidates", "600"])
    printed = capsys.readouterr().out
    assert code == 0 and "planned 8 poses" in printed
    header, Q = _rows(tmp_path / "planned.csv")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    assert header == ["image", *kin.joint_names] and Q.shape == (8, kin.n)
    lo, hi = kin.limits()
    assert np.all(Q >= lo) and np.all(Q <= hi)
    # against the truth: the simulator renders the planned poses on the same rig (same seed
    # and options: the actual robot and camera, not the calibration) and detection finds the
    # whole board in every one; plan's own margins hold on the true rig too
    t = json.loads((sim_offset7 / "truth" / "truth.json").read_text())
    opts = SimulationOptions(seed=t["seed"], tool_frame=spec.tool_frame, n_random=5, n_heldout=1,
                             extra_poses=str(tmp_path / "planned.csv"), n_intrinsics=0)
    rig = build_rig(kin, opts, np.random.default_rng(opts.seed))
    np.testing.assert_allclose(rig.sensor, t["camera_T_base"], atol=1e-12)
    po = PlanOptions()
    iv = rig.intrinsics.vector()
    assert all(visible(Ti, opts.board, iv, opts.image_size, po.max_tilt_deg, po.margin_px)
               for Ti in rig.camera_T_board(Q))
    simulate(spec.urdf, tmp_path / "rendered", opts)
    cap = read_capture(tmp_path / "rendered" / "captures")
    planned = [n for n in cap.images if n.startswith("plan_")]
    assert len(planned) == 8
    obs = observe(cap)
    found = {r.image: len(r.ids) for r in obs.images if r.found}
    assert all(found.get(n) == opts.board.n_corners for n in planned), found
    # D-optimal against random picks of the same candidates: a smaller predicted tool error
    kw = dict(n=8, candidates=600, seed=0)
    d = plan(spec.urdf, cap_yaml, out / "report.json", tmp_path / "d.csv", PlanOptions(**kw))
    r = plan(spec.urdf, cap_yaml, out / "report.json", tmp_path / "r.csv",
             PlanOptions(strategy="random", **kw))
    assert d["std_after_m"] < 0.8 * r["std_after_m"]
    assert r["std_after_m"] < d["std_before_m"]  # any added pose helps, the chosen ones most
    # same inputs, same bytes
    plan(spec.urdf, cap_yaml, out / "report.json", tmp_path / "d2.csv", PlanOptions(**kw))
    assert (tmp_path / "d.csv").read_bytes() == (tmp_path / "d2.csv").read_bytes()


def test_plan_bad_input(sim_offset7, fit_offset7, tmp_path, capsys):
    spec = robot("offset7")
    _, _, out = fit_offset7
    cap_yaml = sim_offset7 / "captures" / "capture.yaml"
    for argv, expect in (
            (["--capture", str(tmp_path / "nope.yaml")], "nope.yaml"),
            (["--capture", str(cap_yaml), "-n", "0"], "-n"),
            (["--capture", str(cap_yaml), "-o", str(cap_yaml)], "overwrite")):
        base = ["plan", str(spec.urdf), "--calibration", str(out / "report.json"), "-n", "4",
                "-o", str(tmp_path / "p.csv")]
        code = main(base + argv)
        err = capsys.readouterr().err
        assert code == 2 and expect in err and "Traceback" not in err, err
    rig = load_rig(spec.urdf, cap_yaml, out / "report.json")
    assert rig.mount == "eye-to-hand" and rig.sigma_px < 0.2


def test_simulate_renders_given_poses(tmp_path):
    """simulate --poses: poses whose board is seen join captures/, the others are listed; plan
    --task's predicted_mm column is read past."""
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    q_seen = np.zeros(kin.n)
    q_seen[1] = 0.1
    q_hidden = np.zeros(kin.n)
    q_hidden[0] = np.pi  # the board turned away from the camera
    path = tmp_path / "extra.csv"  # as plan --task writes it: each pose's predicted_mm last
    path.write_text("image," + ",".join(kin.joint_names) + ",predicted_mm\n"
                    + "plan_000.png," + ",".join(map(repr, q_seen.tolist())) + ",0.01\n"
                    + "plan_001.png," + ",".join(map(repr, q_hidden.tolist())) + ",0.009\n")
    code = main(["simulate", str(spec.urdf), str(tmp_path / "sim"), "--seed", "2",
                 "--tool-frame", spec.tool_frame, "--observations", "poses", "--poses",
                 str(path), "--heldout", "3"])
    assert code == 0
    t = json.loads((tmp_path / "sim" / "truth" / "truth.json").read_text())
    assert "plan_000.png" in t["images"]
    assert [s["image"] for s in t["skipped"] if s["image"].startswith("plan_")] == ["plan_001.png"]
    assert "plan_000," in (tmp_path / "sim" / "captures" / "poses.csv").read_text()


def test_the_task_greedy_keeps_its_gains_up_to_date_exactly():
    """plan --task's greedy choice (its gains kept up to date by Woodbury updates) against the
    gains formed anew each round from A^-1, trace((I + S A^-1 S^T)^-1 S A^-1 W A^-1 S^T):
    the same poses in the same order, and the predicted RMS after each the direct one's."""
    from pincal.plan.task import _rms_mm, greedy_task

    rng = np.random.default_rng(3)
    F, d, M = 40, 6, 300
    B = rng.normal(size=(F, F)) * np.logspace(0, -3, F)
    A0 = B @ B.T
    S = rng.normal(size=(M, d, F)) * 0.05
    L = rng.normal(size=(F, 9))
    W = L @ L.T
    tp = greedy_task(A0, S, W, 1e-6, 0.0, 12)
    A, chosen, after = A0 + 1e-9 * np.diag(A0).min() * np.eye(F), [], []
    for _ in range(12):
        P = S @ np.linalg.inv(A)
        gain = np.trace(np.linalg.solve(np.eye(d) + P @ np.transpose(S, (0, 2, 1)),
                                        P @ W @ np.transpose(P, (0, 2, 1))), axis1=1, axis2=2)
        gain[chosen] = -np.inf
        chosen.append(int(np.argmax(gain)))
        A = A + S[chosen[-1]].T @ S[chosen[-1]]
        after.append(_rms_mm(A, W, 1e-6))
    assert tp.chosen == chosen and len(set(chosen)) == 12
    np.testing.assert_allclose(tp.predicted_mm, after, rtol=1e-12)
    assert after[-1] < 0.5 * tp.now_mm
