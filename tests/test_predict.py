"""pincal predict (commands/predict.py) and fit --task: the accuracy at task poses from the
calibration record, against the fit's own and the truth; task.csv's bad input; plan --task."""

import csv
import json

import numpy as np
import pytest

from conftest import run_cli
from pincal.model.chain import KinematicModel
from pincal.model.geometry import rigid_fit


@pytest.fixture(scope="module")
def task(sim_offset7, tmp_path_factory):
    """The session's held-out configurations as a task.csv (id,<joints>)."""
    root = tmp_path_factory.mktemp("task")
    lines = (sim_offset7 / "heldout" / "joints.csv").read_text().splitlines()
    path = root / "task.csv"
    path.write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:]]) + "\n")
    return path


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_predict_from_the_record_is_the_fits_own(fit_offset7, sim_offset7, task, tmp_path,
                                                 capsys):
    """predict rebuilds the fit's model from report.json: its figures are fit --task's (the
    same covariance, the same unseen directions), and the board's predicted error stands
    against the truth's at the task poses (the observed error after the same alignment within
    a few predicted sigmas, pose by pose)."""
    from pincal.identify.accuracy import PointSpec
    from pincal.inputs.task import read_task
    from pincal.outputs.report.accuracy import accuracy_at

    fo, rep, out = fit_offset7
    pred = tmp_path / "predicted.csv"
    code, text, _ = run_cli(capsys, "predict", "offset7", str(task), "--calibration",
                            str(out / "report.json"), "--point", "target", "-o", str(pred))
    assert code == 0 and "the board's centre" in text
    rows = _rows(pred)
    assert list(rows[0])[-11:] == ["tool_mm", "tool_p95_mm", "rot_deg", "target_px",
                                   "expected_mm", "expected_p95_mm", "expected_px",
                                   "expected_p95_px", "unseen", "outside_joint", "outside_by"]
    ids, Q = read_task(task, fo.kin)
    direct = accuracy_at(fo, Q, PointSpec("target"))
    assert [r["id"] for r in rows] == ids
    np.testing.assert_allclose([float(r["tool_mm"]) for r in rows], direct.tool_mm, rtol=1e-3)
    np.testing.assert_allclose([float(r["target_px"]) for r in rows], direct.target_px,
                               rtol=1e-3)
    # a new image's RMS: the record's the fit's own, the 95% value above the 1-sigma one
    for key in ("expected_px", "expected_p95_px"):
        np.testing.assert_allclose([float(r[key]) for r in rows], getattr(direct, key),
                                   rtol=1e-3)
    assert all(float(r["expected_p95_px"]) > float(r["expected_px"]) for r in rows)
    assert all(r["unseen"] == "" for r in rows)
    # against the truth: the board's centre at the task poses
    sim = sim_offset7
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    cal = KinematicModel.from_urdf(out / "calibrated.urdf", rep["tool_frame"])
    c = fo.observations.board.centre()
    Pc = [(T @ np.array(rep["tool_T_board"]))[:3, :3] @ c + (T @ np.array(rep["tool_T_board"]))
          [:3, 3] for T in cal.forward(Q)]
    Pt = [(T @ np.array(t["tool_T_board"]))[:3, :3] @ c + (T @ np.array(t["tool_T_board"]))
          [:3, 3] for T in actual.forward(Q)]
    Pc, Pt = np.array(Pc), np.array(Pt)
    A = rigid_fit(Pc, Pt)
    observed = np.linalg.norm(Pc @ A[:3, :3].T + A[:3, 3] - Pt, axis=1) * 1e3
    predicted = np.array([float(r["tool_mm"]) for r in rows])
    assert np.all(observed < 3.5 * predicted), (observed, predicted)
    assert 0.3 < np.sqrt(np.mean(observed ** 2)) / np.sqrt(np.mean(predicted ** 2)) < 3.0


def test_fit_task_writes_the_accuracy_where_the_task_is(sim_offset7, task, tmp_path, capsys):
    code, text, _ = run_cli(capsys, "fit", "offset7", str(sim_offset7 / "captures"), "-o",
                            str(tmp_path / "out"), "--task", str(task), "--point", "0.1,0,0.05")
    assert code == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    acc = rep["accuracy"]["task"]
    assert acc["poses"] == 6 and len(acc["tool_mm"]) == 6 and acc["tool_rms_mm"] > 0
    assert {"poses", "tool_rms_mm", "tool_max_mm", "rot_rms_deg", "target_rms_px",
            "unseen"} <= set(acc)
    assert {u["parameter"] for u in acc["unseen"]} == {"joint7.tz", "joint7.rz"}
    assert "predicted at the task poses (6 poses), the point (0.1, 0, 0.05) m" in text
    assert "not seen: joint7.rz" in text
    assert rep["accuracy"]["captured"]["poses"] == sum(i["used"] for i in rep["images"])
    # the existing keys stay
    assert rep["accuracy"]["predicted_tool_std_mm"]["max"] > 0


@pytest.mark.parametrize("edit, words", [
    (lambda s: s.replace("joint7", "wrist", 1), "'wrist'"),
    (lambda s: s.replace(",".join(s.splitlines()[1].split(",")[1:2]), "nan", 1),
     "not a finite joint value"),
    (lambda s: s.replace(s.splitlines()[2].split(",")[1], "5.0", 1), "outside the joint's"),
    (lambda s: s.replace("id,", "pose,", 1), "must start with 'id'"),
    (lambda s: "\n".join([ln.rsplit(",", 1)[0] for ln in s.splitlines()]),
     "'joint7' is on the chain"),
])
def test_task_csv_bad_input_names_the_row(fit_offset7, task, tmp_path, capsys, edit, words):
    bad = tmp_path / "task.csv"
    bad.write_text(edit(task.read_text()))
    code, _, err = run_cli(capsys, "predict", "offset7", str(bad), "--calibration",
                           str(fit_offset7[2] / "report.json"), "-o", str(tmp_path / "p.csv"))
    assert code == 2 and words in err and str(bad) in err, err


def test_a_point_that_is_not_three_numbers_is_refused(fit_offset7, task, tmp_path, capsys):
    code, _, err = run_cli(capsys, "predict", "offset7", str(task), "--calibration",
                           str(fit_offset7[2] / "report.json"), "--point", "1,2",
                           "-o", str(tmp_path / "p.csv"))
    assert code == 2 and "--point" in err


def test_plan_for_the_task_reaches_its_target(fit_offset7, sim_offset7, task, tmp_path,
                                              capsys):
    """plan --task: poses that lower the task's predicted error, each with the RMS once it and
    those before are added, as many as the target needs; an unreachable target is said so,
    with what holds it; a target of 0 is bad input."""
    out = fit_offset7[2]
    common = ["plan", "offset7", "--capture", str(sim_offset7 / "captures" / "capture.yaml"),
              "--calibration", str(out / "report.json"), "--task", str(task), "--point",
              "target", "--no-collision-check"]
    nxt = tmp_path / "next.csv"
    code, text, _ = run_cli(capsys, *common, "--target-mm", "1e-9", "-n", "1", "-o", str(nxt))
    now = float(text.split("predicted RMS tool_mm ")[1].split(" mm")[0])
    # the expected error is the model's part, which poses lower, and each pose's own: a render
    # has none (the corner noise explains the residual: the pose error's chi-square test)
    assert json.loads((out / "report.json").read_text())["noise"]["per_pose"][
        "translation_mm"] == 0.0
    target = 0.7 * now
    code, text, _ = run_cli(capsys, *common, "--target-mm", f"{target:.9g}", "-n", "30",
                            "-o", str(nxt))
    assert code == 0 and "target" in text and "reached" in text and "NOT" not in text
    rows = _rows(nxt)
    predicted = [float(r["predicted_mm"]) for r in rows]
    assert 1 <= len(rows) < 30 and predicted[-1] <= target < predicted[0] <= now
    assert list(rows[0])[-1] == "predicted_mm"
    # unreachable within the cap
    code, text, _ = run_cli(capsys, *common, "--target-mm", f"{1e-3 * target:.9g}", "-n", "2",
                            "-o", str(nxt))
    assert code == 0 and "NOT reached" in text
    assert "cannot be reached" in text or "needs more than -n 2" in text
    code, _, err = run_cli(capsys, *common, "--target-mm", "0", "-o", str(nxt))
    assert code == 2 and "--target-mm" in err
