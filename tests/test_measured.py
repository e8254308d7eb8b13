"""Observations that are not images (poses.csv, points.csv) and eye-in-hand rigs, on simulated
data with known truth and on the real two-axis positioner."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pincal.cli import main
from pincal.commands.evaluate import evaluate
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel, invert
from pincal.model.geometry import rigid_fit
from pincal.observe.record import observe
from pincal.options import FitOptions
from pincal.outputs.fit_files import write_outputs
from pincal.outputs.report.build import errors_by_row
from pincal.pipeline import run_fit
from pincal.simulate.evaluation import robot_frame_corner_error
from pincal.simulate.rig import SimulationOptions, simulate

ROOT = Path(__file__).resolve().parent.parent
POSITIONER = robot("ic_positioner").urdf
POSITIONER_POSES = ROOT / "robots" / "ic_positioner_poses"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def _fit(urdf, record, opts=None):
    """The fit outcome of an observations record."""
    kin = KinematicModel.from_urdf(urdf, record.tool_frame)
    return run_fit(kin, record, opts or FitOptions())


def _position_mm(fo, record, classic=False):
    """Mean position error [mm] of the fit (or its classic model) on another record's rows."""
    data = record.chain_data(record.joint_values(fo.kin))
    model, x = (fo.classic_model, fo.classic.x) if classic else (fo.model, fo.fine.x)
    return errors_by_row(model, x, data)[0]["position_mm"]["mean"]


def _truth(sim):
    t = json.loads((sim / "truth" / "truth.json").read_text())
    return t, KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])


# ------------------------------------------------------------------------------ the real data
def test_positioner_in_sample_and_cross_validated(capsys, tmp_path):
    """The real positioner: better than the nominal model in-sample and on each held-out half
    (reference least squares: 0.42 -> 0.37 mm in-sample, 0.39 mm cross-validated)."""
    code, out, err = run(capsys, "fit", POSITIONER, POSITIONER_POSES, "-o", tmp_path / "fit")
    assert code == 0, err
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    before = rep["errors"]["before"]["position_mm"]["mean"]
    after = rep["errors"]["after"]["position_mm"]["mean"]
    assert 0.40 < before < 0.43, before
    assert after < 0.38, after
    assert rep["errors"]["after"]["orientation_deg"]["mean"] < \
        rep["errors"]["before"]["orientation_deg"]["mean"]
    assert rep["start"]["used"] == "sweeps" and rep["identifiability"]["n_identifiable"] == 14
    assert "tool_T_board" in rep and rep["observations"] == "poses"
    assert (tmp_path / "fit" / "report.html").is_file()
    assert "calibrated" in out and "mm" in out
    # the exported URDF is the calibration: reloaded, it predicts the same poses
    cap = read_capture(POSITIONER_POSES)
    cal = KinematicModel.from_urdf(tmp_path / "fit" / "calibrated.urdf", "target_mount")
    Q = cap.joint_values(cal)
    T = np.array(rep["camera_T_base"]) @ cal.forward(Q) @ np.array(rep["tool_T_board"])
    pos = np.linalg.norm(T[:, :3, 3] - cap.measured.poses[:, :3, 3], axis=1)
    assert abs(pos.mean() * 1e3 - after) < 1e-6
    # evaluate on the same folder reads the report back
    code, out, err = run(capsys, "evaluate", POSITIONER, POSITIONER_POSES, "--calibration",
                         tmp_path / "fit" / "report.json", "-o", tmp_path / "ev.json")
    assert code == 0 and "calibrated" in out
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert abs(ev["after"]["position_mm"]["mean"] - after) < 1e-9
    assert abs(ev["before"]["position_mm"]["mean"] - before) < 1e-9
    # cross-validation: fit on one half, test on the other
    n = len(cap.images)
    halves = (np.arange(0, n, 2), np.arange(1, n, 2))
    record = observe(cap)
    for train, test in (halves, halves[::-1]):
        fo = _fit(POSITIONER, record.subset(train))
        nominal = _position_mm(fo, record.subset(test), classic=True)
        calibrated = _position_mm(fo, record.subset(test))
        assert calibrated < 0.95 * nominal, (calibrated, nominal)
        assert calibrated < 0.39


def test_positioner_without_sweeps_uses_the_initial_guess(tmp_path):
    """Rows off the single-joint sweeps only: the start comes from capture.yaml's guesses."""
    cap = read_capture(POSITIONER_POSES)
    Q = cap.joint_table
    # two rows per j1 value, on different j2 grid values: no joint is swept alone 3 times
    j1 = np.unique(np.round(Q[:, 0], 3), return_inverse=True)[1]
    j2 = np.round(Q[:, 1] / (np.pi / 8)).astype(int)
    off = [i for i in range(len(Q)) if j2[i] in (j1[i] % 16, (j1[i] + 7) % 16)]
    record = observe(cap).subset(off)
    fo = _fit(POSITIONER, record)
    assert fo.start == "initial_guess"
    assert _position_mm(fo, record) < 0.4


# ------------------------------------------------------------------------------ simulated truth
@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    """offset7 with pose, point and eye-in-hand pose observations (no rendering: fast)."""
    spec = robot("offset7")
    out = {}
    for name, kw in (("poses", {"observations": "poses"}),
                     ("points", {"observations": "points"}),
                     ("poses_eih", {"observations": "poses", "mount": "eye-in-hand"}),
                     ("poses_bad", {"observations": "poses", "corrupt_fraction": 0.05})):
        d = tmp_path_factory.mktemp(name)
        simulate(spec.urdf, d, SimulationOptions(seed=3, tool_frame=spec.tool_frame,
                                                 n_random=20, **kw))
        out[name] = d
    return out


@pytest.mark.parametrize("name", ["poses", "poses_eih"])
def test_poses_recover_the_truth(sims, tmp_path, name):
    spec = robot("offset7")
    sim = sims[name]
    mo = _fit(spec.urdf, observe(read_capture(sim / "captures")))
    t, actual = _truth(sim)
    cal, S, G, _ = mo.model.state(mo.fine.x)
    held = observe(read_capture(sim / "heldout"))
    Q = held.joint_values(mo.kin)
    if name == "poses_eih":  # points 0.6 m in front of the camera, carried by the tool
        pts = np.array([[0, 0, 0.6], [0.1, 0, 0.6], [0, 0.1, 0.6], [0, 0, 0.7]])
        err = robot_frame_corner_error(cal, invert(S), actual, np.array(t["tool_T_camera"]), Q,
                                       pts)
    else:
        pts = np.array([[0, 0, 0], [0.24, 0, 0], [0, 0.15, 0], [0.24, 0.15, 0]])
        err = robot_frame_corner_error(cal, G, actual, np.array(t["tool_T_board"]), Q, pts)
    nominal = _position_mm(mo, held, classic=True)
    after = _position_mm(mo, held)
    # noise 0.1 mm per component: a measured position is 0.16 mm off on average
    assert after < 0.25 and nominal > 10 * after, (after, nominal)
    assert err.mean() < 0.1e-3, err.mean()
    rep = write_outputs(mo, FitOptions(), spec.urdf, tmp_path / "fit", figures=False)
    assert ("tool_T_camera" in rep) == (name == "poses_eih")
    ev = evaluate(spec.urdf, sim / "heldout", tmp_path / "fit" / "report.json")
    assert abs(ev["after"]["position_mm"]["mean"] - after) < 1e-9
    assert abs(ev["before"]["position_mm"]["mean"] - nominal) < 1e-9


def test_points_recover_the_truth(sims):
    spec = robot("offset7")
    sim = sims["points"]
    cap = read_capture(sim / "captures")
    mo = _fit(spec.urdf, observe(cap))
    t, actual = _truth(sim)
    cal, _, _, table = mo.model.state(mo.fine.x)
    true_table = np.array([t["tool_points"][m] for m in cap.measured.markers])
    Q = observe(read_capture(sim / "heldout")).joint_values(mo.kin)
    Pa = np.concatenate([T[:3, :3] @ table.T + T[:3, 3:4] for T in cal.forward(Q)], axis=1).T
    Pb = np.concatenate([T[:3, :3] @ true_table.T + T[:3, 3:4] for T in actual.forward(Q)],
                        axis=1).T
    G = rigid_fit(Pa, Pb)
    err = np.linalg.norm(Pa @ G[:3, :3].T + G[:3, 3] - Pb, axis=1)
    assert err.mean() < 0.05e-3, err.mean()
    # written and evaluated on the held-out poses: the measured points within the noise
    out = sim / "fit"
    write_outputs(mo, FitOptions(), spec.urdf, out, figures=False)
    ev = evaluate(spec.urdf, sim / "heldout", out / "report.json")
    # noise 0.1 mm per coordinate: 0.16 mm mean distance
    assert ev["after"]["position_mm"]["mean"] < 0.2, ev["after"]
    assert ev["before"]["position_mm"]["mean"] > 5 * ev["after"]["position_mm"]["mean"]


def test_bad_pose_rows_are_rejected(sims, tmp_path, capsys):
    spec = robot("offset7")
    sim = sims["poses_bad"]
    code, out, err = run(capsys, "fit", spec.urdf, sim / "captures", "-o", tmp_path / "o")
    assert code == 0, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    t, _ = _truth(sim)
    bad = {c["image"].rsplit(".", 1)[0] for c in t["corrupted"]}
    rejected = {i["image"] for i in rep["images"] if i["reason"].startswith("rejected")}
    assert bad and rejected == bad
    code, out, err = run(capsys, "evaluate", spec.urdf, sim / "heldout", "--calibration",
                         tmp_path / "o" / "report.json")
    assert code == 0, err


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("edit,expect", [
    (lambda s: s.replace("0.3136623553981242", "0.9", 1), ["poses.csv, line 2", "qw", "norm"]),
    (lambda s: s.replace("id,x,y,z", "id,x,y,zz", 1), ["poses.csv, line 1", "'z'"]),
    (lambda s: s.replace("-0.5229825973510742", "nan", 1), ["poses.csv, line 2", "j1", "finite"]),
])
def test_bad_poses_csv(capsys, tmp_path, edit, expect):
    d = tmp_path / "caps"
    shutil.copytree(POSITIONER_POSES, d)
    (d / "poses.csv").write_text(edit((d / "poses.csv").read_text()))
    code, out, err = run(capsys, "fit", POSITIONER, d, "-o", tmp_path / "o")
    assert code == 2
    for e in expect:
        assert e in err, err


def test_missing_noise_and_wrong_joint(capsys, tmp_path):
    d = tmp_path / "caps"
    shutil.copytree(POSITIONER_POSES, d)
    y = (d / "capture.yaml").read_text()
    (d / "capture.yaml").write_text(y.replace("position_std: 0.0002\n", ""))
    code, out, err = run(capsys, "fit", POSITIONER, d, "-o", tmp_path / "o")
    assert code == 2 and "position_std" in err and "missing" in err
    (d / "capture.yaml").write_text(y)
    p = (d / "poses.csv").read_text()
    (d / "poses.csv").write_text(p.replace(",j2\n", ",j7\n", 1))
    code, out, err = run(capsys, "fit", POSITIONER, d, "-o", tmp_path / "o")
    assert code == 2 and "j7" in err


@pytest.mark.parametrize("name,table", [("poses", "poses.csv"), ("points", "points.csv")])
def test_positions_in_millimetres_are_named(capsys, sims, tmp_path, name, table):
    """A pose sensor's or tracker's positions written in millimetres (x, y, z 1000x): exit 2
    naming the file, that they look like millimetres and what they would be in metres; the
    same file in metres fits (nothing is written where the input is bad)."""
    d = tmp_path / "caps"
    shutil.copytree(sims[name] / "captures", d)
    lines = (d / table).read_text().splitlines()
    col = lines[0].split(",").index("x")
    for i in range(1, len(lines)):
        cells = lines[i].split(",")
        cells[col:col + 3] = [f"{1000 * float(v)!r}" for v in cells[col:col + 3]]
        lines[i] = ",".join(cells)
    (d / table).write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "fit", robot("offset7").urdf, d, "-o", tmp_path / "o")
    assert code == 2 and table in err and "millimetres" in err and "divide" in err, err
    assert "Traceback" not in err and not (tmp_path / "o").exists()
    code, _, err = run(capsys, "fit", robot("offset7").urdf, sims[name] / "captures", "-o",
                       tmp_path / "m")
    assert code in (0, 3), err


@pytest.mark.parametrize("name,table", [("poses", "poses.csv"), ("points", "points.csv")])
def test_predict_takes_a_measured_table_as_its_task(capsys, sims, tmp_path, name, table):
    """predict's task may be the poses.csv or points.csv a user measured: its joint columns,
    one pose per id (a points.csv has a row per marker), the measured columns ignored and said
    so; the figures those of a task.csv of the same readings."""
    spec = robot("offset7")
    sim = sims[name]
    code, _, err = run(capsys, "fit", spec.urdf, sim / "captures", "-o", tmp_path / "fit")
    assert code in (0, 3), err
    lines = (sim / "heldout" / table).read_text().splitlines()
    header = lines[0].split(",")
    first = header.index("joint1")
    rows, seen = [], set()
    for line in lines[1:]:
        cells = line.split(",")
        if cells[0] not in seen:
            seen.add(cells[0])
            rows.append(",".join([cells[0], *cells[first:]]))
    task = tmp_path / "task.csv"
    task.write_text("\n".join(["id," + ",".join(header[first:]), *rows]) + "\n")
    out = {}
    for what, path in (("measured", sim / "heldout" / table), ("task", task)):
        code, text, err = run(capsys, "predict", spec.urdf, path, "--calibration",
                              tmp_path / "fit" / "report.json", "-o", tmp_path / f"out-{what}.csv")
        assert code == 0, err
        out[what] = (tmp_path / f"out-{what}.csv").read_text()
        if what == "measured":
            assert f"is a {table}" in text and "ignored" in text and f"({len(rows)})" in text
    assert out["measured"] == out["task"] and len(out["task"].splitlines()) == len(rows) + 1


def test_a_column_that_names_no_joint_is_ignored_with_a_warning(capsys, sims, tmp_path):
    """A poses.csv with a column beside the readings that names no joint of the URDF (the
    tracker's measurement_temperature): fitted as without it, the summary and report.json
    warning that it was ignored; a misspelt chain joint is still refused, naming both the
    column and the joint it leaves without one, before anything heavy starts."""
    spec = robot("offset7")
    d = tmp_path / "caps"
    shutil.copytree(sims["poses"] / "captures", d)
    lines = (d / "poses.csv").read_text().splitlines()
    lines = [lines[0] + ",measurement_temperature",
             *[line + f",{20 + 0.1 * k:.1f}" for k, line in enumerate(lines[1:])]]
    (d / "poses.csv").write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "fit", spec.urdf, d, "-o", tmp_path / "o")
    assert code == 0, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    told = [w for w in rep["warnings"] if "measurement_temperature" in w]
    assert told and "ignored" in told[0] and "poses.csv" in told[0]
    assert "measurement_temperature" in out
    code, _, _ = run(capsys, "fit", spec.urdf, sims["poses"] / "captures", "-o", tmp_path / "p")
    plain = json.loads((tmp_path / "p" / "report.json").read_text())
    assert rep["errors"]["after"] == plain["errors"]["after"]
    (d / "poses.csv").write_text((d / "poses.csv").read_text().replace(",joint3,", ",jiont3,", 1))
    code, _, err = run(capsys, "fit", spec.urdf, d, "-o", tmp_path / "q")
    assert code == 2 and "'jiont3'" in err and "joint 'joint3'" in err, err


def test_a_joint_not_recorded_is_held_at_the_value_capture_yaml_gives(capsys, tmp_path):
    """A tracker's capture of offset7 whose joint7 stayed at 0.25 rad and was not recorded
    (no column): capture.yaml ``held_joints: {joint7: 0.25}`` fits it to the same numbers as
    the column would; without it the column is missing (exit 2), and held_joints naming no
    joint, a joint with a column of its own, or a value that is no number are refused."""
    import yaml

    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(4)
    Q = kin.random_joint_values(rng, 25, span=0.6)
    Q[:, 6] = 0.25
    poses = tmp_path / "poses.csv"
    poses.write_text("image," + ",".join(kin.joint_names) + "\n" + "".join(
        f"p{k:02d}," + ",".join(repr(float(v)) for v in q) + "\n" for k, q in enumerate(Q)))
    sim = tmp_path / "sim"
    simulate(spec.urdf, sim, SimulationOptions(seed=2, tool_frame=spec.tool_frame,
                                               sweep_count=0, n_random=0, n_heldout=2,
                                               observations="points",
                                               extra_poses=str(poses)))
    full = sim / "captures"
    held = tmp_path / "held"
    shutil.copytree(full, held)
    rows = [r.split(",") for r in (held / "points.csv").read_text().splitlines()]
    col = rows[0].index("joint7")
    (held / "points.csv").write_text("\n".join(",".join(r[:col] + r[col + 1:]) for r in rows)
                                     + "\n")
    code, _, err = run(capsys, "fit", spec.urdf, held, "-o", tmp_path / "none")
    assert code == 2 and "joint 'joint7'" in err and "no column" in err, err
    doc = yaml.safe_load((held / "capture.yaml").read_text())
    (held / "capture.yaml").write_text(yaml.safe_dump({**doc, "held_joints": {"joint7": 0.25}}))
    reps = {}
    for name, folder in (("column", full), ("held", held)):
        code, _, err = run(capsys, "fit", spec.urdf, folder, "-o", tmp_path / f"fit-{name}")
        assert code in (0, 3), err
        reps[name] = json.loads((tmp_path / f"fit-{name}" / "report.json").read_text())
    assert reps["held"]["errors"]["after"] == reps["column"]["errors"]["after"]
    assert [p["estimate"] for p in reps["held"]["parameters"]] == \
        [p["estimate"] for p in reps["column"]["parameters"]]
    for bad, word in (({"joint9": 0.1}, "joint9"), ({"joint1": 0.1}, "column of its own"),
                      ({"joint7": "up"}, "not a number")):
        (held / "capture.yaml").write_text(yaml.safe_dump({**doc, "held_joints": bad}))
        code, _, err = run(capsys, "fit", spec.urdf, held, "-o", tmp_path / "bad")
        assert code == 2 and word in err and "held_joints" in err, err


def test_points_with_two_readings_for_one_id(capsys, sims, tmp_path):
    d = tmp_path / "caps"
    shutil.copytree(sims["points"] / "captures", d)
    lines = (d / "points.csv").read_text().splitlines()
    cells = lines[2].split(",")
    cells[5] = str(float(cells[5]) + 0.1)
    lines[2] = ",".join(cells)
    (d / "points.csv").write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "fit", robot("offset7").urdf, d, "-o", tmp_path / "o")
    assert code == 2 and "points.csv, line 3" in err and "line 2" in err


@pytest.mark.parametrize("name", ["poses", "poses_eih", "points"])
def test_observations_json_reruns_to_the_same_bytes(sims, tmp_path, capsys, name):
    """fit writes observations.json for poses and points too; fit --observations reruns it
    without the CSVs: the same calibrated.urdf, observations.json and report (but the times)."""
    spec = robot("offset7")
    code, out, err = run(capsys, "fit", spec.urdf, sims[name] / "captures", "-o", tmp_path / "a")
    assert code == 0, err
    code, out, err = run(capsys, "fit", spec.urdf, "--observations",
                         tmp_path / "a" / "observations.json", "-o", tmp_path / "b")
    assert code == 0, err
    for f in ("calibrated.urdf", "observations.json"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    a, b = (json.loads((tmp_path / d / "report.json").read_text()) for d in "ab")
    a.pop("seconds"), b.pop("seconds")
    assert a == b and a["observations"] == name.split("_")[0]
    assert a["mount"] == ("eye-in-hand" if name.endswith("eih") else "eye-to-hand")


# ------------------------------------------------------------------ outside what was captured
def test_a_calibration_worse_than_nominal_exits_3_and_names_the_rows_outside(sims, tmp_path,
                                                                            capsys):
    """The fit passes on its held-out poses (eval.json against_nominal ok, outside_captured
    counted); with its joints' tilts spoiled by 50 mrad in report.json it leaves more than the
    nominal model there: exit 3 with both figures. predict at poses whose joint 1 lies 0.2 rad
    beyond the captured range names that joint and the excess per row, and the summary says
    how many and by how much."""
    spec = robot("offset7")
    sim = sims["poses"]
    rows = (sim / "heldout" / "poses.csv").read_text().splitlines()
    head, body = rows[0], rows[1:]
    assert len(body) >= 10
    code, out, err = run(capsys, "fit", spec.urdf, sim / "captures", "-o", tmp_path / "o")
    assert code == 0, err
    good = json.loads((tmp_path / "o" / "report.json").read_text())
    hi = good["predicted_accuracy"]["joint_range"]["upper"]
    moved = []  # the held-out readings, joint 1 moved 0.2 rad beyond the captured range
    for r in body:
        c = r.split(",")
        c[8] = repr(hi[0] + 0.2)
        moved.append(",".join(c))
    ev = tmp_path / "ev.json"
    code, out, err = run(capsys, "evaluate", spec.urdf, sim / "heldout", "--calibration",
                         tmp_path / "o" / "report.json", "-o", ev)
    assert code == 0, err
    e = json.loads(ev.read_text())
    assert e["against_nominal"]["ok"] and not e["against_nominal"]["reason"]
    assert e["outside_captured"]["of"] == len(body)
    spoiled = json.loads(json.dumps(good))
    for p in spoiled["parameters"]:  # every joint's tilt 50 mrad off
        if p["kind"] == "joint" and p["component"] in ("rx", "ry"):
            p["estimate"] += 0.05
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(spoiled))
    code, out, err = run(capsys, "evaluate", spec.urdf, sim / "heldout", "--calibration", bad,
                         "-o", ev)
    e = json.loads(ev.read_text())
    a = e["against_nominal"]
    assert code == 3 and not a["ok"] and a["calibrated"] > 1.05 * a["nominal"], a
    assert "worse than the robot's nominal model" in err and f"{a['nominal']:.4g} mm" in err
    pred, task = tmp_path / "pred.csv", tmp_path / "task.csv"
    task.write_text("\n".join(["id," + ",".join(head.split(",")[8:])]
                              + [",".join([c.split(",")[0], *c.split(",")[8:]])
                                 for c in moved]) + "\n")
    code, out, err = run(capsys, "predict", spec.urdf, task, "--calibration",
                         tmp_path / "o" / "report.json", "-o", pred)
    assert code == 0, err
    with pred.open() as fh:
        table = list(csv.DictReader(fh))
    assert all(r["outside_joint"] == head.split(",")[8] for r in table)
    assert all(abs(float(r["outside_by"]) - 0.2) < 1e-9 for r in table)
    assert f"{len(table)} of {len(table)} task poses lie outside the joint ranges" in out
    assert "by up to 11.5 deg" in out


def test_the_std_gate_judges_the_error_a_pose_will_show(sims, tmp_path, capsys):
    """--max-std-mm between the model's data-identifiable std over the captured range and the
    expected error at the captured poses (the tool frame's origin: its slide along the last
    axis merges into the target's placement, bounded by the 2 mm tolerance alone) fails the
    verdict naming the expected figure alone; at the default 5 mm the same fit passes."""
    spec = robot("offset7")
    code, out, err = run(capsys, "fit", spec.urdf, sims["poses"] / "captures", "-o",
                         tmp_path / "ok")
    rep = json.loads((tmp_path / "ok" / "report.json").read_text())
    expected = rep["accuracy"]["captured"]["expected_rms_mm"]
    model = rep["accuracy"]["predicted_tool_std_mm"]["max"]
    assert code == 0 and rep["verdict"]["ok"] and model < 0.5 < expected < 2.0, (model,
                                                                                 expected)
    code, out, err = run(capsys, "fit", spec.urdf, sims["poses"] / "captures", "-o",
                         tmp_path / "tight", "--max-std-mm", "0.5")
    rep = json.loads((tmp_path / "tight" / "report.json").read_text())
    assert code == 3 and not rep["verdict"]["ok"]
    (reason,) = rep["verdict"]["reasons"]
    assert f"expected error is {expected:.3g} mm RMS" in reason and "0.5 mm" in reason


def test_a_target_offset_the_rows_cannot_see_is_named_not_given(capsys, sims, tmp_path):
    """The gantry seen by a pose sensor, its calibration re-registered (evaluate --reregister)
    on rows whose wrist never turns: the tool keeps one orientation, so the target's offset
    cannot be told from the sensor's; the summary says so (eval.json held_unseen names what
    was held, moved_std the std of what moved) instead of printing a move as a figure; on an
    arm's rows that turn the tool every way it gives figures."""
    spec = robot("gantry4")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    sim = tmp_path / "sim"
    simulate(spec.urdf, sim, SimulationOptions(seed=3, tool_frame=spec.tool_frame,
                                               sweep_count=6, n_random=25, n_heldout=12,
                                               observations="poses"))
    code, _, err = run(capsys, "fit", spec.urdf, sim / "captures", "-o", tmp_path / "fit")
    assert code in (0, 3), err
    still = tmp_path / "still"
    shutil.copytree(sim / "heldout", still)
    rows = [r.split(",") for r in (still / "poses.csv").read_text().splitlines()]
    col = rows[0].index(kin.joint_names[3])
    for r in rows[1:]:  # the wrist at one angle: the measured poses re-made there
        r[col] = "0.3"
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    act = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", spec.tool_frame)
    S, G = np.array(truth["camera_T_base"]), np.array(truth["tool_T_board"])
    Q = np.array([[float(v) for v in r[col - 3:col + 1]] for r in rows[1:]])
    from scipy.spatial.transform import Rotation

    T = S @ act.forward(Q) @ G
    for r, t in zip(rows[1:], T, strict=True):
        q = Rotation.from_matrix(t[:3, :3]).as_quat()
        r[1:8] = [repr(float(v)) for v in (*t[:3, 3], q[3], q[0], q[1], q[2])]
    (still / "poses.csv").write_text("\n".join(",".join(r) for r in rows) + "\n")
    code, out, err = run(capsys, "evaluate", spec.urdf, still, "--calibration",
                         tmp_path / "fit" / "report.json", "--reregister", "-o",
                         tmp_path / "ev.json")
    assert code == 0, err
    ev = json.loads((tmp_path / "ev.json").read_text())
    held = ev["held_unseen"]["after"]
    assert any(h.startswith("tool_T_board.t") for h in held) or \
        ev["moved_std"]["after"]["board_mm"] > 1.0, ev
    line = next(x for x in out.splitlines() if x.startswith("placements re-registered"))
    assert "target not seen by these rows" in line, line
    # offset7's held-out poses, which turn the tool every way: figures
    arm = robot("offset7")
    code, _, err = run(capsys, "fit", arm.urdf, sims["poses"] / "captures", "-o",
                       tmp_path / "fit7")
    assert code in (0, 3), err
    code, out, err = run(capsys, "evaluate", arm.urdf, sims["poses"] / "heldout",
                         "--calibration", tmp_path / "fit7" / "report.json", "--reregister",
                         "-o", tmp_path / "ev2.json")
    line = next(x for x in out.splitlines() if x.startswith("placements re-registered"))
    assert code == 0 and "not seen" not in line, line
    # re-registered rows against the error the calibration predicts there (expected_mm: after
    # the same alignment), each row's pair and the share within the 95% value
    ex = json.loads((tmp_path / "ev2.json").read_text())["expected"]
    assert ex["unit"] == "mm" and ex["rows"] >= 10 and 0.0 <= ex["within_p95"] <= 1.0
    assert 0.3 < ex["observed_rms"] / ex["expected_rms"] < 3.0, ex


def test_evaluate_names_the_rows_that_disagree_with_the_rest(capsys, sims, tmp_path):
    """evaluate of held-out poses whose first six rows have the target's origin shifted by
    90 mm (a marker moved, the orientation unchanged) names that run, as fit would, and a lone
    row shifted 20 mm among the rest as an outlier; clean rows get no diagnosis."""
    spec = robot("offset7")
    code, _, err = run(capsys, "fit", spec.urdf, sims["poses"] / "captures", "-o",
                       tmp_path / "fit")
    assert code in (0, 3), err
    cal = tmp_path / "fit" / "report.json"

    def shifted(rows_mm: dict, name: str):
        d = tmp_path / name
        shutil.copytree(sims["poses"] / "heldout", d)
        rows = [r.split(",") for r in (d / "poses.csv").read_text().splitlines()]
        col = rows[0].index("x")
        for k, mm in rows_mm.items():
            rows[1 + k][col] = repr(float(rows[1 + k][col]) + mm * 1e-3)
        (d / "poses.csv").write_text("\n".join(",".join(r) for r in rows) + "\n")
        return d, [r[0] for r in rows[1:]]

    code, out, err = run(capsys, "evaluate", spec.urdf, sims["poses"] / "heldout",
                         "--calibration", cal, "-o", tmp_path / "clean.json")
    assert json.loads((tmp_path / "clean.json").read_text())["diagnosis"] == []
    d, names = shifted({k: 90.0 for k in range(6)}, "run")
    code, out, err = run(capsys, "evaluate", spec.urdf, d, "--calibration", cal, "-o",
                         tmp_path / "run.json")
    diag = json.loads((tmp_path / "run.json").read_text())["diagnosis"]
    runs = [x for x in diag if x["kind"] == "run"]
    assert runs and runs[0]["rows"] == names[:6], diag
    assert "diagnosis:" in out and names[0] in out
    d, names = shifted({9: 20.0}, "one")
    code, out, err = run(capsys, "evaluate", spec.urdf, d, "--calibration", cal, "-o",
                         tmp_path / "one.json")
    diag = json.loads((tmp_path / "one.json").read_text())["diagnosis"]
    assert [x["rows"] for x in diag if x["kind"] == "outliers"] == [[names[9]]], diag


def _noisy_rows(path, every: int, std_noisy: float, std_rest: float, seed: int = 0):
    """poses.csv or points.csv with std_x, std_y, std_z per row: every ``every``-th row's
    position disturbed by N(0, std_noisy) per axis and saying so, the others at ``std_rest``."""
    rng = np.random.default_rng(seed)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    x = rows[0].index("x")
    after = x + (7 if rows[0][x + 3] == "qw" else 3)
    out = [rows[0][:after] + ["std_x", "std_y", "std_z"] + rows[0][after:]]
    for i, r in enumerate(rows[1:]):
        s = std_noisy if i % every == 0 else std_rest
        if i % every == 0:
            r[x:x + 3] = [repr(float(v)) for v in np.array(r[x:x + 3], float)
                          + rng.normal(0, s, 3)]
        out.append(r[:after] + [repr(s)] * 3 + r[after:])
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(out)


@pytest.mark.parametrize("kind", ["poses", "points"])
def test_rows_weighed_by_their_own_standard_deviation(capsys, tmp_path, kind):
    """A tracker whose every third reading is 20x noisier (2 mm a coordinate, and its std
    columns say so): each row weighed by its own noise keeps every row and predicts the
    held-out poses 2x better than weighing all alike (poses: 0.19 against 0.43 mm here), the
    weights in report.json noise.rows; observations.json carries the columns (fit
    --observations gives the same fit); a std column without its fellows, or a std that is
    not positive, is bad input naming the column or the line."""
    sim = tmp_path / "sim"
    assert main(["simulate", "offset7", str(sim), "--observations", kind, "--seed", "3",
                 "--random", "60", "--heldout", "20", "--no-sweeps"]) == 0
    table = sim / "captures" / f"{kind}.csv"
    _noisy_rows(table, 3, 0.002, 0.0001)
    n_rows = len(table.read_text().splitlines()) - 1
    held = {}
    for name, extra in (("own", []), ("alike", ["--no-row-std"])):
        assert main(["fit", "offset7", str(sim / "captures"), "-o", str(tmp_path / name),
                     "--validate", str(sim / "heldout"), *extra]) == 0
        rep = json.loads((tmp_path / name / "report.json").read_text())
        held[name] = rep["accuracy"]["validation"]["mean_mm"]
        if name == "own":
            rows = rep["noise"]["rows"]
            assert rows["rows_with_std"] == n_rows and all(i["used"] for i in rep["images"])
            assert abs(rows["weights"]["min"] - (0.1 / 2.0) ** 2) < 1e-3, rows
        else:
            assert "rows" not in rep["noise"]
    assert held["own"] < 0.5 * held["alike"], held
    assert main(["fit", "offset7", "--observations", str(tmp_path / "own" / "observations.json"),
                 "-o", str(tmp_path / "again")]) == 0
    a, b = (json.loads((tmp_path / n / "report.json").read_text()) for n in ("own", "again"))
    assert a["noise"]["rows"] == b["noise"]["rows"]
    capsys.readouterr()
    text = table.read_text()
    for bad, needle in ((text.replace("std_y", "stdy", 1), "needs std_y"),
                        (text.replace(",0.0001,", ",-0.0001,", 1), "not a positive")):
        (tmp_path / "bad").mkdir(exist_ok=True)
        shutil.copy(sim / "captures" / "capture.yaml", tmp_path / "bad" / "capture.yaml")
        (tmp_path / "bad" / table.name).write_text(bad)
        code = main(["fit", "offset7", str(tmp_path / "bad"), "-o", str(tmp_path / "x")])
        err = capsys.readouterr().err
        assert code == 2 and needle in err, err
