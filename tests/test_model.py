"""The chain, joint-name mapping and configurations of KinematicModel."""

import numpy as np
import pytest

from pincal.errors import FrameNotFound, JointNameError, URDFError
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel, exp6, invert, jexp6, log6


def test_chain_of_each_arm():
    chains = {
        "offset7": [f"joint{i}" for i in range(1, 8)],
        "panda": [f"panda_joint{i}" for i in range(1, 8)],
        "ur5": ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                "wrist_2_joint", "wrist_3_joint"],
    }
    for name, joints in chains.items():
        spec = robot(name)
        kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
        assert list(kin.joint_names) == joints


def test_off_chain_joints_sit_at_neutral():
    spec = robot("panda")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    assert "panda_finger_joint1" in kin.all_movable_joints
    q = kin.configuration(np.full((2, 7), 0.3))
    assert q.shape == (2, 9)
    np.testing.assert_array_equal(q[:, 7:], 0.0)


def test_column_indices_and_errors():
    spec = robot("panda")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    header = ["panda_finger_joint1"] + [f"panda_joint{i}" for i in (7, 6, 5, 4, 3, 2, 1)]
    np.testing.assert_array_equal(kin.column_indices(header, "joints.csv"),
                                  [7, 6, 5, 4, 3, 2, 1])
    # a column that names no joint of the URDF (a temperature) is ignored, and named
    np.testing.assert_array_equal(kin.column_indices(header + ["temperature"], "joints.csv"),
                                  [7, 6, 5, 4, 3, 2, 1])
    assert kin.unknown_columns(header + ["temperature"]) == ("temperature",)
    # a fixed joint's name is refused, naming the movable ones
    with pytest.raises(JointNameError) as e:
        kin.column_indices(header + ["panda_joint8"], "joints.csv")
    assert "panda_joint8" in str(e.value) and "panda_joint1" in str(e.value)
    with pytest.raises(JointNameError) as e:
        kin.column_indices(header[:-1], "joints.csv")
    assert "'panda_joint1' is on the chain" in str(e.value) and "has no column" in str(e.value)
    # a misspelt chain joint: the joint without a column, and the column that names no joint
    with pytest.raises(JointNameError) as e:
        kin.column_indices(header[:-1] + ["panda_joint_1"], "joints.csv")
    assert "'panda_joint1' is on the chain" in str(e.value)
    assert "column 'panda_joint_1' names no joint of" in str(e.value)


def test_bad_tool_frame_and_urdf(tmp_path):
    spec = robot("offset7")
    with pytest.raises(FrameNotFound) as e:
        KinematicModel.from_urdf(spec.urdf, "tool_flange")
    assert "tool_flange" in str(e.value) and "flange" in e.value.valid
    with pytest.raises(URDFError):
        KinematicModel.from_urdf(tmp_path / "missing.urdf", "flange")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    with pytest.raises(URDFError) as e:
        KinematicModel.from_urdf(bad, "a")
    assert "bad.urdf" in str(e.value)


def test_corrections_compose_on_the_right():
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    x = np.zeros((7, 6))
    x[6] = [0.0, 0.0, 0.01, 0.0, 0.0, 0.0]  # joint 7 moves 10 mm along its own axis
    T0 = kin.forward(np.zeros((1, 7)))[0]
    T1 = kin.with_corrections(x).forward(np.zeros((1, 7)))[0]
    axis7 = kin.joint_axes()[1][6]
    np.testing.assert_allclose(T1[:3, 3] - T0[:3, 3], 0.01 * axis7, atol=1e-12)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3], atol=1e-12)


def test_forward_corrected_without_the_jacobian_gives_the_same_transforms():
    """The residual-only kinematics (no regressor) and the one with the Jacobian agree with a
    model built with the corrections, on the scratch copy both share, in either order."""
    rng = np.random.default_rng(3)
    for name in ("offset7", "panda", "ur5"):
        spec = robot(name)
        kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
        corr = 1e-3 * rng.standard_normal((kin.n, 6))
        q = rng.uniform(-1, 1, (5, kin.n))
        built = kin.with_corrections(corr).forward(q)
        alone = kin.forward_corrected(corr, q)
        np.testing.assert_allclose(alone, built, atol=1e-12)
        T, _ = kin.forward_and_jacobian_corrected(corr, q)
        np.testing.assert_array_equal(kin.forward_corrected(corr, q), T)  # its kept answer
        np.testing.assert_allclose(kin.forward_corrected(0 * corr, q), kin.forward(q),
                                   atol=1e-12)


def test_se3_helpers():
    rng = np.random.default_rng(0)
    for _ in range(5):
        xi = rng.normal(0, 0.5, 6)
        T = exp6(xi)
        np.testing.assert_allclose(log6(T), xi, atol=1e-12)
        np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)
        d = rng.normal(0, 1, 6) * 1e-7
        np.testing.assert_allclose(log6(invert(T) @ exp6(xi + d)), jexp6(xi) @ d, atol=1e-12)
