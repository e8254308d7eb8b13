"""Every analytic Jacobian against central finite differences.

Configurations: the zero pose and 10 seeded random ones, on offset7, the Panda and the UR5
(parallel axes 2-4). Parameter points: x = 0 and a seeded random x with every block non-zero
(so the exp-map chain rule is exercised).
"""

import numpy as np
import pytest

from benchmarking import synthetic_rig as rig
from pincal.identify.identifiability import analyse
from pincal.model.chain import log6
from pincal.model.observations import CornerObservations
from pincal.model.parameters import ParameterMap
from pincal.model.predict import CornerModel

# Step and tolerance. Pixels are ~1e3, so rounding in a central difference with h = 1e-6 costs
# ~1e-13 / 1e-6 = 1e-7 px per unit; truncation (h^2 * third derivative) ~1e-12 * 1e5. Entries
# reach 1e4 px/rad: we ask for 1e-5 px per unit of x absolute plus 1e-6 relative.
H = 1e-6
ATOL = 1e-5
RTOL = 1e-6


def _configurations(kin, seed):
    rng = np.random.default_rng(seed)
    return np.vstack([np.zeros(kin.n), kin.random_joint_values(rng, 10, span=2.5)])


def _numeric_jacobian(f, x, h=H):
    f0 = f(x)
    J = np.empty((f0.size, x.size))
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        J[:, k] = (f(x + e) - f(x - e)) / (2 * h)
    return J


@pytest.mark.parametrize("at_zero", [True, False])
def test_corner_jacobian(arm, at_zero):
    spec, kin = arm
    camera_T_base, tool_T_board, intr, pts = rig(kin)
    pm = ParameterMap(kin.joint_names, intrinsics=True)
    model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    obs = CornerObservations.full_board(_configurations(kin, 7), pts)
    rng = np.random.default_rng(11)
    x = np.zeros(pm.size) if at_zero else rng.normal(0, 0.02, pm.size)
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    assert J.shape == (2 * len(obs.board_points), pm.size)
    err = np.abs(J - num) - RTOL * np.abs(num)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < ATOL, f"{spec.name}: worst entry {worst} ({pm.names[worst[1]]}): " \
                             f"{J[worst]} vs {num[worst]}"


def test_compression_with_the_intrinsics_weights_and_ragged_images(arm):
    """The per-image compression with the intrinsics refined (their blocks summed over all
    corners, not folded into per-image normals), weights, images missing corners and a subset
    of the parameters free: the same sum of squares, normal matrix and gradient as every
    weighted pixel row, and the same information as the image factors."""
    spec, kin = arm
    camera_T_base, tool_T_board, intr, pts = rig(kin)
    pm = ParameterMap(kin.joint_names, intrinsics=True)
    model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    rng = np.random.default_rng(13)
    full = CornerObservations.full_board(_configurations(kin, 9)[:8], pts)
    x = rng.normal(0, 0.01, pm.size)
    obs = CornerObservations(full.joint_values, full.image_index, full.board_points,
                             model.predict(x, full) + rng.normal(0, 0.3, (full.n_units, 2)))
    keep = rng.uniform(size=obs.n_units) > 0.3
    keep[obs.image_index == 2] = False  # an image with no corner left
    obs = obs.subset(keep)
    w = rng.uniform(0.2, 1.0, obs.n_units)
    # the identifiable set (a singular problem has no unique compression), less a few
    free = analyse(model.information_factor(x, obs), pm).free
    free = np.sort(rng.choice(free, len(free) - 3, replace=False))
    sl = pm.slice("intrinsics")
    assert np.isin(np.arange(sl.start, sl.stop), free).sum() >= 4  # intrinsics among them
    r, J = model.residual_jacobian(x, obs)
    sw = np.repeat(np.sqrt(w), 2)
    r, Jf = r * sw, J[:, free] * sw[:, None]
    r_c, J_c, rr = model.compressed(x, obs, free, w)
    assert J_c.shape == (len(free) + 1, len(free))
    np.testing.assert_allclose(rr, r @ r, rtol=1e-12)
    H = Jf.T @ Jf
    np.testing.assert_allclose(J_c.T @ J_c, H, rtol=1e-8, atol=1e-9 * np.abs(H).max())
    np.testing.assert_allclose(J_c.T @ r_c, Jf.T @ r, rtol=1e-8,
                               atol=1e-9 * np.abs(Jf.T @ r).max())
    np.testing.assert_allclose(r_c @ r_c, r @ r, rtol=1e-10)
    S, seen = model.image_factors(x, obs, free, w)
    assert 2 not in seen
    A = S.reshape(-1, len(free))
    np.testing.assert_allclose(A.T @ A, H, rtol=1e-8, atol=1e-9 * np.abs(H).max())


def test_tool_regressor(arm):
    """The world-twist Jacobian of root_T_tool w.r.t. the chain corrections."""
    spec, kin = arm
    rng = np.random.default_rng(3)
    _check_tool_jacobian(kin, rng.normal(0, 0.03, (kin.n, 6)), _configurations(kin, 5),
                         spec.name)


def _check_tool_jacobian(kin, x, q, label):
    """forward_and_jacobian at corrections x (n, 6) against central differences of log6."""
    T0, J = kin.with_corrections(x).forward_and_jacobian(q)
    for k in range(6 * kin.n):
        e = np.zeros(6 * kin.n)
        e[k] = H
        Tp = kin.with_corrections(x + e.reshape(kin.n, 6)).forward(q)
        Tm = kin.with_corrections(x - e.reshape(kin.n, 6)).forward(q)
        for i in range(len(q)):
            inv = np.linalg.inv(T0[i])
            num = (log6(Tp[i] @ inv) - log6(Tm[i] @ inv)) / (2 * H)
            # [m or rad per unit]: entries are O(1)
            np.testing.assert_allclose(J[i, :, k], num, atol=1e-7, err_msg=f"{label} col {k}")


def test_ragged_observations_match_full_board(arm):
    """Partial views (a ChArUco board seen in part) give the same rows as the full board."""
    spec, kin = arm
    camera_T_base, tool_T_board, intr, pts = rig(kin)
    pm = ParameterMap(kin.joint_names)
    model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    q = _configurations(kin, 9)[:4]
    full = CornerObservations.full_board(q, pts)
    keep = np.random.default_rng(0).random(len(full.board_points)) < 0.6
    part = CornerObservations(q, full.image_index[keep], full.board_points[keep])
    x = np.random.default_rng(1).normal(0, 0.01, pm.size)
    uv_f, J_f = model.evaluate(x, full)
    uv_p, J_p = model.evaluate(x, part)
    np.testing.assert_allclose(uv_p, uv_f[keep], atol=1e-12)
    np.testing.assert_allclose(J_p.reshape(-1, 2, pm.size), J_f.reshape(-1, 2, pm.size)[keep],
                               atol=1e-9)


def test_paper_parameter_jacobian(arm):
    """The paper's 36 (D-H rows, base, board dx dy): chain rule through the map to the full set."""
    from pincal.model.paper_params import PaperParameterMap

    spec, kin = arm
    camera_T_base, tool_T_board, intr, pts = rig(kin)
    pm = PaperParameterMap(kin, tool_T_board)
    model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    obs = CornerObservations.full_board(_configurations(kin, 8)[:6], pts)
    p = np.random.default_rng(5).normal(0, 0.01, pm.size)
    _, J = model.evaluate(p, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), p, h=1e-6)
    # the map's own derivative is a central difference (h = 1e-7): a little looser than above
    err = np.abs(J - num) - 1e-5 * np.abs(num)
    assert err.max() < 2e-4, (spec.name, err.max())
    # zero paper offsets are the nominal chain
    x = pm.to_full(pm.zeros())
    np.testing.assert_allclose(x, 0.0, atol=1e-12)


def _eye_in_hand_rig(kin, rng):
    """camera_T_tool and base_T_board with the board 0.6 m in front of the camera at q = 0."""
    from pincal.model.chain import exp6, invert

    S = exp6(rng.normal(0, 0.05, 6)) @ invert(exp6(np.r_[0.06, 0.0, 0.04, 0.0, 1.2, 0.0]))
    cam_T_board = np.eye(4)
    cam_T_board[:3, 3] = [-0.12, -0.075, 0.6]
    G = kin.forward(np.zeros((1, kin.n)))[0] @ invert(S) @ cam_T_board
    return S, G


def test_corner_jacobian_eye_in_hand(arm):
    """Camera on the tool: camera_T_board = camera_T_tool . root_T_tool^-1 . base_T_board."""
    from benchmarking import synthetic_rig

    spec, kin = arm
    _, _, intr, pts = synthetic_rig(kin)
    rng = np.random.default_rng(21)
    S, G = _eye_in_hand_rig(kin, rng)
    pm = ParameterMap(kin.joint_names, intrinsics=True, mount="eye-in-hand")
    model = CornerModel(kin, pm, S, G, intr)
    q = np.vstack([np.zeros(kin.n), rng.uniform(-0.05, 0.05, (6, kin.n))])
    obs = CornerObservations.full_board(q, pts)
    x = rng.normal(0, 0.01, pm.size)
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    err = np.abs(J - num) - RTOL * np.abs(num)
    assert err.max() < ATOL, (spec.name, err.max())
    assert np.abs(J).max() > 1.0  # the test sees real derivatives


@pytest.mark.parametrize("mount", ["eye-to-hand", "eye-in-hand"])
def test_pose_jacobian(arm, mount):
    """Pose residuals (position / std, log3(R_pred R_meas^T) / std) of both mounts."""
    from pincal.model.chain import exp6
    from pincal.model.measured import PoseModel
    from pincal.model.observations import PoseObservations

    spec, kin = arm
    rng = np.random.default_rng(31)
    if mount == "eye-in-hand":
        S, G = _eye_in_hand_rig(kin, rng)
    else:
        S, G, _, _ = rig(kin)
    pm = ParameterMap(kin.joint_names, mount=mount)
    model = PoseModel(kin, pm, S, G)
    q = _configurations(kin, 4)[:6]
    truth = model.sensor_T_target(pm.zeros(), q)
    meas = np.array([T @ exp6(rng.normal(0, 0.05, 6)) for T in truth])
    obs = PoseObservations(q, meas, 1e-3, 2e-3)
    x = rng.normal(0, 0.02, pm.size)
    r, J = model.residual_jacobian(x, obs)
    num = _numeric_jacobian(lambda v: model.residuals(v, obs), x)
    assert J.shape == (6 * len(q), pm.size)
    err = np.abs(J - num) - RTOL * np.abs(num)
    assert err.max() < 1e-3 * np.abs(num).max() * 1e-3 + ATOL, (spec.name, err.max())
    # the compression gives the same sum of squares and normal matrix
    free = np.arange(pm.size)
    r_c, J_c, rr = model.compressed(x, obs, free)
    np.testing.assert_allclose(rr, r @ r, rtol=1e-12)
    np.testing.assert_allclose(J_c.T @ J_c, J.T @ J, rtol=1e-8, atol=1e-6 * np.abs(J.T @ J).max())
    np.testing.assert_allclose(J_c.T @ r_c, J.T @ r, rtol=1e-8, atol=1e-6 * np.abs(J.T @ r).max())


def test_point_jacobian(arm):
    """Tracked marker residuals, with the marker table acting directly."""
    from pincal.model.measured import PointModel
    from pincal.model.observations import PointObservations

    spec, kin = arm
    rng = np.random.default_rng(41)
    C, _, _, _ = rig(kin)
    markers = ("a", "b", "c")
    pm = ParameterMap(kin.joint_names, tool_points=markers)
    table = rng.uniform(-0.1, 0.1, (3, 3))
    model = PointModel(kin, pm, C, np.eye(4), table)
    q = _configurations(kin, 6)[:5]
    pi = np.repeat(np.arange(5), 3)[:-1]  # the last pose misses one marker
    mi = np.tile(np.arange(3), 5)[:-1]
    obs = PointObservations(q, pi, mi, rng.normal(0, 1, (len(pi), 3)), 1e-4)
    x = rng.normal(0, 0.01, pm.size)
    _, J = model.residual_jacobian(x, obs)
    num = _numeric_jacobian(lambda v: model.residuals(v, obs), x)
    scale = np.abs(num).max()
    assert np.abs(J - num).max() < 1e-6 * scale, (spec.name, np.abs(J - num).max() / scale)
    tp = pm.slice("tool_points")
    assert np.abs(J[:, tp]).max() > 1.0


def mimic_urdf(tmp_path, multiplier=0.5, offset=0.1):
    """offset7 with joint7 following joint6 through a URDF <mimic>."""
    from pincal.inputs.robots import robot

    text = robot("offset7").urdf.read_text()
    i = text.index('<joint name="joint7"')
    j = text.index("</joint>", i)
    block = text[i:j].replace("<limit", f'<mimic joint="joint6" multiplier="{multiplier}" '
                                         f'offset="{offset}"/>\n    <limit', 1)
    path = tmp_path / "mimic7.urdf"
    path.write_text(text[:i] + block + text[j:])
    return path


def test_tool_jacobian_with_a_mimic_joint(tmp_path):
    """A mimic joint on the chain is a joint of the chain with no reading: its chain value is
    its leader's reading and it moves as the URDF says (joint7 = 0.5 joint6 + 0.1); its
    placement has columns like any joint's, against central differences; the tool's joint
    Jacobian folds its column into its leader's; and the placement columns from the forward
    pass equal Pinocchio's regressor's."""
    from pincal.model.chain import KinematicModel

    kin = KinematicModel.from_urdf(mimic_urdf(tmp_path), "flange")
    assert kin.n == 7 and kin.mimics == {"joint7": ("joint6", 0.5, 0.1)}
    assert kin.reading_names == tuple(f"joint{k}" for k in range(1, 7))
    assert list(kin.column_indices(list(kin.reading_names), "x")) == [0, 1, 2, 3, 4, 5, 5]
    rng = np.random.default_rng(4)
    q = kin.follow_mimics(_configurations(kin, 6))
    _check_tool_jacobian(kin, rng.normal(0, 0.03, (kin.n, 6)), q, "mimic7")
    from pincal.inputs.robots import robot

    plain = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    q7 = np.c_[q[:, :6], 0.5 * q[:, 5] + 0.1]
    np.testing.assert_allclose(kin.forward(q), plain.forward(q7), atol=1e-12)
    _, J = kin.tool_jacobian(q)
    _, Jp = plain.tool_jacobian(q7)
    np.testing.assert_allclose(J[:, :, 5], Jp[:, :, 5] + 0.5 * Jp[:, :, 6], atol=1e-12)
    assert np.all(J[:, :, 6] == 0)
    # the hand-made columns are the regressor's where both apply
    kin_x = kin.with_corrections(rng.normal(0, 0.03, (kin.n, 6)))
    _, J_reg = kin_x.forward_and_jacobian(q)
    kin_x._hand_twists = True  # take the forward-pass path on the same model
    _, J_hand = kin_x.forward_and_jacobian(q)
    np.testing.assert_allclose(J_hand, J_reg, atol=1e-12)


def test_a_held_chain_skips_the_regressor_not_the_placements(arm):
    """A model that holds its chain (the classic model: placements alone fitted) gives the
    same residuals and, over every column but the chain's, the same Jacobian (the chain's
    columns zero: no kinematic regressor computed); a solve may not free the chain."""
    from pincal.identify.fine import solve
    from pincal.options import FitOptions

    spec, kin = arm
    camera_T_base, tool_T_board, intr, pts = rig(kin)
    pm = ParameterMap(kin.joint_names, intrinsics=True)
    full = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    held = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    held.chain_held = True
    obs = CornerObservations.full_board(_configurations(kin, 7), pts)
    x = np.random.default_rng(11).normal(0, 0.02, pm.size)
    uv, J = full.evaluate(x, obs)
    uv_h, J_h = held.evaluate(x, obs)
    np.testing.assert_array_equal(uv_h, uv)
    chain = np.arange(pm.joint_slice.stop)
    assert not np.any(J_h[:, chain])
    np.testing.assert_array_equal(J_h[:, pm.joint_slice.stop:], J[:, pm.joint_slice.stop:])
    obs = CornerObservations.full_board(_configurations(kin, 7), pts, uv)
    with pytest.raises(ValueError, match="holds its chain"):
        solve(held, obs, x, chain[:3], FitOptions())


SESSION_OF_IMAGE = np.array([0, 1, 2, 0, 1, 2, 2, 1, 0])
"""Nine images over three sessions, interleaved."""


def _session_rig(kin, mount, rng):
    """(sensor, target, joint values (9, n)) of a rig of either mount for three sessions."""
    if mount == "eye-in-hand":
        S, G = _eye_in_hand_rig(kin, rng)
        return S, G, np.vstack([np.zeros(kin.n), rng.uniform(-0.05, 0.05, (8, kin.n))])
    S, G, _, _ = rig(kin)
    return S, G, _configurations(kin, 9)[:9]


def _sessions_model(kin, pm, S, G, intr, q, pts, rng):
    """(model, observations, x): the three sessions' placements moved apart, the images'
    sessions :data:`SESSION_OF_IMAGE`, x a random vector with every block non-zero."""
    from pincal.model.chain import exp6

    moves = [exp6(rng.normal(0, 0.01, 6)) for _ in range(3)]
    model = CornerModel(kin, pm, np.array([S @ m for m in moves]),
                        np.array([G @ m for m in moves[::-1]]), intr)
    base = CornerObservations.full_board(q, pts)
    obs = CornerObservations(base.joint_values, base.image_index, base.board_points,
                             session=SESSION_OF_IMAGE)
    return model, obs, rng.normal(0, 0.01, pm.size)


def _against_numeric(spec, model, obs, x):
    """The analytic Jacobian at x, asserted against central differences; returns it."""
    pm = model.parameters
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    err = np.abs(J - num) - RTOL * np.abs(num)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < ATOL, f"{spec.name}: {pm.names[worst[1]]}: {J[worst]} vs {num[worst]}"
    return J


def _compression_keeps_the_normals(model, obs, x, rng):
    """On noisy pixels of the model at x: the compression's sum of squares and normal matrix
    are the full problem's."""
    pixels = model.predict(x, obs) + rng.normal(0, 0.3, (len(obs.board_points), 2))
    noisy = CornerObservations(obs.joint_values, obs.image_index, obs.board_points, pixels,
                               obs.session)
    r, J = model.residual_jacobian(x, noisy)
    r_c, J_c, rr = model.compressed(x, noisy, np.arange(model.parameters.size))
    np.testing.assert_allclose(rr, r @ r, rtol=1e-10)
    np.testing.assert_allclose(J_c.T @ J_c, J.T @ J, rtol=1e-8, atol=1e-6 * np.abs(J.T @ J).max())


@pytest.mark.parametrize("mount", ["eye-to-hand", "eye-in-hand"])
def test_session_jacobian(arm, mount):
    """Three sessions (a sensor and a target block each, the chain shared): corners of both
    mounts, every image through its own session's blocks, against finite differences; the
    compression gives the same normal matrix."""
    spec, kin = arm
    rng = np.random.default_rng(41)
    _, _, intr, pts = rig(kin)
    S, G, q = _session_rig(kin, mount, rng)
    pm = ParameterMap(kin.joint_names, intrinsics=True, mount=mount, sessions=("a", "b", "c"))
    assert pm.sensors[1] == pm.sensor.split("@")[0] + "@b" and pm.size == 6 * kin.n + 36 + 9
    model, obs, x = _sessions_model(kin, pm, S, G, intr, q, pts, rng)
    session = SESSION_OF_IMAGE
    J = _against_numeric(spec, model, obs, x)
    # an image's pixels depend on its own session's blocks alone
    for k, (s_nm, t_nm) in enumerate(zip(pm.sensors, pm.targets, strict=True)):
        rows = np.repeat(session != k, len(pts) * 2)
        assert np.all(J[rows][:, pm.slice(s_nm)] == 0) and np.all(J[rows][:, pm.slice(t_nm)] == 0)
        assert np.abs(J[~rows][:, pm.slice(s_nm)]).max() > 1.0
    # one session's blocks at a moved vector: session 1 of a one-session model is the same
    one = CornerModel(kin, ParameterMap(kin.joint_names, intrinsics=True, mount=mount),
                      model.sensor_ref[1], model.target_ref[1], intr)
    x1 = np.r_[x[pm.joint_slice], x[pm.slice(pm.sensors[1])], x[pm.slice(pm.targets[1])],
               x[pm.slice("intrinsics")]]
    sel = session == 1
    only = CornerObservations.full_board(q[sel], pts)
    np.testing.assert_allclose(one.predict(x1, only), model.predict(x, obs).reshape(
        len(q), len(pts), 2)[sel].reshape(-1, 2), atol=1e-9)
    _compression_keeps_the_normals(model, obs, x, rng)


@pytest.mark.parametrize("mount", ["eye-to-hand", "eye-in-hand"])
def test_per_session_joint_jacobian(arm, mount):
    """--per-session: two joints with blocks of their own in the two earlier of three sessions
    (one joint whole, one its rotation about z alone), against finite differences; a session's
    rows depend on its own blocks alone, the last session's on none (its kinematics are the
    joints' own blocks), and the compression keeps the normal matrix."""
    spec, kin = arm
    rng = np.random.default_rng(43)
    _, _, intr, pts = rig(kin)
    S, G, q = _session_rig(kin, mount, rng)
    j1, j2 = kin.joint_names[1], kin.joint_names[-1]
    pm = ParameterMap(kin.joint_names, mount=mount, sessions=("a", "b", "c"),
                      per_session={j1: ("tx", "ty", "tz", "rx", "ry", "rz"), j2: ("rz",)})
    assert [b[3] for b in pm.session_blocks] == [f"{j1}@a", f"{j2}@a", f"{j1}@b", f"{j2}@b"]
    assert pm.size == 6 * kin.n + 36 + 2 * 7
    model, obs, x = _sessions_model(kin, pm, S, G, intr, q, pts, rng)
    session = SESSION_OF_IMAGE
    J = _against_numeric(spec, model, obs, x)
    for k, _j, _c, name in pm.session_blocks:
        mine = np.repeat(session == k, len(pts) * 2)
        assert np.all(J[~mine][:, pm.slice(name)] == 0)
        assert np.abs(J[mine][:, pm.slice(name)]).max() > 1e-3
    # session a's pixels are a one-session model's at the joints' blocks plus a's own
    one = CornerModel(kin, ParameterMap(kin.joint_names, mount=mount), model.sensor_ref[0],
                      model.target_ref[0], intr)
    x1 = np.r_[pm.joint_corrections(x, 0).ravel(), x[pm.slice(pm.sensors[0])],
               x[pm.slice(pm.targets[0])]]
    assert not np.allclose(pm.joint_corrections(x, 0), pm.joint_corrections(x))
    np.testing.assert_array_equal(pm.joint_corrections(x, 2), pm.joint_corrections(x))
    sel = session == 0
    np.testing.assert_allclose(one.predict(x1, CornerObservations.full_board(q[sel], pts)),
                               model.predict(x, obs).reshape(len(q), len(pts), 2)[sel]
                               .reshape(-1, 2), atol=1e-9)
    _compression_keeps_the_normals(model, obs, x, rng)


@pytest.mark.parametrize("mount", ["eye-to-hand", "eye-in-hand"])
def test_non_geometric_term_jacobian(arm, mount):
    """--model full's terms (compliance from the URDF's inertias or from unit weights, and
    harmonics on the first three joints) against finite differences, at a vector where every
    block is non-zero; the compression keeps the normal matrix."""
    from pincal.model.terms import term_set

    spec, kin = arm
    rng = np.random.default_rng(51)
    _, _, intr, pts = rig(kin)
    if mount == "eye-in-hand":
        S, G = _eye_in_hand_rig(kin, rng)
        q = np.vstack([np.zeros(kin.n), rng.uniform(-0.2, 0.2, (6, kin.n))])
    else:
        S, G, _, _ = rig(kin)
        q = _configurations(kin, 5)[:7]
    terms = term_set(kin, q, "full")
    kinds = {t.kind for t in terms.terms}
    # every axis vertical (the SCARA; the gantry's one revolute joint): gravity has no torque
    # about them, and a compliance that does not vary is left out: harmonics only
    vertical = spec.name in ("scara4", "gantry4")
    assert "sin2" in kinds and ("compliance" in kinds) != vertical, terms
    pm = ParameterMap(kin.joint_names, intrinsics=True, mount=mount, terms=terms)
    model = CornerModel(kin, pm, S, G, intr)
    obs = CornerObservations.full_board(q, pts)
    x = rng.normal(0, 0.01, pm.size)
    x[pm.term_slice] = rng.normal(0, 0.02, len(terms))
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    err = np.abs(J - num) - RTOL * np.abs(num)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < ATOL, f"{spec.name}: {pm.names[worst[1]]}: {J[worst]} vs {num[worst]}"
    assert np.abs(J[:, pm.term_slice]).max() > 1.0
    # a term's coefficient is a change of its joint's value by theta phi(q)
    k = next(i for i, t in enumerate(terms.terms) if t.kind == "sin1")
    t = terms.terms[k]
    x1 = np.zeros(pm.size)
    x1[pm.term_slice.start + k] = 0.01
    q2 = q.copy()
    q2[:, t.joint] += 0.01 * np.sin(q[:, t.joint])
    np.testing.assert_allclose(model.predict(x1, obs), model.predict(np.zeros(pm.size),
                               CornerObservations.full_board(q2, pts)), atol=1e-9)


@pytest.mark.parametrize("robot_name, sensor", [("g1", "d435_link"), ("g1", None),
                                                ("cell8", "flange")])
def test_tree_jacobian(robot_name, sensor):
    """A tree (docs/spec.md 1f): each image sees one of several targets through the sensor's
    own path (carried by a frame of the tree, or fixed); the joints both paths share cancel
    (the G1's waist under its torso camera). Against finite differences at a vector with every
    block non-zero, and the compression keeps the normal matrix."""
    from pincal.inputs.robots import robot
    from pincal.model.camera import Intrinsics
    from pincal.simulate.tree import TreeRig, TreeSimulation

    spec = robot(robot_name)
    preset = spec.tree
    sim = TreeSimulation(targets=preset.targets, sensor_frame=sensor, seed=3, home=preset.home)
    rng = np.random.default_rng(61)
    tree_rig = TreeRig(spec.urdf, sim, rng)
    kin, tree = tree_rig.nominal, tree_rig.tree
    pm = ParameterMap(kin.joint_names, intrinsics=True, tree=tree)
    assert pm.size == 6 * kin.n + 6 * (1 + len(tree.targets)) + 9
    intr = Intrinsics(np.array(sim.K), np.array(sim.dist), sim.image_size)
    model = CornerModel(kin, pm, tree_rig.sensor, np.array(tree_rig.targets), intr)
    q = tree_rig.home + rng.uniform(-0.05, 0.05, (8, kin.n))
    pts = tree_rig.boards[0].object_points()
    base = CornerObservations.full_board(q, pts)
    target = np.arange(len(q)) % len(tree.targets)
    obs = CornerObservations(base.joint_values, base.image_index, base.board_points,
                             target=target)
    x = rng.normal(0, 0.01, pm.size)
    x[pm.slice("intrinsics")] = rng.normal(0, 0.5, 9) * np.r_[1, 1, 1, 1, 1e-3, 1e-3, 1e-4,
                                                               1e-4, 1e-4]
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    err = np.abs(J - num) - RTOL * np.abs(num)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < ATOL, f"{robot_name}: {pm.names[worst[1]]}: {J[worst]} vs {num[worst]}"
    # an image depends on its own target's block only, and on no joint both paths share
    for k in range(len(tree.targets)):
        rows = np.repeat(target != k, len(pts) * 2)
        assert np.all(J[rows][:, pm.slice(pm.targets[k])] == 0)
    if sensor is not None:  # the joints that move the sensor and every target alike
        shared = kin.supports(sensor) & np.all([kin.supports(t.frame) for t in tree.targets],
                                               axis=0)
        assert shared.any() == (robot_name == "g1")
        for j in np.flatnonzero(shared):
            assert np.all(J[:, 6 * j:6 * j + 6] == 0), kin.joint_names[j]
    assert np.abs(J[:, pm.slice(pm.sensor)]).max() > 1.0
    pixels = model.predict(x, obs) + rng.normal(0, 0.3, (len(base.board_points), 2))
    noisy = CornerObservations(base.joint_values, base.image_index, base.board_points, pixels,
                               target=target)
    r, J = model.residual_jacobian(x, noisy)
    r_c, J_c, rr = model.compressed(x, noisy, np.arange(pm.size))
    np.testing.assert_allclose(rr, r @ r, rtol=1e-10)
    np.testing.assert_allclose(J_c.T @ J_c, J.T @ J, rtol=1e-8, atol=1e-6 * np.abs(J.T @ J).max())


@pytest.mark.parametrize("robot_name, sensor, point_masses", [
    ("g1", "d435_link", False), ("g1", None, False), ("g1", None, True),
    ("baxter", None, True), ("panda", None, False)])
def test_lateral_compliance_jacobian(robot_name, sensor, point_masses):
    """``--model lateral``'s terms (each joint's compliance and its bending across its axis,
    from the URDF's inertias or from a unit weight per segment) on a tree with its camera
    carried or fixed, and on one chain, against finite differences at a vector where every
    block is non-zero; a lateral coefficient moves no joint value: it turns the frames its
    joint carries by exp(theta phi Ad(root_T_j) (0, b))."""
    from pincal.inputs.robots import robot
    from pincal.model.camera import Intrinsics
    from pincal.model.chain import KinematicModel, exp6
    from pincal.model.terms import LATERAL, default_weights, lateral_axes, term_set
    from pincal.simulate.tree import TreeRig, TreeSimulation

    spec = robot(robot_name)
    rng = np.random.default_rng(71)
    if spec.tree is not None:
        preset = spec.tree
        sim = TreeSimulation(targets=preset.targets, sensor_frame=sensor, seed=3,
                             home=preset.home)
        tree_rig = TreeRig(spec.urdf, sim, rng)
        kin, tree = tree_rig.nominal, tree_rig.tree
        S, G = tree_rig.sensor, np.array(tree_rig.targets)
        intr = Intrinsics(np.array(sim.K), np.array(sim.dist), sim.image_size)
        q = tree_rig.home + rng.uniform(-0.1, 0.1, (6, kin.n))
        pts = tree_rig.boards[0].object_points()
    else:
        kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
        tree = None
        S, G, intr, pts = rig(kin)
        q = _configurations(kin, 5)[:6]
    weights = default_weights(kin, q) if point_masses else None
    terms = term_set(kin, q, "lateral", weights=weights)
    assert sum(t.kind in LATERAL for t in terms.terms) >= 4, terms
    pm = ParameterMap(kin.joint_names, intrinsics=True, tree=tree, terms=terms)
    model = CornerModel(kin, pm, S, G, intr)
    base = CornerObservations.full_board(q, pts)
    target = None if tree is None else np.arange(len(q)) % len(tree.targets)
    obs = CornerObservations(base.joint_values, base.image_index, base.board_points,
                             target=target)
    x = rng.normal(0, 0.005, pm.size)
    scale = np.asarray(terms.scales)
    x[pm.term_slice] = rng.normal(0, 2e-3, len(terms)) / scale  # up to a few mrad a joint
    _, J = model.evaluate(x, obs)
    num = _numeric_jacobian(lambda v: model.predict(v, obs).ravel(), x)
    err = np.abs(J - num) - RTOL * np.abs(num)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < ATOL, f"{robot_name}: {pm.names[worst[1]]}: {J[worst]} vs {num[worst]}"
    lat = [pm.term_slice.start + k for k, t in enumerate(terms.terms) if t.kind in LATERAL]
    assert np.abs(J[:, lat]).max() > 1.0
    # one lateral coefficient alone: the frames its joint carries turn about b at the joint
    k = next(i for i, t in enumerate(terms.terms) if t.kind in LATERAL
             and (tree is None or kin.supports(tree.targets[0].frame)[t.joint]))
    t = terms.terms[k]
    theta = np.zeros(len(terms))
    theta[k] = 1e-3 / scale[k]
    frame = kin.tool_frame if tree is None else tree.targets[0].frame
    E, _ = terms.lateral(kin, q, theta, frame)
    phi = terms.basis(kin, q)[:, k]
    T = kin.joint_frames_at(q)[:, t.joint]
    b = lateral_axes(kin)[t.joint, LATERAL.index(t.kind)]
    for i in range(len(q)):
        turn = T[i] @ exp6(np.r_[0, 0, 0, b * theta[k] * phi[i]]) @ np.linalg.inv(T[i])
        np.testing.assert_allclose(E[i], turn, atol=1e-12)
