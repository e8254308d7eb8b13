"""fit --hand-eye: tool_poses.csv instead of joints.csv and no URDF (inputs/toolposes.py), the
placements against the simulator's truth, handeye.yaml, and its bad inputs."""

import json

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from benchmarking import write_tool_poses
from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.inputs.toolposes import pose_joints, pose_robot_urdf
from pincal.model.chain import KinematicModel
from pincal.simulate.rig import SimulationOptions, simulate


def test_the_pose_chain_reproduces_any_pose(tmp_path):
    (tmp_path / "r.urdf").write_text(pose_robot_urdf("tool0"))
    kin = KinematicModel.from_urdf(tmp_path / "r.urdf", "tool0")
    rng = np.random.default_rng(0)
    T = np.tile(np.eye(4), (20, 1, 1))
    T[:, :3, :3] = Rotation.random(20, random_state=1).as_matrix()
    T[:, :3, 3] = rng.uniform(-1.5, 1.5, (20, 3))
    assert np.abs(kin.forward(pose_joints(T)) - T).max() < 1e-12


@pytest.fixture(scope="module")
def hand_eye_capture(tmp_path_factory):
    """offset7's rendered images at 30 random poses, with the actual robot's tool poses in
    tool_poses.csv in place of joints.csv (what its controller reports)."""
    root = tmp_path_factory.mktemp("handeye")
    spec = robot("offset7")
    simulate(spec.urdf, root / "sim", SimulationOptions(seed=7, tool_frame=spec.tool_frame,
                                                        sweep_count=0, n_random=30,
                                                        n_heldout=0))
    write_tool_poses(root / "sim" / "captures", root / "sim" / "truth")
    return root


def test_hand_eye_from_tool_poses_reaches_the_truth(hand_eye_capture, capsys):
    root = hand_eye_capture
    code = main(["fit", "--hand-eye", str(root / "sim" / "captures"), "-o", str(root / "fit")])
    out = capsys.readouterr().out
    assert code == 0, out
    rep = json.loads((root / "fit" / "report.json").read_text())
    t = json.loads((root / "sim" / "truth" / "truth.json").read_text())
    C, Ct = np.array(rep["camera_T_base"]), np.array(t["camera_T_base"])
    assert np.linalg.norm(C[:3, 3] - Ct[:3, 3]) < 0.1e-3
    dR = Rotation.from_matrix(C[:3, :3] @ Ct[:3, :3].T).magnitude()
    assert np.degrees(dR) < 0.01
    assert rep["residuals_px"]["rms_after"] < 0.05 and rep["start"]["used"] == "hand_eye"
    he = yaml.safe_load((root / "fit" / "handeye.yaml").read_text())
    assert he["parent"] == "base" and he["child"] == "camera"
    assert np.allclose(np.array(he["matrix"]), np.linalg.inv(C), atol=1e-12)
    q = he["rotation"]  # x y z w, the camera in the base frame
    assert np.allclose(Rotation.from_quat(q).as_matrix(), np.linalg.inv(C)[:3, :3], atol=1e-9)
    assert he["target"]["parent"] == "flange" and "handeye.yaml" in rep["exports"]


def test_hand_eye_bad_inputs_name_their_culprit(hand_eye_capture, tmp_path, capsys):
    src = hand_eye_capture / "sim" / "captures"

    def folder(edit):
        d = tmp_path / f"c{len(list(tmp_path.iterdir()))}"
        d.mkdir()
        (d / "capture.yaml").write_bytes((src / "capture.yaml").read_bytes())
        (d / "images").symlink_to(src / "images")
        (d / "tool_poses.csv").write_text(edit((src / "tool_poses.csv").read_text()))
        return d

    def fit(d):
        code = main(["fit", "--hand-eye", str(d), "-o", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err, err
        return err

    d = folder(lambda s: s)
    (d / "joints.csv").write_text("image,joint1\n")
    assert "both joints.csv and tool_poses.csv" in fit(d)
    lines = (src / "tool_poses.csv").read_text().splitlines()
    bad = lines[3].split(",")
    bad[4] = "0.3"  # qw
    d = folder(lambda s: "\n".join(lines[:3] + [",".join(bad)] + lines[4:]) + "\n")
    err = fit(d)
    assert f"row '{bad[0]}'" in err and "not 1" in err
    one = [lines[0]] + [",".join([r.split(",")[0], "0.5", "0.1", "0.3",
                                  repr(float(np.cos(a / 2))), "0", "0",
                                  repr(float(np.sin(a / 2)))])
                        for r, a in zip(lines[1:], np.linspace(-0.5, 0.5, len(lines) - 1),
                                        strict=True)]
    d = folder(lambda s: "\n".join(one) + "\n")
    assert "one axis only" in fit(d)


# ------------------------------------------------------------------ a robot with its own error
@pytest.fixture(scope="module")
def imperfect_robot(tmp_path_factory):
    """offset7's images at 25 random poses of an actual robot whose joints between the first
    and the last are off by 2 mm and 0.3 degree (std per axis): the rendered rig, for tool
    poses written from the nominal kinematics or from the actual robot with an error of its
    own at every pose."""
    root = tmp_path_factory.mktemp("imperfect")
    spec = robot("offset7")
    simulate(spec.urdf, root / "sim", SimulationOptions(
        seed=3, tool_frame=spec.tool_frame, sweep_count=0, n_random=25, n_heldout=0,
        joint_error_m=2e-3, joint_error_rad=float(np.radians(0.3)), joint_error_ends=False))
    return root, spec


def _tool_pose_capture(root, dst, T):
    """root/sim/captures as a hand-eye capture at dst with the tool poses T (N, 4, 4)."""
    import shutil

    shutil.copytree(root / "sim" / "captures", dst)
    lines = (dst / "joints.csv").read_text().splitlines()
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    rows = ["image,x,y,z,qw,qx,qy,qz"] + [
        ",".join([r.split(",")[0]] + [repr(float(v)) for v in (*p[:3, 3], qq[3], *qq[:3])])
        for r, p, qq in zip(lines[1:], T, q, strict=True)]
    (dst / "tool_poses.csv").write_text("\n".join(rows) + "\n")
    (dst / "joints.csv").unlink()
    return dst


def _readings(root, kin):
    lines = (root / "sim" / "captures" / "joints.csv").read_text().splitlines()
    header = lines[0].split(",")[1:]
    Q = np.array([[float(v) for v in r.split(",")[1:]] for r in lines[1:]])
    return Q[:, kin.column_indices(header, "joints.csv")]


def test_a_robot_whose_kinematics_are_off_gets_its_hand_eye(imperfect_robot, tmp_path, capsys):
    """The controller's tool poses from the nominal kinematics, the images of the actual robot:
    the residual is the robot's own (a few px), the result is handed over (exit 0,
    handeye.yaml) and the summary says a joints fit would remove it. Declared with the wrong
    mount, the same rows fail (exit 3) and the result is written as suspect.handeye.yaml."""
    root, spec = imperfect_robot
    nominal = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    cap = _tool_pose_capture(root, tmp_path / "he", nominal.forward(_readings(root, nominal)))
    code = main(["fit", "--hand-eye", str(cap), "-o", str(tmp_path / "fit")])
    out = capsys.readouterr().out
    assert code == 0, out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    he = rep["hand_eye"]
    assert 1.0 < he["residual_px"] < 5.0  # above the 2 px that had refused it before
    assert he["robot_px"] ** 2 > 0.95 * he["residual_px"] ** 2 and he["detection_px"] < 0.05
    assert he["ok"] and rep["verdict"]["ok"] and (tmp_path / "fit" / "handeye.yaml").is_file()
    assert 1.0 < he["board_mm"] < 6.0 and he["robot_deg"] < 1.0
    assert any("joints.csv" in r for r in he["remedies"])
    assert "robot's own error" in out and "to do better" in out
    # the wrong mount declared: the result is wrong, named, and kept as suspect
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    for name in ("tool_poses.csv", "images"):
        (wrong / name).symlink_to(cap / name)
    (wrong / "capture.yaml").write_text((cap / "capture.yaml").read_text().replace(
        "mount: eye-to-hand", "mount: eye-in-hand"))
    code = main(["fit", "--hand-eye", str(wrong), "-o", str(tmp_path / "fit2")])
    err = capsys.readouterr().err
    assert code == 3 and "wrong mount" in err, err
    assert (tmp_path / "fit2" / "suspect.handeye.yaml").is_file()
    assert not (tmp_path / "fit2" / "handeye.yaml").exists()
    rep2 = json.loads((tmp_path / "fit2" / "report.json").read_text())
    assert rep2["hand_eye"]["board_mm"] > 50 and not rep2["hand_eye"]["remedies"]


def test_the_placement_std_holds_the_robot_pose_error(imperfect_robot, tmp_path, capsys):
    """Tool poses with an error of their own at every pose (2 mm, 0.2 degree per axis), the
    truth's placements well defined: the placements land within 3 std of the truth, in every
    component and together (the stds count one rigid error per image: counted as independent
    corners, they were about 7 times too small)."""
    from scipy.stats import chi2

    from pincal.model.chain import exp6, log6

    root, spec = imperfect_robot
    t = json.loads((root / "sim" / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(root / "sim" / "truth" / "truth.urdf", t["tool_frame"])
    T = actual.forward(_readings(root, actual))
    rng = np.random.default_rng(11)
    T = np.array([Ti @ exp6(np.r_[rng.normal(0, 2e-3, 3), rng.normal(0, np.radians(0.2), 3)])
                  for Ti in T])
    cap = _tool_pose_capture(root, tmp_path / "he", T)
    code = main(["fit", "--hand-eye", str(cap), "-o", str(tmp_path / "fit")])
    assert code == 0, capsys.readouterr().out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    names = rep["parameter_correlations"]["names"]
    corr = np.array(rep["parameter_correlations"]["matrix"])
    std = {p["name"]: p["std"] for p in rep["parameters"]}
    err, idx = [], []
    for key in ("camera_T_base", "tool_T_board"):
        e = log6(np.linalg.inv(np.array(rep[key])) @ np.array(t[key]))
        for c, v in zip(("tx", "ty", "tz", "rx", "ry", "rz"), e, strict=True):
            err.append(v)
            idx.append(names.index(f"{key}.{c}"))
    err = np.array(err)
    s = np.array([std[names[i]] for i in idx])
    assert np.all(np.abs(err / s) < 3.0), err / s
    cov = corr[np.ix_(idx, idx)] * np.outer(s, s)
    assert err @ np.linalg.solve(cov, err) < chi2.ppf(0.999, len(err))


def test_a_board_moved_during_a_hand_eye_capture_is_named(board_moved_capture, tmp_path,
                                                         capsys):
    import shutil

    one, _, _, moved = board_moved_capture
    cap = shutil.copytree(one, tmp_path / "he")
    write_tool_poses(cap, one.parent / "a" / "truth")
    code = main(["fit", "--hand-eye", str(cap), "-o", str(tmp_path / "fit")])
    err = capsys.readouterr().err
    assert code == 3 and "moved" in err, err
    assert (tmp_path / "fit" / "suspect.handeye.yaml").is_file()


def test_a_closed_form_that_finds_too_few_motions_is_none_and_opencv_keeps_quiet(capfd):
    """Motions that turn by a milliradian (above pincal's own floor): OpenCV's Tsai finds too
    few informative motions, logs an [ERROR] and returns the identity; pincal takes that for
    no solution (its start then names it among the closed forms that gave none) and nothing of
    OpenCV's reaches the terminal. The other closed forms still solve the same set."""
    from pincal.model.chain import exp6
    from pincal.vision.handeye import METHODS, solve

    rng = np.random.default_rng(0)
    X, Z = exp6(rng.normal(0, 0.3, 6)), exp6(rng.normal(0, 0.3, 6))
    B = np.array([exp6(np.r_[rng.normal(0, 0.2, 3), rng.normal(0, 1e-3, 3)]) for _ in range(6)])
    A = np.array([X @ b @ Z for b in B])
    got = {m: solve(A, B, m) for m in METHODS}
    assert got["tsai"] is None
    assert any(v is not None for v in got.values())
    out, err = capfd.readouterr()
    assert "ERROR" not in out + err and "calibrateHandEye" not in out + err


def _g1_off(path, turn: float):
    """The G1's URDF with seven joints' origins (the shoulders' and elbows' pitch, the waist's
    roll, the wrists' pitch) turned ``turn`` rad about x and y: a robot whose own kinematics
    are off by that, as a nominal URDF."""
    import re

    text = robot("g1").urdf.read_text()
    for name in ("left_shoulder_pitch_joint", "left_elbow_joint", "right_shoulder_pitch_joint",
                 "right_elbow_joint", "waist_roll_joint", "left_wrist_pitch_joint",
                 "right_wrist_pitch_joint"):
        i = text.index(f'<joint name="{name}"')
        j = text.index("</joint>", i)
        seg = text[i:j]
        m = re.search(r'rpy="([^"]*)"', seg)
        if m:
            r = [float(v) for v in m.group(1).split()]
            rpy = f'rpy="{r[0] + turn!r} {r[1] + turn!r} {r[2]!r}"'
            seg = seg[:m.start()] + rpy + seg[m.end():]
        else:
            seg = seg.replace("<origin ", f'<origin rpy="{turn} {turn} 0" ', 1)
        text = text[:i] + seg + text[j:]
    path.write_text(text)
    return path


def test_a_robots_own_error_within_its_tolerances_is_no_wrong_mount(tmp_path, capsys):
    """A hand-eye fit (--params placements) of a humanoid whose kinematics are off as a real
    one's may be (the G1 with seven joints turned 50 mrad: 2.1 degrees at the hands, more than
    --max-robot-error-deg's 2, the false alarm of a real humanoid): handed over, the limit
    being 3x the 1.0 degree its declared tolerances predict at the rows (report.json
    hand_eye.tolerance); at 80 mrad (3.5 degrees) the same tolerances call it wrong (exit 3,
    naming them), and tolerances declared for such a robot (20 mrad a joint) accept it."""
    sim = tmp_path / "sim"
    assert main(["simulate", "g1", str(sim), "--observations", "poses", "--sensor-frame",
                 "world", "--seed", "1", "--random", "40", "--heldout", "0"]) == 0
    code = main(["fit", str(_g1_off(tmp_path / "off5.urdf", 0.05)), str(sim / "captures"),
                 "-o", str(tmp_path / "a"), "--params", "placements"])
    capsys.readouterr()
    he = json.loads((tmp_path / "a" / "report.json").read_text())["hand_eye"]
    assert code == 0 and he["ok"] and he["robot_deg"] > 2.0, he
    assert 0.8 < he["tolerance"]["orientation_deg"] < 1.3, he["tolerance"]
    off8 = _g1_off(tmp_path / "off8.urdf", 0.08)
    code = main(["fit", str(off8), str(sim / "captures"), "-o", str(tmp_path / "b"),
                 "--params", "placements"])
    err = capsys.readouterr().err
    assert code == 3 and "the robot's tolerances predict" in err, err
    doc = yaml.safe_load((sim / "captures" / "capture.yaml").read_text())
    doc["tolerances"] = {**doc.get("tolerances", {}), "rotation_mrad": 20.0,
                         "offset_mrad": 20.0}
    (sim / "captures" / "capture.yaml").write_text(yaml.safe_dump(doc))
    code = main(["fit", str(off8), str(sim / "captures"), "-o", str(tmp_path / "c"),
                 "--params", "placements"])
    capsys.readouterr()
    assert code == 0
