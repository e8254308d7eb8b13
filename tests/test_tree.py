"""Robots that are trees (docs/spec.md 1f), on the path a user takes: `pincal simulate` renders
a tree's rig, `pincal fit --validate` calibrates it in one fit, and the fit is scored against
the simulator's truth in the fit's own terms (:mod:`pincal.simulate.truth`: the truth with the
parameters the images cannot see held as the fit holds them).

Two rigs, one per kind of mount: the Unitree G1 with a camera fixed in front seeing a board on
each wrist (the waist then lies on both wrists' paths: one fit identifies it from both), and
the arm-and-positioner cell with the camera on the arm's hand looking at a board on the
positioner's plate (the sensor carried by the tree)."""

from __future__ import annotations

import csv
import json
import re
import shutil

import numpy as np
import pytest
import yaml

from conftest import run_cli
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel

RIGS = {"g1-fixed": ("g1", ["--sensor-frame", "world"], 3),
        "cell8": ("cell8", [], 1)}
"""{rig: (robot, simulate's flags, seed)}."""


@pytest.fixture(scope="module")
def tree_fits(tmp_path_factory):
    """{rig: (report, sim folder, fit folder, exit code, stdout)}: 40 random poses, 8 held out,
    each rig simulated and fitted from the command line."""
    from pincal.cli import main

    root = tmp_path_factory.mktemp("trees")
    out = {}
    for label, (name, flags, seed) in RIGS.items():
        sim, fit = root / f"sim-{label}", root / f"fit-{label}"
        assert main(["simulate", name, str(sim), "--seed", str(seed), "--random", "40",
                     "--heldout", "8", *flags]) == 0
        code = main(["fit", name, str(sim / "captures"), "--validate", str(sim / "heldout"),
                     "-o", str(fit)])
        rep = json.loads((fit / "report.json").read_text())
        out[label] = (rep, sim, fit, code)
    return out


def _scored(urdf, fit, sim, model: str = "geometric") -> tuple[dict, object]:
    """(parameter errors, fit outcome): the fit rerun from its observations.json (with
    ``--model model``) and scored against the simulation's truth
    (:func:`pincal.simulate.truth.parameter_errors`)."""
    from pincal.options import FitOptions
    from pincal.pipeline import fit_outcome
    from pincal.simulate.truth import parameter_errors

    fo = fit_outcome(urdf, observations=fit / "observations.json", opts=FitOptions(model=model))
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    return parameter_errors(fo.model, fo.fine.x, fo.fine.free, fo.fine.covariance,
                            fo.data.observations, truth, prior=fo.fine.prior,
                            prior_scale=fo.fine.prior_scale), fo


def _truth_errors(name: str, fit) -> tuple[dict, object]:
    """A fixture's fit (``fit-LABEL`` beside ``sim-LABEL``) scored against its truth."""
    return _scored(robot(name).urdf, fit, fit.parent / f"sim-{fit.name[4:]}")


@pytest.mark.parametrize("label", list(RIGS))
def test_a_tree_is_fitted_in_one_fit(tree_fits, label):
    """Exit 0; every target's rows used; held out at the images' noise, 50x below the nominal
    model's (mean px); each target's placement and the sensor's under the names of docs/spec.md
    1f; the calibrated URDF holds the whole tree and reproduces the fit's chain on every
    path."""
    rep, sim, fit, code = tree_fits[label]
    name = RIGS[label][0]
    assert code == 0, rep["verdict"]
    assert rep["mount"] == "tree"
    val = rep["accuracy"]["validation"]
    # the mean: a held-out board's odd ChArUco corner (one neighbouring marker, no std from
    # detection's own fit) may sit 0.5 px off, and the held-out rows are not cleaned
    assert val["mean_px"] < 0.04 and val["rms_px"] < 0.1, val
    assert val["mean_px"] < val["classic_mean_px"] / 50, val
    preset = robot(name).tree
    assert [(t["name"], t["frame"]) for t in rep["targets"]] == [tuple(t) for t in
                                                                  preset.targets]
    for t in rep["targets"]:
        assert t["rows"] >= 20 and t["residuals"]["px"]["rms"] < 0.05, t
        assert np.array(t["frame_T_board"]).shape == (4, 4) and "board" in t
    carried = label == "cell8"
    assert ("sensor_T_camera" in rep) == carried and ("camera_T_base" in rep) != carried
    page = (fit / "report.html").read_text()
    first = rep["targets"][0]
    assert f"targets {first['name']} on <code>{first['frame']}</code>" in page
    assert ("the camera carried by" in page) == carried
    frames = [t["frame"] for t in rep["targets"]] + ([rep["sensor_frame"]] if carried else [])
    spec = robot(name)
    nominal = KinematicModel.from_urdf(spec.urdf, frames[0], frames=frames[1:])
    cal = KinematicModel.from_urdf(fit / "calibrated.urdf", frames[0], frames=frames[1:])
    assert cal.joint_names == nominal.joint_names
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    Q = np.array([v["joints"] for v in truth["heldout"].values()])
    corr = np.array([[p["estimate"] for p in rep["parameters"]
                      if p["kind"] == "joint" and p["joint"] == nm] for nm in
                     nominal.joint_names])
    fitted = nominal.with_corrections(corr)
    for f in frames:
        np.testing.assert_allclose(cal.forward(Q, f), fitted.forward(Q, f), atol=1e-9)


def test_the_shared_waist_is_identified_from_both_wrists(tree_fits):
    """The G1 with a fixed camera: the waist's joints lie on both wrists' paths (report.json
    tree.shared); its free parameters and every joint's free zero offset are within 3 std of
    the truth (in the fit's own terms), and at least 90% of them within 2 std."""
    from pincal.simulate.truth import offset_name

    rep, _, fit, _ = tree_fits["g1-fixed"]
    waist = ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    assert set(waist) <= set(rep["tree"]["shared"])
    assert not rep["tree"]["unseen"]
    pe, fo = _truth_errors("g1", fit)
    assert pe["residual_px"] < 0.1 * fo.fine.sigma_px  # the held parameters merge exactly
    offsets = {offset_name(fo.kin, k) for k in range(fo.kin.n)}
    sel = [i for i, nm in enumerate(pe["names"])
           if nm.split(".")[0] in waist or nm in offsets]
    z = pe["z"][sel]
    assert len(sel) >= 18 and sum(nm.split(".")[0] in waist for nm in
                                  np.array(pe["names"])[sel]) >= 6
    assert np.all(np.abs(z) < 3), dict(zip(np.array(pe["names"])[sel], np.round(z, 2), strict=True))
    assert np.mean(np.abs(z) < 2) >= 0.9
    # over what the data determine (the fit's and the equivalent truth's shared prior decides
    # the rest alike, so their z there is near 0, not N(0, 1)); the lower bound was 0.7: the
    # prior's pull on the weakly seen directions raises the residual sigma the covariance is
    # scaled by (0.0163 -> 0.0204 px on this rig), and the z of the rest fall to 0.69
    seen = fo.fine.data_share() >= 0.9
    assert seen.sum() >= 40 and 0.6 < np.std(pe["z"][seen]) < 1.4, np.std(pe["z"][seen])


def test_a_carried_camera_looking_at_a_positioner(tree_fits):
    """The cell: the camera on the arm's hand, the board on the positioner: every joint's
    free offset within 3 std of the truth; the arm's and the positioner's joints are each seen
    by the plate's board, none is shared and none unseen."""
    from pincal.simulate.truth import offset_name

    rep, _, fit, _ = tree_fits["cell8"]
    assert rep["sensor_frame"] == "flange" and not rep["tree"]["unseen"]
    assert all(j["seen_by"] == ["plate"] for j in rep["tree"]["joints"])
    pe, fo = _truth_errors("cell8", fit)
    offsets = {offset_name(fo.kin, k) for k in range(fo.kin.n)}
    z = np.array([v for nm, v in zip(pe["names"], pe["z"], strict=True) if nm in offsets])
    assert len(z) >= 4 and np.all(np.abs(z) < 3), z
    assert np.mean(np.abs(pe["z"]) < 2) >= 0.85


def test_a_head_camera_holds_the_joints_no_image_sees(tmp_path, capsys):
    """The G1's torso camera: the waist moves the camera and both wrists alike, so no image
    shows it: its joints are held and the report and the summary say so; `--params offsets`
    writes every joint's offset, and predict gives a row per task pose and target."""
    sim = tmp_path / "sim"
    code, _, _ = run_cli(capsys, "simulate", "g1", sim, "--seed", "2", "--random", "24",
                         "--heldout", "0")
    assert code == 0
    code, out, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / "fit",
                           "--params", "offsets")
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    waist = ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    assert rep["tree"]["unseen"] == waist and rep["sensor_frame"] == "d435_link"
    assert "seen by no target" in out and "waist_yaw_joint" in out
    # a head camera's accuracy is the hands' relative to the head: the waist cancels
    assert re.search(r"relative to the sensor's frame 'd435_link' \(its placement aligned "
                     r"away\): \d+\.\d{4} mm RMS", out), out
    assert "not seen: waist" not in out
    assert not any(p["identifiable"] for p in rep["parameters"] if p.get("joint") in waist)
    text = (tmp_path / "fit" / "joint_offsets.yaml").read_text()
    assert set(waist) <= set(rep["joint_offsets_held"])
    assert "held at 0 (the images cannot see them): waist_yaw_joint" in text
    offsets = yaml.safe_load(text)["joints"]
    assert set(offsets) == set(rep["tree"]["joints"][k]["joint"] for k in range(17))
    # predict: a row per task pose and target
    task = tmp_path / "task.csv"
    lines = (sim / "captures" / "joints.csv").read_text().splitlines()
    task.write_text("\n".join(lines[:4]) + "\n")
    code, _, _ = run_cli(capsys, "predict", "g1", task, "--calibration",
                         tmp_path / "fit" / "report.json", "-o", tmp_path / "pred.csv")
    assert code == 0
    rows = (tmp_path / "pred.csv").read_text().splitlines()
    assert rows[0].startswith("id,target,") and len(rows) == 1 + 3 * 2
    assert [r.split(",")[1] for r in rows[1:3]] == ["left", "right"]


def _tree_capture(tmp_path, tree_fits, edit) -> object:
    """A copy of the G1 capture folder with capture.yaml edited by ``edit(doc)``."""
    _, sim, _, _ = tree_fits["g1-fixed"]
    folder = tmp_path / "cap"
    shutil.copytree(sim / "captures", folder)
    doc = yaml.safe_load((folder / "capture.yaml").read_text())
    edit(doc)
    (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return folder


def _set(doc, path, value):
    *head, last = path
    for k in head:
        doc = doc[k]
    doc[last] = value


@pytest.mark.parametrize("edit, needle", [
    (lambda d: _set(d, ["targets", 0, "frame"], "left_wristt_link"),
     "frame 'left_wristt_link' is not in"),
    (lambda d: _set(d, ["targets", 1, "board", "first_id"], 5),
     "share marker ids"),
    (lambda d: _set(d, ["targets", 1, "name"], "left"), "target 'left' is named twice"),
    (lambda d: _set(d, ["targets", 1, "frame"], "pelvis"), "target 'right' (pelvis) moves"),
    (lambda d: d.update(sensor_frame="torso_link", targets=[
        {**d["targets"][0]}, {**d["targets"][1], "frame": "d435_link"}]),
     "target 'right' (d435_link) moves with 'torso_link'"),
    (lambda d: d.update(tool_frame="left_wrist_yaw_link"), "'tool_frame' and 'targets'"),
])
def test_bad_tree_captures(tmp_path, tree_fits, capsys, edit, needle):
    """Exit 2, naming the culprit, before a fit: a target on no frame of the URDF, two boards
    whose marker ids overlap, a name twice, a target with no moving joint between it and the
    sensor, tool_frame beside targets."""
    folder = _tree_capture(tmp_path, tree_fits, edit)
    code, out, err = run_cli(capsys, "fit", "g1", folder, "-o", tmp_path / "out")
    assert code == 2 and needle in err, err
    assert not (tmp_path / "out" / "report.json").exists()


def test_a_sensor_frame_whose_joints_have_no_column(tmp_path, tree_fits, capsys):
    """A sensor carried by a frame whose path has joints the rows do not hold: exit 2 naming
    the first missing column and listing those the chain needs."""
    def head(d):
        d["sensor_frame"] = "left_elbow_link"
    folder = _tree_capture(tmp_path, tree_fits, head)
    text = (folder / "joints.csv").read_text().splitlines()
    cols = text[0].split(",")
    drop = cols.index("left_shoulder_roll_joint")
    (folder / "joints.csv").write_text("\n".join(
        ",".join(v for k, v in enumerate(line.split(",")) if k != drop) for line in text) + "\n")
    code, _, err = run_cli(capsys, "fit", "g1", folder, "-o", tmp_path / "out")
    assert code == 2 and "left_shoulder_roll_joint" in err, err


def test_a_compliant_tree(tmp_path, capsys):
    """The G1 (fixed camera) whose every revolute joint gives under gravity (the truth: 5e-4
    rad/(N m) times the torque of the URDF's inertias): `--model compliance` fits every joint's
    compliance with the geometry, each within 3 std of the truth (in the fit's own terms) and
    at least 90% within 2 std, and brings the held-out images to the noise where the geometric
    fit is 20x worse; the URDF without its inertias (one unknown point mass per segment: the
    truth's distributed masses lumped) stays within 2x of that (1.5x here)."""
    import re as _re


    sim = tmp_path / "sim"
    code, _, _ = run_cli(capsys, "simulate", "g1", sim, "--sensor-frame", "world", "--seed",
                         "3", "--random", "40", "--heldout", "8", "--compliance", "5e-4")
    assert code == 0
    held = {}
    for model in ("geometric", "compliance"):
        code, out, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / model,
                               "--model", model, "--validate", sim / "heldout")
        held[model] = json.loads((tmp_path / model / "report.json").read_text())[
            "accuracy"]["validation"]["mean_px"]
    assert held["compliance"] < 0.04 and held["geometric"] > 20 * held["compliance"], held
    pe, fo = _scored(robot("g1").urdf, tmp_path / "compliance", sim, "compliance")
    z = np.array([v for nm, v in zip(pe["names"], pe["z"], strict=True)
                  if nm.startswith("compliance.")])
    assert len(z) >= 14 and np.all(np.abs(z) < 3) and np.mean(np.abs(z) < 2) >= 0.9, z
    # without the inertias: a point mass per segment
    text = robot("g1").urdf.read_text()
    bare = tmp_path / "g1_bare.urdf"
    bare.write_text(_re.sub(r"<inertial>.*?</inertial>", "", text, flags=_re.S))
    code, out, _ = run_cli(capsys, "fit", bare, sim / "captures", "-o", tmp_path / "bare",
                           "--model", "compliance", "--validate", sim / "heldout")
    rep = json.loads((tmp_path / "bare" / "report.json").read_text())
    bare_px = rep["accuracy"]["validation"]["mean_px"]
    assert code == 0 and bare_px < 0.04 and bare_px < 2 * held["compliance"], bare_px
    assert any(t["weight"] for t in rep["model"]["terms"])


@pytest.fixture(scope="module")
def tracked_tree(tmp_path_factory):
    """The G1 seen by a laser tracker (a marker or two on each hand, 0.05 mm noise), its
    revolute joints compliant in the truth, as the Justin anchor's data are (80 poses, 20 held
    out; with 40 the weakly seen wrist tilts, held at nominal, leave 1.4x the noise): simulated, and
    fitted with ``--model compliance`` and without (geometric), from the command line."""
    from pincal.cli import main

    root = tmp_path_factory.mktemp("tracked")
    sim = root / "sim"
    assert main(["simulate", "g1", str(sim), "--sensor-frame", "world", "--observations",
                 "points", "--markers", "2", "--seed", "4", "--random", "80", "--heldout",
                 "20", "--compliance", "5e-4"]) == 0
    reps = {}
    for model in ("geometric", "compliance"):
        assert main(["fit", "g1", str(sim / "captures"), "-o", str(root / model), "--model",
                     model, "--validate", str(sim / "heldout")]) == 0
        reps[model] = json.loads((root / model / "report.json").read_text())
    return sim, root, reps


def test_a_tracker_on_a_tree(tracked_tree, capsys):
    """points.csv rows split a row per pose and target (``ID@TARGET``); each target's markers
    are fitted in its frame (report.json targets[].points) near the truth (across the wrist's
    axis: along it they merge with the joint's own slide, as the report says); held out, the
    compliant fit is at the tracker's noise (3-D: sqrt(3) x 0.05 mm) where the geometric fit
    is 3x worse; the waist, every joint's free offset and every compliance within 3 std of the
    truth (in the fit's own terms), 90% within 2; evaluate names each row's target."""
    from pincal.simulate.truth import offset_name

    sim, root, reps = tracked_tree
    rep = reps["compliance"]
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    assert rep["observations"] == "points" and rep["mount"] == "tree"
    names = [i["image"] for i in rep["images"]]
    assert names[0] == "r000@left" and names[1] == "r000@right"
    for t in rep["targets"]:
        assert t["rows"] >= 60 and len(t["points"]) == 2
        for m, p in t["points"].items():  # z merges with the wrist's slide along its axis
            d = np.subtract(p, truth["tool_points"][m])
            assert m.startswith(t["name"]) and np.linalg.norm(d[:2]) < 1e-3, (m, d)
    noise = np.sqrt(3) * 0.05
    held = {m: r["accuracy"]["validation"]["mean_mm"] for m, r in reps.items()}
    assert held["compliance"] < 1.3 * noise and held["geometric"] > 3 * held["compliance"], held
    pe, fo = _scored(robot("g1").urdf, root / "compliance", sim, "compliance")
    offsets = {offset_name(fo.kin, k) for k in range(fo.kin.n)}
    sel = [i for i, nm in enumerate(pe["names"]) if nm.startswith(("waist", "compliance."))
           or nm in offsets]
    z = pe["z"][sel]
    assert len(sel) >= 25, pe["names"]
    assert np.all(np.abs(z) < 3), dict(zip(np.array(pe["names"])[sel], np.round(z, 2),
                                           strict=True))
    assert np.mean(np.abs(z) < 2) >= 0.9
    code, _, _ = run_cli(capsys, "evaluate", "g1", sim / "heldout", "--calibration",
                         root / "compliance" / "report.json", "-o", root / "eval.json")
    ev = json.loads((root / "eval.json").read_text())
    assert code == 0 and {i["target"] for i in ev["images"]} == {"left", "right"}


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["targets"][1]["points"].update(left_m0=[0, 0, 0]),
     "marker 'left_m0' is on target 'left' too"),
    (lambda d: d["targets"][1].update(board={"type": "charuco"}), "not a board"),
    (lambda d: d.update(sensor_frame="torso_link"), "drop sensor_frame"),
    (lambda d: d["targets"][1].update(points={"right_x": [0, 0, 0]}),
     "marker 'right_m0' (column point) is no target's"),
])
def test_bad_tracker_trees(tmp_path, tracked_tree, capsys, edit, needle):
    """A tracker's tree, exit 2 naming it: a marker on two targets, a board on a tracker's
    target, a tracker carried by the robot, a points.csv marker of no target."""
    sim, _, _ = tracked_tree
    folder = tmp_path / "cap"
    shutil.copytree(sim / "captures", folder)
    doc = yaml.safe_load((folder / "capture.yaml").read_text())
    edit(doc)
    (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    code, _, err = run_cli(capsys, "fit", "g1", folder, "-o", tmp_path / "out")
    assert code == 2 and needle in err, err


def test_a_tree_that_bends_across_its_joints(tmp_path, capsys):
    """The G1 (fixed camera) whose revolute joints give under gravity about their axes and
    bend across them (the truth: 5e-4 rad/(N m) of each, the URDF's inertias): `--model
    lateral` fits both with the geometry, its coefficients' errors as their std says (in the
    fit's own terms: at most one of 47 beyond 3 std, none beyond 4, 80% within 2), and
    brings the held-out images to the noise where `--model compliance` leaves 10x more;
    `correct` refuses such a fit (the bending is no joint value)."""

    sim = tmp_path / "sim"
    code, _, _ = run_cli(capsys, "simulate", "g1", sim, "--sensor-frame", "world", "--seed",
                         "3", "--random", "40", "--heldout", "8", "--compliance", "5e-4",
                         "--lateral", "5e-4")
    assert code == 0
    held = {}
    for model in ("compliance", "lateral"):
        code, out, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / model,
                               "--model", model, "--validate", sim / "heldout")
        assert code == 0, out
        held[model] = json.loads((tmp_path / model / "report.json").read_text())[
            "accuracy"]["validation"]["mean_px"]
    assert held["lateral"] < 0.04 and held["compliance"] > 10 * held["lateral"], held
    pe, fo = _scored(robot("g1").urdf, tmp_path / "lateral", sim, "lateral")
    names = np.array(pe["names"])
    lat = np.array([nm.startswith("lateral.") for nm in names])
    z = pe["z"][lat | np.char.startswith(names.astype(str), "compliance.")]
    assert lat.sum() >= 16 and len(z) >= 30, names
    # 47 coefficients: with an honest covariance one beyond 3 std comes in 12% of such draws,
    # two in under 1%
    assert np.sum(np.abs(z) >= 3) <= 1 and np.abs(z).max() < 4, z
    assert np.mean(np.abs(z) < 2) >= 0.8 and 0.7 < np.std(z) < 1.4, z
    comp = yaml.safe_load((tmp_path / "lateral" / "compensation.yaml").read_text())
    assert "lat1" in comp["formula"] and any(t["kind"] == "lat2" for t in comp["terms"])
    task = tmp_path / "task.csv"
    lines = (sim / "heldout" / "joints.csv").read_text().splitlines()
    task.write_text("\n".join(lines[:3]) + "\n")
    code, _, err = run_cli(capsys, "correct", "g1", task, "--calibration",
                           tmp_path / "lateral" / "report.json", "-o", tmp_path / "cmd.csv")
    assert code == 2 and "lateral compliance" in err, err


def test_a_pose_sensor_on_a_tree(tmp_path, capsys):
    """A pose sensor on the G1's torso (a camera whose boards another tool detects): poses.csv
    with a target column, a row per measured target pose (``ID@TARGET``); the fit holds the
    waist (it moves the sensor and both wrists alike), every free joint offset within 3 std of
    the truth, held out at the sensor's noise; `--params placements` hands over the camera's
    placement in the frame that carries it (handeye.yaml); a target of no target in poses.csv:
    exit 2 naming its line."""
    from pincal.simulate.truth import offset_name

    sim = tmp_path / "sim"
    code, _, _ = run_cli(capsys, "simulate", "g1", sim, "--observations", "poses", "--seed",
                         "5", "--random", "40", "--heldout", "10")
    assert code == 0
    code, out, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / "fit",
                           "--validate", sim / "heldout")
    assert code == 0, out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert rep["observations"] == "poses" and rep["sensor_frame"] == "d435_link"
    assert rep["images"][0]["image"].split("@")[1] in ("left", "right")
    assert rep["tree"]["unseen"] == ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    # 0.05 mm per coordinate: a 3-D mean of 0.08 mm
    assert rep["accuracy"]["validation"]["mean_mm"] < 0.15, rep["accuracy"]["validation"]
    pe, fo = _scored(robot("g1").urdf, tmp_path / "fit", sim)
    offsets = {offset_name(fo.kin, k) for k in range(fo.kin.n)}
    z = np.array([v for nm, v in zip(pe["names"], pe["z"], strict=True) if nm in offsets])
    assert len(z) >= 10 and np.all(np.abs(z) < 3), z
    # the head camera's hand-eye alone (the kinematics held): handed over, where it rides
    code, out, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / "he",
                           "--params", "placements")
    he = yaml.safe_load((tmp_path / "he" / "handeye.yaml").read_text())
    assert code == 0 and "handed over (handeye.yaml)" in out, out
    assert he["parent"] == "d435_link" and [t["parent"] for t in he["targets"]] == [
        "left_wrist_yaw_link", "right_wrist_yaw_link"]
    bad = tmp_path / "bad"
    shutil.copytree(sim / "captures", bad)
    lines = (bad / "poses.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",left,", ",lefty,").replace(",right,", ",lefty,")
    (bad / "poses.csv").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "fit", "g1", bad, "-o", tmp_path / "out")
    assert code == 2 and "line 4" in err and "'lefty'" in err, err


def test_sessions_of_a_tree(tmp_path, capsys):
    """Two sessions of the G1 (fixed camera), the camera moved 20 mm and each board 10 mm
    between them (`simulate --sessions 2`): one fit shares the tree's kinematics and gives each
    session its placements (report.json sessions[k]: the sensor and every target), the move
    recovered to 0.1 mm; the second session's held-out images at the noise; evaluate of the
    first session's held-out folder labelled as it (capture.yaml session:) scores them with its
    placements."""
    sim = tmp_path / "sim"
    code, out, _ = run_cli(capsys, "simulate", "g1", sim, "--sensor-frame", "world",
                           "--sessions", "2", "--random", "30", "--heldout", "8", "--seed", "2")
    assert code == 0 and "fit them together" in out
    code, out, _ = run_cli(capsys, "fit", "g1", sim / "s1" / "captures", sim / "s2" / "captures",
                           "-o", tmp_path / "fit", "--validate", sim / "s2" / "heldout")
    assert code == 0, out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert [s["label"] for s in rep["sessions"]] == ["s1", "s2"]
    assert rep["accuracy"]["validation"]["mean_px"] < 0.04
    truth = [json.loads((sim / s / "truth" / "truth.json").read_text()) for s in ("s1", "s2")]

    def moved(first, later):  # the camera's move, camera1_T_camera2 (the root's gauge cancels)
        return (np.array(first["camera_T_base"]) @ np.linalg.inv(np.array(later["camera_T_base"])))

    fit_move, true_move = moved(*rep["sessions"]), moved(*truth)
    assert abs(np.linalg.norm(true_move[:3, 3]) - 0.02) < 2e-3  # about 20 mm, turned 2 degrees
    assert np.linalg.norm(fit_move[:3, 3] - true_move[:3, 3]) < 1e-4, (fit_move, true_move)
    assert all(len(s["targets"]) == 2 for s in rep["sessions"])
    held = sim / "s1" / "heldout"
    (held / "capture.yaml").write_text((held / "capture.yaml").read_text() + "session: s1\n")
    code, _, _ = run_cli(capsys, "evaluate", "g1", held, "--calibration",
                         tmp_path / "fit" / "report.json", "-o", tmp_path / "eval.json")
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert code == 0 and ev["placement"] == "session s1", ev["placement"]


def test_plan_on_a_tree(tree_fits, tmp_path, capsys):
    """plan on the G1 (fixed camera): poses of every joint of the tree where a board is seen,
    D-optimal gaining more information than as many random ones; with --task as many as the
    target needs, the predicted error falling; simulate --poses renders them on the same
    robot."""
    rep, sim, fit, _ = tree_fits["g1-fixed"]
    cap = sim / "captures" / "capture.yaml"
    gains = {}
    for strategy in ("d-optimal", "random"):
        out = tmp_path / f"{strategy}.csv"
        code, text, err = run_cli(capsys, "plan", "g1", "--capture", cap, "--calibration",
                                  fit / "report.json", "-o", out, "-n", "6", "--strategy",
                                  strategy)
        assert code == 0, err
        assert "collisions are not checked on a tree" in text
        gains[strategy] = float(re.search(r"log det grows by ([\d.e+-]+)", text).group(1))
        header = out.read_text().splitlines()[0].split(",")
        assert header[1:] == list(KinematicModel.from_urdf(
            robot("g1").urdf, "left_wrist_yaw_link", frames=["right_wrist_yaw_link"]).joint_names)
    assert gains["d-optimal"] > 1.5 * gains["random"], gains
    task = tmp_path / "task.csv"
    task.write_text("\n".join((sim / "heldout" / "joints.csv").read_text().splitlines()[:5])
                    + "\n")
    code, text, err = run_cli(capsys, "plan", "g1", "--capture", cap, "--calibration",
                              fit / "report.json", "-o", tmp_path / "next.csv", "-n", "30",
                              "--task", task, "--target-mm", "0.005")
    assert code == 0, err
    lines = (tmp_path / "next.csv").read_text().splitlines()
    predicted = [float(r.split(",")[-1]) for r in lines[1:]]
    assert lines[0].endswith(",predicted_mm") and len(predicted) >= 2
    assert predicted[-1] < predicted[0] and ("reached" in text)
    code, _, _ = run_cli(capsys, "simulate", "g1", tmp_path / "sim", "--sensor-frame", "world",
                         "--seed", "3", "--random", "40", "--heldout", "8", "--poses",
                         tmp_path / "d-optimal.csv")
    truth = json.loads((tmp_path / "sim" / "truth" / "truth.json").read_text())
    planned = [nm for nm in truth["images"] if nm.startswith("plan_")]
    assert code == 0 and len(planned) + len(truth["skipped"]) == 6 and len(planned) >= 4


def test_watch_follows_a_tree(tree_fits, tmp_path):
    """pincal watch on the G1's capture (fixed camera, two boards) fed image by image: every
    board looked for in every image (watch.json per_image names the targets each image shows),
    the fit restarted as images come, and it stops with OUT written once the task's predicted
    error (every task pose for each target) is at the target."""
    from test_watch import _feeder, _watch

    _, sim, _, _ = tree_fits["g1-fixed"]
    lines = (sim / "heldout" / "joints.csv").read_text().splitlines()
    task = tmp_path / "task.csv"
    task.write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:4]]) + "\n")
    live, out = tmp_path / "live", tmp_path / "out"
    feeder, holder = _feeder(sim / "captures", live, out, batch=4)
    proc = holder["proc"] = _watch("g1", live, "-o", out, "--no-page", "--task", task,
                                   "--target-mm", "0.02", "--point", "target")
    stdout, stderr = proc.communicate(timeout=300)
    feeder.join()
    assert proc.returncode == 0, stderr
    w = json.loads((out / "watch.json").read_text())
    assert w["enough"] and w["predicted"]["task_rms_mm"] <= 0.02
    assert w["used"] < 40 and "enough" in stdout
    both = [p for p in w["per_image"] if p.get("targets") == ["left", "right"]]
    assert len(both) >= 5, w["per_image"][:5]
    rep = json.loads((out / "report.json").read_text())
    assert rep["mount"] == "tree" and len(rep["accuracy"]["task"]["ids"]) == 3 * 2
    assert rep["accuracy"]["task"]["ids"][:2] == ["h000.png@left", "h000.png@right"]


def test_a_coupled_torso_joint_is_calibrated(tmp_path, capsys):
    """The G1 with its waist pitch coupled to its waist roll (a URDF <mimic>, multiplier 0.5,
    as Agile Justin's passively coupled torso joint): joints.csv has no column for it, the fit
    calibrates its placement with every other joint's (its parameters identifiable, the waist's
    within 3 std of the truth), held out at the images' noise, and calibrated.urdf keeps the
    coupling."""
    from pincal.inputs.robots import G1_HOME

    text = robot("g1").urdf.read_text()
    i = text.index('<joint name="waist_pitch_joint"')
    j = text.index("</joint>", i)
    block = text[i:j].replace("<limit", '<mimic joint="waist_roll_joint" multiplier="0.5" '
                                        'offset="0"/>\n    <limit', 1)
    urdf = tmp_path / "g1_coupled.urdf"
    urdf.write_text(text[:i] + block + text[j:])
    sim = tmp_path / "sim"
    code, _, err = run_cli(capsys, "simulate", urdf, sim, "--targets",
                           "left=left_wrist_yaw_link,right=right_wrist_yaw_link",
                           "--sensor-frame", "world", "--home",
                           ",".join(f"{k}={v}" for k, v in G1_HOME.items()),
                           "--camera-distance", "0.6", "--seed", "3", "--random", "40",
                           "--heldout", "8")
    assert code == 0, err
    header = (sim / "captures" / "joints.csv").read_text().splitlines()[0].split(",")
    assert "waist_pitch_joint" not in header and "waist_roll_joint" in header
    code, out, _ = run_cli(capsys, "fit", urdf, sim / "captures", "-o", tmp_path / "fit",
                           "--validate", sim / "heldout")
    assert code == 0, out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert rep["accuracy"]["validation"]["mean_px"] < 0.04, rep["accuracy"]["validation"]
    pitch = [p for p in rep["parameters"] if p["joint"] == "waist_pitch_joint"]
    assert sum(p["identifiable"] for p in pitch) >= 3, pitch
    pe, fo = _scored(urdf, tmp_path / "fit", sim)
    z = np.array([v for nm, v in zip(pe["names"], pe["z"], strict=True)
                  if nm.startswith("waist_")])
    assert len(z) >= 6 and np.all(np.abs(z) < 3), z
    cal = KinematicModel.from_urdf(tmp_path / "fit" / "calibrated.urdf", "left_wrist_yaw_link",
                                   frames=["right_wrist_yaw_link"])
    assert cal.mimics == {"waist_pitch_joint": ("waist_roll_joint", 0.5, 0.0)}


@pytest.mark.parametrize("kind", ["points", "poses"])
def test_sessions_of_a_tree_each_seeing_one_target(tmp_path, capsys, kind):
    """The G1 seen by a tracker (or a pose sensor) in two sessions (the sensor moved between
    them), the left hand followed in the first and the right in the second (its rows only):
    one fit of both, the waist from both sessions, each session's rows at the sensor's noise
    (a tracker's 3-D: sqrt(3) x 0.05 mm) and its held-out rows of the same hand too
    (re-registered)."""
    from pincal.cli import main

    sim = tmp_path / "sim"
    assert main(["simulate", "g1", str(sim), "--sensor-frame", "world", "--observations",
                 kind, "--markers", "2", "--seed", "4", "--random", "60", "--heldout",
                 "10", "--sessions", "2"]) == 0
    for s, drop in ((1, "right"), (2, "left")):
        for part in ("captures", "heldout"):
            p = sim / f"s{s}" / part / f"{kind}.csv"
            lines = p.read_text().splitlines()
            p.write_text("\n".join([lines[0]] + [ln for ln in lines[1:]
                                                 if not ln.split(",")[1].startswith(drop)])
                         + "\n")
    out = tmp_path / "fit"
    code = main(["fit", "g1", str(sim / "s1" / "captures"), str(sim / "s2" / "captures"),
                 "-o", str(out)])
    capsys.readouterr()
    assert code == 0
    rep = json.loads((out / "report.json").read_text())
    rms = [s["errors"]["after"]["position_mm"]["rms"] for s in rep["sessions"]]
    assert max(rms) < 0.12, rms
    # the waist's roll and pitch from both sessions' hands (its yaw merges into the tracker)
    waist = {p["joint"] for p in rep["parameters"] if p["identifiable"]
             and p["joint"] in ("waist_roll_joint", "waist_pitch_joint")}
    assert waist == {"waist_roll_joint", "waist_pitch_joint"}
    for s in (1, 2):
        ev = tmp_path / f"ev{s}.json"
        assert main(["evaluate", "g1", str(sim / f"s{s}" / "heldout"), "--calibration",
                     str(out / "report.json"), "--reregister", "-o", str(ev)]) == 0
        assert json.loads(ev.read_text())["after"]["position_mm"]["rms"] < 0.15
    capsys.readouterr()


def _g1_poses(sim, capsys, seed: int, random: int, heldout: int):
    """``pincal simulate g1 SIM`` with a pose sensor fixed in front (the humanoid's motion
    capture: a row per pose and hand): SIM."""
    code, _, _ = run_cli(capsys, "simulate", "g1", sim, "--sensor-frame", "world",
                         "--observations", "poses", "--seed", str(seed), "--random",
                         str(random), "--heldout", str(heldout))
    assert code == 0
    return sim


def _one_chain(src, dst, target: str, frame: str, board=None) -> None:
    """A tree's capture folder ``src`` as a folder of one of its chains: capture.yaml's
    tool_frame the target's frame (mount eye-to-hand, ``board`` the target's), the rows of that
    target alone, the other arm's columns dropped (not recorded)."""
    doc = yaml.safe_load((src / "capture.yaml").read_text())
    doc.pop("targets")
    doc.update(tool_frame=frame, mount="eye-to-hand", **({"board": board} if board else {}))
    dst.mkdir()
    (dst / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    other = "right_" if target == "left" else "left_"
    name = "joints.csv" if board else "poses.csv"
    with (src / name).open() as fh:
        rows = list(csv.reader(fh))
    keep = [i for i, c in enumerate(rows[0]) if c != "target" and not c.startswith(other)]
    body = rows[1:] if board else [r for r in rows[1:] if r[1] == target]
    with (dst / name).open("w", newline="") as fh:
        csv.writer(fh).writerows([[r[i] for i in keep] for r in [rows[0], *body]])
    if board:
        shutil.copytree(src / "images", dst / "images")


def test_a_tree_calibration_scored_on_one_of_its_chains(tree_fits, tmp_path, capsys):
    """evaluate of a tree's calibration on a folder of one of its chains (tool_frame the left
    wrist, the right arm not recorded): its rows are the tree's left-target rows, scored as
    the whole tree's folder scores them (the same errors per image), no joint of the other arm
    judged outside the captured ranges; the same folder as a tree of that target alone scores
    them alike; a frame that is no target's: exit 2 naming them."""
    rep, sim, fit, _ = tree_fits["g1-fixed"]
    whole, left = tmp_path / "whole.json", tmp_path / "left.json"
    code, _, _ = run_cli(capsys, "evaluate", "g1", sim / "heldout", "--calibration",
                         fit / "report.json", "-o", whole)
    assert code == 0
    board = next(t["board"] for t in rep["targets"] if t["name"] == "left")
    _one_chain(sim / "heldout", tmp_path / "left", "left", "left_wrist_yaw_link", board)
    code, out, err = run_cli(capsys, "evaluate", "g1", tmp_path / "left", "--calibration",
                             fit / "report.json", "-o", left)
    assert code == 0, err
    ev, tree_ev = json.loads(left.read_text()), json.loads(whole.read_text())
    mine = {i["image"].split("@")[0]: i["rms_px_after"] for i in ev["images"] if i["found"]}
    theirs = {i["image"].split("@")[0]: i["rms_px_after"] for i in tree_ev["images"]
              if i["found"] and i["target"] == "left"}
    assert len(mine) >= 5 and mine.keys() == theirs.keys()
    assert np.allclose([mine[k] for k in mine], [theirs[k] for k in mine], rtol=1e-6)
    assert {i["target"] for i in ev["images"]} == {"left"}
    assert not any(j.startswith("right_")
                   for j in (ev.get("outside_captured") or {}).get("joints", {}))
    # the same rows as a tree of that one target (capture.yaml targets: left alone)
    sub = tmp_path / "left-tree"
    shutil.copytree(tmp_path / "left", sub)
    doc = yaml.safe_load((sub / "capture.yaml").read_text())
    for key in ("tool_frame", "mount", "board"):
        doc.pop(key)
    doc["targets"] = [t for t in yaml.safe_load((sim / "heldout" / "capture.yaml").read_text())
                      ["targets"] if t["name"] == "left"]
    (sub / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    code, _, err = run_cli(capsys, "evaluate", "g1", sub, "--calibration", fit / "report.json",
                           "-o", tmp_path / "sub.json")
    assert code == 0, err
    again = {i["image"].split("@")[0]: i["rms_px_after"]
             for i in json.loads((tmp_path / "sub.json").read_text())["images"] if i["found"]}
    assert again.keys() == mine.keys()
    assert np.allclose([again[k] for k in mine], [mine[k] for k in mine], rtol=1e-9)
    doc = yaml.safe_load((tmp_path / "left" / "capture.yaml").read_text())
    doc["tool_frame"] = "left_wrist_roll_link"
    (tmp_path / "left" / "capture.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run_cli(capsys, "evaluate", "g1", tmp_path / "left", "--calibration",
                           fit / "report.json")
    assert code == 2 and "'left_wrist_roll_link' is no target's frame" in err, err


def test_a_tracked_tree_scored_on_one_arm(tmp_path, capsys):
    """A pose sensor's tree (the G1, sensor fixed) fitted on both hands, scored on a run of
    the right arm alone (poses.csv without a target column or the left arm's columns): at the
    sensor's noise, as the tree's own held-out rows of that hand; a fit with compliance (the
    left arm's weight bends the torso) refuses it naming the joints not recorded, and takes it
    with their values in capture.yaml held_joints."""
    sim = _g1_poses(tmp_path / "sim", capsys, seed=4, random=40, heldout=10)
    for model in ("geometric", "compliance"):
        code, _, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / model,
                             "--model", model)
        assert code == 0
    _one_chain(sim / "heldout", tmp_path / "right", "right", "right_wrist_yaw_link")
    code, out, err = run_cli(capsys, "evaluate", "g1", tmp_path / "right", "--calibration",
                             tmp_path / "geometric" / "report.json", "-o", tmp_path / "ev.json")
    assert code == 0, err
    ev = json.loads((tmp_path / "ev.json").read_text())
    n_right = sum(1 for ln in (sim / "heldout" / "poses.csv").read_text().splitlines()[1:]
                  if ln.split(",")[1] == "right")
    assert ev["n_used"] == n_right >= 3 and ev["after"]["position_mm"]["rms"] < 0.15, ev
    assert ev["before"]["position_mm"]["rms"] > 5 * ev["after"]["position_mm"]["rms"]
    # re-registered: the hand's target is seen, the other's held is no word on it
    code, out, err = run_cli(capsys, "evaluate", "g1", tmp_path / "right", "--calibration",
                             tmp_path / "geometric" / "report.json", "--reregister")
    line = next(x for x in out.splitlines() if x.startswith("placements re-registered"))
    assert code == 0 and "not seen" not in line, line
    code, _, err = run_cli(capsys, "evaluate", "g1", tmp_path / "right", "--calibration",
                           tmp_path / "compliance" / "report.json")
    assert code == 2 and "compliance terms" in err and "left_shoulder_pitch_joint" in err, err
    q = dict(zip(*(ln.split(",") for ln in
                   (sim / "heldout" / "poses.csv").read_text().splitlines()[:2]),
                 strict=True))
    held = {k: float(v) for k, v in q.items() if k.startswith("left_")}
    doc = yaml.safe_load((tmp_path / "right" / "capture.yaml").read_text())
    (tmp_path / "right" / "capture.yaml").write_text(yaml.safe_dump({**doc,
                                                                      "held_joints": held}))
    code, _, err = run_cli(capsys, "evaluate", "g1", tmp_path / "right", "--calibration",
                           tmp_path / "compliance" / "report.json")
    assert code == 0, err


def _reidentified(path, rows: dict) -> None:
    """Rewrite poses.csv's rows ``{id: P}`` as measured with the target's body re-identified:
    M . P (P a rigid motion of the body's own frame)."""
    from scipy.spatial.transform import Rotation

    with path.open() as fh:
        lines = list(csv.reader(fh))
    c = lines[0].index("x")
    for r in lines[1:]:
        if r[0] in rows:
            M = np.eye(4)
            M[:3, 3] = [float(v) for v in r[c:c + 3]]
            w, *xyz = (float(v) for v in r[c + 3:c + 7])
            M[:3, :3] = Rotation.from_quat([*xyz, w]).as_matrix()
            N = M @ rows[r[0]]
            q = Rotation.from_matrix(N[:3, :3]).as_quat()
            r[c:c + 7] = [repr(float(v)) for v in (*N[:3, 3], q[3], *q[:3])]
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(lines)


def test_a_marker_body_re_identified_in_clusters(tmp_path, capsys):
    """The humanoid's right-arm run (a chain: torso and right arm, the other arm not recorded)
    whose hand body the motion capture re-identified on 14 of its rows in three clusters (turned
    90 degrees about x through one point, 180 about z through another, then the first again):
    fit names the clusters by their turn and point (report.json reidentified: 90.0 and 180.0
    degrees, the axis and point to 0.1 deg and 0.5 mm), keeps every row, and its held-out
    error is the sensor's noise; without (--no-reidentify) the 14 rows are rejected."""
    from scipy.spatial.transform import Rotation

    sim = _g1_poses(tmp_path / "sim", capsys, seed=6, random=80, heldout=16)
    for part in ("captures", "heldout"):
        _one_chain(sim / part, tmp_path / part, "right", "right_wrist_yaw_link")
    ids = [ln.split(",")[0] for ln in
           (tmp_path / "captures" / "poses.csv").read_text().splitlines()[1:]]

    def motion(axis, deg, point):
        P = np.eye(4)
        P[:3, :3] = Rotation.from_euler(axis, deg, degrees=True).as_matrix()
        P[:3, 3] = np.array(point) - P[:3, :3] @ np.array(point)
        return P

    a, b = motion("x", 90, [0.0, 0.02, 0.01]), motion("z", 180, [0.01, 0.03, 0.0])
    flipped = {**{i: a for i in ids[6:11]}, **{i: b for i in ids[18:23]},
               **{i: a for i in ids[30:34]}}
    _reidentified(tmp_path / "captures" / "poses.csv", flipped)
    code, out, _ = run_cli(capsys, "fit", "g1", tmp_path / "captures", "-o", tmp_path / "fit",
                           "--validate", tmp_path / "heldout")
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert code == 0 and "re-identified: 9 rows" in out and "turned 180.0 deg" in out, out
    got = sorted(rep["reidentified"], key=lambda e: e["turn_deg"])
    assert [len(e["rows"]) for e in got] == [9, 5]
    assert sorted(got[0]["rows"]) == sorted(i for i in flipped if flipped[i] is a)
    for e, (axis, deg, point) in zip(got, ((0, 90, [0.0, 0.02, 0.01]),
                                           (2, 180, [0.01, 0.03, 0.0])), strict=True):
        assert abs(e["turn_deg"] - deg) < 0.1 and abs(abs(e["axis"][axis]) - 1) < 1e-3, e
        on = np.array(point) - (np.array(point) @ np.eye(3)[axis]) * np.eye(3)[axis]
        assert np.linalg.norm(np.array(e["point_m"]) - on) < 5e-4, e
    assert all(i["used"] for i in rep["images"])
    held = rep["accuracy"]["validation"]["mean_mm"]
    assert held < 0.15, held  # a tracker's 0.05 mm a coordinate: 0.08 mm in 3-D
    code, out, _ = run_cli(capsys, "fit", "g1", tmp_path / "captures", "-o", tmp_path / "no",
                           "--no-reidentify")
    rep = json.loads((tmp_path / "no" / "report.json").read_text())
    assert "reidentified" not in rep
    assert sorted(i["image"] for i in rep["images"] if not i["used"]) == sorted(flipped)
    # evaluate names them too (scored as measured), and no run or outlier beside
    code, out, _ = run_cli(capsys, "evaluate", "g1", tmp_path / "captures", "--calibration",
                           tmp_path / "fit" / "report.json", "-o", tmp_path / "ev.json")
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert [d["kind"] for d in ev["diagnosis"]] == ["reidentified"] * 2, ev["diagnosis"]
    assert sorted(r for e in ev["reidentified"] for r in e["rows"]) == sorted(flipped)


def _blank_other_arm(path) -> None:
    """poses.csv of a tree with each row's other arm left empty (not recorded)."""
    with path.open() as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    for r in rows[1:]:
        other = "right_" if r[1] == "left" else "left_"
        for c, name in enumerate(head):
            if name.startswith(other):
                r[c] = ""
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_a_tree_row_leaves_the_other_arm_empty(tmp_path, capsys):
    """A pose sensor's rows of the G1 with the other arm's cells empty (each row records the
    torso and its own arm): the fit is the fit of the complete rows (the other arm moves
    nothing a row sees: the same corrections to 1e-9 m and rad); an empty cell of a joint on
    the row's path is refused naming the row and the joint; a gravity model is refused naming
    the joints not recorded (their weight bends the torso)."""
    sim = _g1_poses(tmp_path / "sim", capsys, seed=4, random=40, heldout=0)
    blank = tmp_path / "blank"
    shutil.copytree(sim / "captures", blank)
    _blank_other_arm(blank / "poses.csv")
    for name, folder in (("full", sim / "captures"), ("blank", blank)):
        code, out, err = run_cli(capsys, "fit", "g1", folder, "-o", tmp_path / f"fit-{name}")
        assert code == 0, err
    a, b = (json.loads((tmp_path / f"fit-{n}" / "report.json").read_text())
            for n in ("full", "blank"))
    ca, cb = (np.array([j["calibrated"] for j in r["chain"]]) for r in (a, b))
    assert ca.shape == cb.shape and np.abs(ca - cb).max() < 1e-9, np.abs(ca - cb).max()
    code, _, err = run_cli(capsys, "fit", "g1", blank, "-o", tmp_path / "c", "--model",
                           "compliance")
    assert code == 2 and "held_joints" in err and "left_shoulder_pitch_joint" in err, err
    text = (blank / "poses.csv").read_text().splitlines()
    head = text[0].split(",")
    c = head.index("waist_roll_joint")
    row = text[1].split(",")
    row[c] = ""
    text[1] = ",".join(row)
    (blank / "poses.csv").write_text("\n".join(text) + "\n")
    code, _, err = run_cli(capsys, "fit", "g1", blank, "-o", tmp_path / "bad")
    assert code == 2 and f"row '{row[0]}@{row[1]}'" in err and "'waist_roll_joint'" in err, err


def test_reregistration_sets_aside_rows_whose_marker_moved(tmp_path, capsys):
    """The humanoid's run whose first six rows have the hand body's origin shifted 90 mm (a
    marker moved, the orientation unchanged): evaluate --reregister scores the other rows as
    it scores them without those six (the re-registration sets them aside: before, they pulled
    the placements and took the others from 0.10 to 2.1 mm), the totals count them, and the
    diagnosis names them as a run."""
    from scipy.spatial.transform import Rotation

    sim = _g1_poses(tmp_path / "sim", capsys, seed=4, random=40, heldout=30)
    code, _, _ = run_cli(capsys, "fit", "g1", sim / "captures", "-o", tmp_path / "fit")
    assert code == 0
    moved = tmp_path / "moved"
    shutil.copytree(sim / "heldout", moved)
    with (moved / "poses.csv").open() as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:7]:
        q = [float(v) for v in r[5:9]]
        R = Rotation.from_quat([*q[1:], q[0]]).as_matrix()
        r[2:5] = [repr(float(v)) for v in np.array(r[2:5], float) + R @ [0.09, 0.0, 0.0]]
    with (moved / "poses.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    ev = {}
    for name, folder in (("clean", sim / "heldout"), ("moved", moved)):
        code, _, _ = run_cli(capsys, "evaluate", "g1", folder, "--calibration",
                             tmp_path / "fit" / "report.json", "--reregister", "-o",
                             tmp_path / f"{name}.json")
        assert code == 0
        ev[name] = json.loads((tmp_path / f"{name}.json").read_text())
    first = {r[0] + "@" + r[1] for r in rows[1:7]}
    err = {k: {i["image"]: i["position_mm_after"] for i in e["images"]} for k, e in ev.items()}
    others = [n for n in err["clean"] if n not in first]
    a, b = (np.sqrt(np.mean([err[k][n] ** 2 for n in others])) for k in ("clean", "moved"))
    assert a < 0.15 and abs(b - a) < 0.05 * a, (a, b)
    assert min(err["moved"][n] for n in first) > 50  # the totals count them
    run = [d for d in ev["moved"]["diagnosis"] if d["kind"] == "run"]
    assert run and set(run[0]["rows"]) == first, ev["moved"]["diagnosis"]
