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
