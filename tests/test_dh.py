"""D-H extraction at the zero pose: offset7's table, UR5's and Panda's published parameters."""

import numpy as np
import pytest

from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.model.dh import dh_from_axes, dh_offsets, dh_table

H = np.pi / 2


def _kin(name):
    spec = robot(name)
    return spec, KinematicModel.from_urdf(spec.urdf, spec.tool_frame)


def test_offset7_gives_back_its_table():
    _, kin = _kin("offset7")
    t = dh_table(kin, "classic")
    np.testing.assert_allclose(t.alpha, [-H, -H, H, -H, -H, H, 0], atol=1e-12)
    np.testing.assert_allclose(t.d, [0.085, 0.085, 0.350, 0.100, 0.300, 0.064, 0.042], atol=1e-12)
    np.testing.assert_allclose(t.a, 0, atol=1e-12)
    np.testing.assert_allclose(t.theta, 0, atol=1e-12)
    np.testing.assert_allclose(t.root_T_frame0, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(t.frameN_T_tool, np.eye(4), atol=1e-12)


def test_ur5_published_classic_dh():
    # Universal Robots' published UR5 table (classic D-H), base frame 'base' (x pointing back)
    spec, kin = _kin("ur5")
    t = dh_table(kin, "classic", base_frame=spec.dh_base_frame)
    np.testing.assert_allclose(t.d, [0.089159, 0, 0, 0.10915, 0.09465, 0.0823], atol=1e-9)
    np.testing.assert_allclose(t.a, [0, -0.425, -0.39225, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(t.alpha, [H, 0, 0, H, -H, 0], atol=1e-9)
    np.testing.assert_allclose(t.theta, 0, atol=1e-9)


def test_panda_published_modified_dh():
    # Franka's published Panda table (Craig's modified D-H) with the flange row
    _, kin = _kin("panda")
    t = dh_table(kin, "modified")
    np.testing.assert_allclose(t.a, [0, 0, 0, 0.0825, -0.0825, 0, 0.088, 0], atol=1e-9)
    np.testing.assert_allclose(t.d, [0.333, 0, 0.316, 0, 0.384, 0, 0, 0.107], atol=1e-9)
    np.testing.assert_allclose(t.alpha, [0, -H, H, H, -H, H, H, 0], atol=1e-9)
    np.testing.assert_allclose(t.theta, 0, atol=1e-9)
    assert t.labels[-1] == "tool"


@pytest.mark.parametrize("convention", ["classic", "modified"])
def test_tables_reproduce_forward_kinematics(arm, convention):
    spec, kin = arm
    rng = np.random.default_rng(4)
    x = rng.normal(0, 0.01, (kin.n, 6))  # a perturbed arm: nothing is D-H-aligned any more
    for model in (kin, kin.with_corrections(x)):
        t = dh_table(model, convention, base_frame=spec.dh_base_frame)
        for q in rng.uniform(-2.5, 2.5, (10, kin.n)):
            np.testing.assert_allclose(t.forward(q), model.forward(q[None])[0], atol=1e-12)


def test_hayati_view_on_parallel_axes():
    """UR5: a micro-tilt of joint 3 leaves the view finite; the tilt shows up as beta."""
    spec, kin = _kin("ur5")
    x = np.zeros((6, 6))
    x[2, 3] = 1e-4  # rotate joint 3 (elbow) by 0.1 mrad about its frame's x
    view = dh_offsets(kin, kin.with_corrections(x), base_frame=spec.dh_base_frame)
    assert view["hayati"].tolist() == [False, True, True, False, False, False]
    for key in ("theta", "d", "a", "alpha"):
        assert np.all(np.isfinite(view[key])), key
    assert np.all(np.abs(view["d"]) < 1e-6)  # no metre-scale jump of the perpendicular's foot
    assert np.nanmax(np.abs(view["beta"])) == pytest.approx(1e-4, rel=1e-3)
    # and the Hayati table still reproduces the corrected kinematics
    cor = view["corrected"]
    q = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(cor.forward(q), kin.with_corrections(x).forward(q[None])[0],
                               atol=1e-12)


def test_dh_offsets_of_known_changes():
    """offset7: slide joint 4 by 1 mm along its axis (d4) and turn joint 5's zero by 1 mrad."""
    _, kin = _kin("offset7")
    x = np.zeros((7, 6))
    x[3, 2] = 0.001  # joint 4's frame (D-H frame 3) moves 1 mm along its z: d4 + 1 mm
    x[4, 5] = 0.001  # joint 5's frame turns 1 mrad about its axis: theta5 + 1 mrad
    view = dh_offsets(kin, kin.with_corrections(x))
    expected_d = np.zeros(7)
    expected_d[3] = 0.001
    np.testing.assert_allclose(view["d"], expected_d, atol=1e-12)
    expected_theta = np.zeros(7)
    expected_theta[4] = 0.001
    np.testing.assert_allclose(view["theta"], expected_theta, atol=1e-12)


def test_dh_from_axes_on_offset7_axes():
    _, kin = _kin("offset7")
    pts, dirs = kin.joint_axes()
    rows = dh_from_axes(pts, dirs)
    np.testing.assert_allclose(rows[:, 0], H, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], 0, atol=1e-12)
    assert np.isnan(rows[0, 2])
    np.testing.assert_allclose(np.abs(rows[1:, 2]), [0.085, 0.350, 0.100, 0.300, 0.064],
                               atol=1e-12)


def test_dh_from_axes_parallel_axes_are_finite():
    spec, kin = _kin("ur5")
    pts, dirs = kin.joint_axes()
    rows = dh_from_axes(pts, dirs)
    assert np.all(np.isfinite(rows[1:]))
    np.testing.assert_allclose(rows[1:3, 1], [0.425, 0.39225], atol=1e-9)
    np.testing.assert_allclose(rows[1:3, 0], 0, atol=1e-7)
    # nearly parallel (0.1 mrad): same answer to first order, no blow-up
    tilted = dirs.copy()
    tilted[2] = dirs[2] + np.array([0.0, 0.0, 1e-4])
    rows2 = dh_from_axes(pts, tilted)
    assert np.all(np.isfinite(rows2[1:]))
    np.testing.assert_allclose(rows2[1:3, 1], [0.425, 0.39225], atol=1e-4)


def test_modified_dh_offsets_of_a_known_change():
    """Panda (Craig's table): slide joint 3 by 1 mm along its axis -> d3 + 1 mm, nothing else."""
    _, kin = _kin("panda")
    x = np.zeros((7, 6))
    x[2, 2] = 0.001
    view = dh_offsets(kin, kin.with_corrections(x), convention="modified")
    expected = np.zeros(8)
    expected[2] = 0.001
    np.testing.assert_allclose(view["d"], expected, atol=1e-12)
    for key in ("theta", "a", "alpha"):
        np.testing.assert_allclose(view[key], 0.0, atol=1e-12)
    rng = np.random.default_rng(2)
    cor = kin.with_corrections(rng.normal(0, 0.01, (7, 6)))
    t = dh_offsets(kin, cor, convention="modified")["corrected"]
    q = rng.uniform(-2, 2, 7)
    np.testing.assert_allclose(t.forward(q), cor.forward(q[None])[0], atol=1e-12)
