"""Robots that are not six-axis arms (pincal/data/, robots/make_family.py): a SCARA (RRPR, all
axes vertical), a gantry (PPPR), a 5-axis arm and a 3-axis positioner, in both mounts, on the
path a user takes: `pincal simulate` renders the images, `pincal fit --validate` calibrates
from the sweeps and random poses, and the fit is scored against the simulator's truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pincal.inputs.robots import FAMILY, robot
from pincal.model.chain import KinematicModel

MOUNTS = ("eye-to-hand", "eye-in-hand")


@pytest.fixture(scope="module")
def family_fits(tmp_path_factory):
    """{(robot, mount): (report, sim folder, exit code)}: each rig simulated (6 images a sweep,
    12 random poses, 6 held out; seed 3) and fitted."""
    from pincal.cli import main
    from pincal.simulate.rig import SimulationOptions, simulate

    out = {}
    root = tmp_path_factory.mktemp("family")
    for name in FAMILY:
        spec = robot(name)
        for mount in MOUNTS:
            sim = root / f"{name}-{mount}"
            simulate(spec.urdf, sim, SimulationOptions(
                seed=3, tool_frame=spec.tool_frame, mount=mount, sweep_count=6, n_random=12,
                n_heldout=6, n_intrinsics=8))
            code = main(["fit", name, str(sim / "captures"), "--validate", str(sim / "heldout"),
                         "-o", str(root / f"fit-{name}-{mount}")])
            rep = json.loads((root / f"fit-{name}-{mount}" / "report.json").read_text())
            out[(name, mount)] = (rep, sim, code, root / f"fit-{name}-{mount}")
    return out


def _tool_error_mm(fit_dir, sim, spec) -> float:
    """Mean robot-frame error [mm] of the board (eye-to-hand) or camera (eye-in-hand) origin
    over the held-out poses, calibrated.urdf against the truth, after the rigid alignment of
    the root frame the camera cannot see."""
    from pincal.model.geometry import kabsch

    truth = json.loads((sim / "truth" / "truth.json").read_text())
    Q = np.array(list(truth["heldout"].values()), float)
    cal = KinematicModel.from_urdf(fit_dir / "calibrated.urdf", spec.tool_frame)
    act = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", spec.tool_frame)
    rep = json.loads((fit_dir / "report.json").read_text())
    if truth["mount"] == "eye-in-hand":
        T_true = np.array(truth["tool_T_camera"])
        T_fit = np.array(rep["tool_T_camera"])
    else:
        T_true = np.array(truth["tool_T_board"])
        T_fit = np.array(rep["tool_T_board"])
    p_fit = (cal.forward(Q) @ T_fit)[:, :3, 3]
    p_true = (act.forward(Q) @ T_true)[:, :3, 3]
    R = kabsch(p_fit - p_fit.mean(0), p_true - p_true.mean(0))
    aligned = (p_fit - p_fit.mean(0)) @ R.T + p_true.mean(0)
    return float(np.linalg.norm(aligned - p_true, axis=1).mean() * 1e3)


@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("name", FAMILY)
def test_the_family_is_calibrated_to_the_noise(family_fits, name, mount):
    """Each rig: the fit passes its gates, predicts the held-out images to a few hundredths of
    a pixel (the corners' noise is about 0.007 px; the nominal model with its best placements
    is at 0.2-4 px), and puts the tool within 0.02 mm of the truth; every free parameter has a
    nonzero predicted std, and every fixed one a reason."""
    rep, sim, code, fit_dir = family_fits[(name, mount)]
    assert code == 0, rep["verdict"]
    val = rep["accuracy"]["validation"]
    assert val["mean_px"] < 0.03 and val["classic_mean_px"] > 0.1, val
    assert _tool_error_mm(fit_dir, sim, robot(name)) < 0.02
    free = [p for p in rep["parameters"] if p["identifiable"]]
    assert free and all(p["std"] > 0 for p in free)
    fixed = [p for p in rep["parameters"] if not p["identifiable"]]
    assert all(p["why_fixed"] for p in fixed)
    # the exported URDF reloads with the same joints
    cal = KinematicModel.from_urdf(fit_dir / "calibrated.urdf", "flange")
    assert cal.joint_names == KinematicModel.from_urdf(robot(name).urdf, "flange").joint_names


def test_prismatic_sweeps_are_measured_as_directions(family_fits):
    """The gantry's three prismatic joints: their sweeps measured as directions of travel (no
    circle), within a few milliradians of the truth's, seen from the camera; the start is the
    rough stage's, not a hand-eye solution (which a tool turning about one axis cannot have)."""
    rep, sim, code, _ = family_fits[("gantry4", "eye-to-hand")]
    assert rep["start"]["used"] == "sweeps"
    axes = rep["rough"]["axes"]
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    act = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", "flange")
    _, dirs = act.joint_axes(np.array(truth["home"]))
    C = np.array(truth["camera_T_base"])
    for j, a in enumerate(axes[:3]):
        assert a["kind"] == "prismatic" and "point_std_m" not in a
        ang = np.arccos(np.clip(np.dot(a["direction"], C[:3, :3] @ dirs[j]), -1, 1))
        assert ang < 5e-3, (a["joint"], ang)
    assert axes[3]["kind"] == "revolute"


@pytest.mark.parametrize("name", ["scara4", "gantry4"])
def test_check_on_the_same_rig_holds_what_it_cannot_see(family_fits, tmp_path, name):
    """`pincal check` on held-out images of the same rig: valid, and the camera and board not
    reported moved along the direction these robots cannot see (the common vertical: the
    camera and the board had slid 370 mm together on the gantry, 3.8 mm on the SCARA). The
    gantry's tool only turns about its wrist's axis, so that slide is exactly unseen and named
    as held; the SCARA's calibrated axes are tilted by milliradians, which show it weakly."""
    from pincal.commands.check import check

    rep, sim, code, fit_dir = family_fits[(name, "eye-to-hand")]
    res = check(robot(name).urdf, sim / "heldout", fit_dir / "report.json", tmp_path / "c")
    assert res["verdict"] == "valid"
    for what in ("camera_mm", "board_mm"):
        assert res["moved"][what] < 3 * res["moved_std"][what] + 1e-3, (what, res["moved"])
    if name == "gantry4":
        assert any(k.startswith("tool_T_board") for k in res["held_unseen"]), res["held_unseen"]


def test_plan_proposes_poses_within_the_gantry_travels(family_fits, tmp_path, capsys):
    """`pincal plan` on the gantry (three travels in metres and a wrist): the poses it proposes
    are within every joint's limits."""
    from pincal.cli import main

    rep, sim, code, fit_dir = family_fits[("gantry4", "eye-to-hand")]
    out = tmp_path / "planned.csv"
    assert main(["plan", "gantry4", "--capture", str(sim / "captures" / "capture.yaml"),
                 "--calibration", str(fit_dir / "report.json"), "-n", "4", "-o", str(out),
                 "--candidates", "300"]) == 0
    assert "planned 4 poses" in capsys.readouterr().out
    rows = [line.split(",") for line in out.read_text().splitlines()]
    kin = KinematicModel.from_urdf(robot("gantry4").urdf, "flange")
    assert rows[0] == ["image", *kin.joint_names]
    Q = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    lo, hi = kin.limits()
    assert Q.shape == (4, 4) and np.all(Q >= lo) and np.all(Q <= hi)


def test_the_report_says_what_a_scara_cannot_tell(family_fits):
    """All the SCARA's axes vertical: report.json names the common axis (the root frame's z),
    the joints' slides along it merging into the camera's offset along it, in words; a gantry
    (travels across each other) has no common axis, and its merges are grouped by what stands
    for them."""
    for mount, sensor in (("eye-to-hand", "camera_T_base"), ("eye-in-hand", "camera_T_tool")):
        told = family_fits[("scara4", mount)][0]["identifiability"]["cannot_tell"]
        axis = [e for e in told if e["kind"] == "common_axis"]
        assert len(axis) == 1 and abs(abs(axis[0]["direction"][2]) - 1.0) < 1e-2
        assert sensor in axis[0]["text"] and "along it" in axis[0]["text"]
        assert {"j1.tz", "j2.tz"} <= set(axis[0]["parameters"]) or mount == "eye-in-hand"
    told = family_fits[("gantry4", "eye-to-hand")][0]["identifiability"]["cannot_tell"]
    assert not [e for e in told if e["kind"] == "common_axis"]
    merges = [e for e in told if e["kind"] == "merge"]
    assert merges and all(len(e["parameters"]) >= 2 and e["into"][0] in e["text"]
                          for e in merges)


def test_predict_is_the_fits_own_where_a_placement_started_far_off(family_fits, tmp_path):
    """The SCARA with the camera on its tool (all axes vertical: directions bounded only by
    their tolerance merge into the placements, which start far from where the fit puts them):
    predict's figures, rebuilt from report.json, are the fit's own (tool_mm and target_px to
    0.1%: in the calibrated tangent, a placement component held at zero moves with the free
    ones, and target_px had come out 40x the fit's own on such a rig)."""
    from pincal.commands.predict import predict
    from pincal.identify.accuracy import PointSpec
    from pincal.model.calibration import Calibration
    from pincal.options import FitOptions
    from pincal.outputs.report.accuracy import accuracy_at
    from pincal.pipeline import fit_outcome

    rep, sim, code, fit_dir = family_fits[("scara4", "eye-in-hand")]
    spec = robot("scara4")
    lines = (sim / "heldout" / "joints.csv").read_text().splitlines()
    task = tmp_path / "task.csv"
    task.write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:]]) + "\n")
    fo = fit_outcome(spec.urdf, observations=fit_dir / "observations.json", opts=FitOptions())
    _, Q, acc, _ = predict(spec.urdf, task, Calibration.load(fit_dir / "report.json"), "target")
    own = accuracy_at(fo, Q, PointSpec("target"))
    np.testing.assert_allclose(acc.tool_mm, own.tool_mm, rtol=1e-3)
    np.testing.assert_allclose(acc.target_px, own.target_px, rtol=1e-3)
