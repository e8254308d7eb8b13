"""The start from any poses (identify/start.py, vision/handeye.py): the closed forms recover
known placements, the consensus finds wrong poses, degenerate rotations are named, the rigid
fit of points recovers tracker and markers, and whole fits without sweeps or initial_guess
reach the truth."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pincal.cli import main
from pincal.identify.start import (
    CLOSED_FORM_ROWS,
    closed_forms,
    consensus,
    pose_errors,
    rigid_start,
    rotation_problem,
    spread_rows,
)
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel, exp6, invert
from pincal.observe.record import observe
from pincal.options import FitOptions
from pincal.outputs.report.build import errors_by_row
from pincal.pipeline import run_fit
from pincal.simulate.evaluation import robot_frame_corner_error
from pincal.simulate.rig import SimulationOptions, simulate
from pincal.vision.handeye import METHODS, solve

ROOT = Path(__file__).resolve().parent.parent


def _rig(seed=0, n=30):
    """Placements X, Z and robot motions B (N, 4, 4) of an offset7 arm at random joints."""
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(seed)
    B = kin.forward(kin.random_joint_values(rng, n))
    X = exp6(np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 1.0, 3)])
    Z = exp6(np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 1.0, 3)])
    return kin, X, Z, B, rng


@pytest.mark.parametrize("method", METHODS)
def test_every_closed_form_recovers_both_placements(method):
    _, X, Z, B, _ = _rig()
    for b in (B, np.array([invert(T) for T in B])):  # eye-to-hand and eye-in-hand forms
        A = X @ b @ Z
        Xs, Zs = solve(A, b, method)
        assert np.abs(Xs - X).max() < 1e-6 and np.abs(Zs - Z).max() < 1e-6, method
        assert pose_errors(Xs, Zs, A, b).max() < 1e-6


def test_thousands_of_rows_are_solved_on_a_spread_subset_and_recover_both_placements():
    """A tracker's 3,000 poses: the closed forms see CLOSED_FORM_ROWS of them spread over the
    poses (farthest-point order: the extremes are in it, the order is fixed) and still recover
    X and Z to the noise of the rows (0.1 mm, 0.2 mrad)."""
    _, X, Z, B, rng = _rig(4, 3000)
    A = X @ B @ Z
    A = np.array([a @ exp6(np.r_[rng.normal(0, 1e-4, 3), rng.normal(0, 2e-4, 3)]) for a in A])
    pick = spread_rows(B, CLOSED_FORM_ROWS)
    assert len(pick) == CLOSED_FORM_ROWS and np.array_equal(pick, spread_rows(B, CLOSED_FORM_ROWS))
    assert np.array_equal(spread_rows(B[:20], CLOSED_FORM_ROWS), np.arange(20))
    t = B[:, :3, 3]
    far = int(np.argmax(np.linalg.norm(np.c_[B[:, :3, :3].reshape(-1, 9), t / 0.5]
                                       - np.r_[B[0, :3, :3].ravel(), t[0] / 0.5], axis=1)))
    assert 0 in pick and far in pick
    for method, sol in closed_forms(A, B):
        assert sol is not None, method
        assert np.abs(sol[0][:3, 3] - X[:3, 3]).max() < 2e-3, method
        assert np.median(pose_errors(*sol, A, B)) < 1e-3, method


def test_the_consensus_leaves_out_flipped_boards_and_keeps_the_rest():
    """3 of 30 poses turned by 180 degrees about the board's normal, every other one a few
    millimetres off (nominal kinematics): exactly the three are left out. Without the
    consensus the closed forms on all rows are spoiled (tens of centimetres)."""
    _, X, Z, B, rng = _rig(1)
    A = X @ B @ Z
    A = np.array([a @ exp6(np.r_[rng.normal(0, 2e-3, 3), rng.normal(0, 3e-3, 3)]) for a in A])
    flip = np.eye(4)
    flip[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    flip[:3, 3] = [0.24, 0.15, 0.0]
    bad = [4, 11, 27]
    A[bad] = A[bad] @ flip
    keep = consensus(A, B)
    assert sorted(np.flatnonzero(~keep)) == bad
    spoiled = pose_errors(*solve(A, B, "andreff"), A, B)
    clean = pose_errors(*solve(A[keep], B[keep], "andreff"), A[keep], B[keep])
    assert np.median(spoiled) > 0.02 and np.median(clean) < 0.01, (np.median(spoiled),
                                                                   np.median(clean))


def test_a_repeated_pose_gives_no_closed_form_and_the_consensus_goes_on():
    """The same configurations in several sessions: a sample of one pose repeated has no
    hand-eye solution (None, not an exception), and the consensus over such rows still finds
    the rest."""
    _, X, Z, B, _ = _rig(2, 12)
    A = X @ B @ Z
    for method in METHODS:
        assert solve(A[[3, 3, 3, 3]], B[[3, 3, 3, 3]], method) is None, method
    rows = np.r_[np.arange(12), np.arange(12), np.arange(12)]  # each pose three times
    assert consensus(A[rows], B[rows]).all()


def test_rotations_about_one_axis_are_named():
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    Q = np.zeros((12, kin.n))
    Q[:, 0] = np.linspace(-0.6, 0.6, 12)  # only the first joint turns
    msg = rotation_problem(kin, Q, "eye-to-hand")
    assert msg and "one axis only" in msg, msg
    assert "hardly changes" in rotation_problem(kin, np.zeros((5, kin.n)), "eye-to-hand")
    Q[:, 3] = np.linspace(0.4, -0.4, 12)
    assert rotation_problem(kin, Q, "eye-to-hand") is None


def test_the_rigid_fit_recovers_the_tracker_and_the_markers():
    kin, S, _, _, rng = _rig(2)
    Q = kin.random_joint_values(rng, 25)
    m = np.array([[0.05, 0.0, 0.02], [0.0, 0.06, 0.03], [-0.04, -0.03, 0.05], [0.0, 0.0, 0.1]])
    pose_index = np.repeat(np.arange(25), 4)
    marker_index = np.tile(np.arange(4), 25)
    F = kin.forward(Q)[pose_index]
    local = np.einsum("kij,kj->ki", F[:, :3, :3], m[marker_index]) + F[:, :3, 3]
    points = local @ S[:3, :3].T + S[:3, 3]
    he = rigid_start(kin, Q, pose_index, marker_index, points, 4)
    assert np.abs(he.sensor - S).max() < 1e-6 and np.abs(he.tool_points - m).max() < 1e-6
    assert he.rms < 1e-8 and he.method == "rigid"


# ------------------------------------------------------------------------------ whole fits
@pytest.fixture(scope="module")
def no_sweeps(tmp_path_factory):
    """offset7, 30 random poses and no sweeps: rendered images eye-to-hand, pose readings
    eye-in-hand, tracked points."""
    spec = robot("offset7")
    out = {}
    for name, kw in (("images", {}),
                     ("poses_eih", {"observations": "poses", "mount": "eye-in-hand"}),
                     ("points", {"observations": "points"})):
        d = tmp_path_factory.mktemp(name)
        simulate(spec.urdf, d, SimulationOptions(seed=4, tool_frame=spec.tool_frame,
                                                 sweep_count=0, n_random=30, n_heldout=8,
                                                 **kw))
        out[name] = d
    return out


def _truth(sim):
    t = json.loads((sim / "truth" / "truth.json").read_text())
    return t, KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])


def test_images_without_sweeps_start_from_hand_eye_and_reach_the_truth(no_sweeps, tmp_path,
                                                                      capsys):
    """`pincal fit` as a user runs it on 30 random poses: the hand-eye start, its residual in
    report.json and the summary, the board's corners on held-out poses within 0.02 mm of the
    truth (the sweeps' protocol reaches 0.002-0.005 mm on the speed rigs)."""
    sim = no_sweeps["images"]
    code = main(["fit", "offset7", str(sim / "captures"), "-o", str(tmp_path / "fit"),
                 "--validate", str(sim / "heldout")])
    out, err = capsys.readouterr()
    assert code == 0, err
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    st = rep["start"]
    assert st["used"] == "hand_eye" and st["method"] in METHODS
    assert len(st["candidates"]) == 7 and st["rows_left_out"] == []
    assert abs(st["rms_px"] - rep["residuals_px"]["rms_rough"]) < 1e-12
    assert "start: the URDF's kinematics and a closed-form hand-eye solution" in out
    assert f"start (hand-eye, {st['method']})" in out
    assert rep["accuracy"]["validation"]["mean_px"] < 0.05
    t, actual = _truth(sim)
    cal = KinematicModel.from_urdf(tmp_path / "fit" / "calibrated.urdf", rep["tool_frame"])
    held = read_capture(sim / "heldout")
    Q = held.joint_table[:, cal.column_indices(list(held.joint_header), "heldout")]
    e = robot_frame_corner_error(cal, np.array(rep["tool_T_board"]), actual,
                                 np.array(t["tool_T_board"]), Q, held.board.object_points())
    assert e.mean() < 0.02e-3, e.mean()


@pytest.mark.parametrize("name", ["poses_eih", "points"])
def test_measured_rows_without_sweeps_start_and_reach_the_truth(no_sweeps, name):
    spec = robot("offset7")
    sim = no_sweeps[name]
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    fo = run_fit(kin, observe(read_capture(sim / "captures")), FitOptions())
    assert fo.start == "hand_eye"
    assert fo.hand_eye.method == ("rigid" if name == "points" else fo.hand_eye.method)
    held = observe(read_capture(sim / "heldout"))
    data = held.chain_data(held.joint_values(fo.kin))
    after = errors_by_row(fo.model, fo.fine.x, data)[0]["position_mm"]["mean"]
    before = errors_by_row(fo.classic_model, fo.classic.x, data)[0]["position_mm"]["mean"]
    # noise 0.1 mm per coordinate: 0.16 mm mean distance
    assert after < 0.25 and before > 5 * after, (after, before)


def test_the_real_positioner_starts_without_its_guesses():
    """The real two-axis positioner, rows off its sweeps and capture.yaml's initial_guess
    dropped: the hand-eye start reaches what the hand-typed guesses reach."""
    cap = read_capture(ROOT / "robots" / "ic_positioner_poses")
    Q = cap.joint_table
    j1 = np.unique(np.round(Q[:, 0], 3), return_inverse=True)[1]
    j2 = np.round(Q[:, 1] / (np.pi / 8)).astype(int)
    off = [i for i in range(len(Q)) if j2[i] in (j1[i] % 16, (j1[i] + 7) % 16)]
    record = observe(cap).subset(off)
    kin = KinematicModel.from_urdf(robot("ic_positioner").urdf, record.tool_frame)
    guessed = run_fit(kin, record, FitOptions())
    auto = run_fit(kin, replace(record, initial_guess=None), FitOptions())
    assert guessed.start == "initial_guess" and auto.start == "hand_eye"
    data = record.chain_data(record.joint_values(kin))
    mm = [errors_by_row(f.model, f.fine.x, data)[0]["position_mm"]["mean"]
          for f in (guessed, auto)]
    assert abs(mm[1] - mm[0]) < 1e-4 and mm[1] < 0.4, mm


def test_poses_that_turn_about_one_axis_are_bad_input(no_sweeps, tmp_path, capsys):
    """Only the first joint moves (fewer than two sweeps, no guess): exit 2, the missing
    rotation named."""
    src = no_sweeps["poses_eih"] / "captures"
    dst = tmp_path / "captures"
    dst.mkdir()
    lines = (src / "poses.csv").read_text().splitlines()
    header, rows = lines[0].split(","), [r.split(",") for r in lines[1:]]
    j1 = header.index("joint1")
    for k, r in enumerate(rows):
        r[j1 + 1:] = rows[0][j1 + 1:]  # every joint but the first at the first row's values
        r[j1] = f"{float(rows[0][j1]) + 0.02 * k:.6f}"
    (dst / "poses.csv").write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    (dst / "capture.yaml").write_bytes((src / "capture.yaml").read_bytes())
    code = main(["fit", "offset7", str(dst), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "one axis only" in err and "Traceback" not in err, err
