"""Rough identification: circles (Eqs. 7-10), the paper's Table 4, sweeps, axes, rough model."""

import numpy as np
import pytest

import pincal
from conftest import load_truth
from pincal.identify.rough import find_sweeps, fit_circle, line_errors

# The paper's Table 2: plane (A, B, C, D), centre (x0, y0, z0) [mm] and radius per joint
TABLE2 = np.array([
    [0.0040, 0.9965, -0.0839, -53.8488, -220.2609, 125.321, 836.3645, 164.4061],
    [-0.9998, 0.0002, -0.0218, -38.5675, -58.5129, -731.9035, 910.7761, 860.2693],
    [0.0021, 0.9963, -0.0858, -52.0788, -137.3635, 124.6159, 836.5622, 210.1419],
    [-0.9990, -0.0003, -0.0439, -20.7657, -59.4907, -381.7239, 882.7216, 509.2803],
    [0.0028, 0.9957, -0.0926, -46.6289, -42.5822, 124.3529, 832.3475, 20.343],
    [-0.9998, -0.0037, -0.0185, -40.9403, -56.382, -86.6378, 852.2257, 212.7928],
    [-0.0111, 0.9971, -0.0749, -62.0452, -108.7059, 123.8482, 836.7923, 55.4436]])
# Table 4 "measurements": alpha [rad], a [mm], d [mm] (d of joint 1 not measured)
TABLE4_ALPHA = [1.5728, 1.5709, 1.5695, 1.5698, 1.5755, 1.5620]
TABLE4_A = [1.3351, 1.3064, 0.9211, 3.9728, 0.5037, 1.3065]
TABLE4_D = [np.nan, 84.01928, 350.9939, 94.80308, 299.0269, 62.96186]


def _arc(center, normal, radius, angles):
    n = normal / np.linalg.norm(normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return center + radius * (np.outer(np.cos(angles), e1) + np.outer(np.sin(angles), e2))


def test_table4_from_table2(capsys):
    rows = pincal.dh_from_axes(TABLE2[:, 4:7], TABLE2[:, 0:3])
    # alpha and a to the table's rounding: Table 2's normals have 4 decimals (~1e-4 rad), which
    # moves alpha by ~1e-4 rad and a common perpendicular by up to ~0.05 mm over ~800 mm
    np.testing.assert_allclose(rows[:, 0], TABLE4_ALPHA, atol=2e-4)
    np.testing.assert_allclose(rows[:, 1], TABLE4_A, atol=0.05)
    with capsys.disabled():
        print("\nTable 4 d [mm]: joint, pincal from Table 2, paper")
        for i in range(1, 6):
            print(f"  {i + 1}: {abs(rows[i, 2]):9.3f}  {TABLE4_D[i]:9.3f}")
    # d is not pinned down by four-decimal normals closer than a few mm
    np.testing.assert_allclose(np.abs(rows[1:, 2]), TABLE4_D[1:], atol=3.0)


def test_fit_circle_exact_on_exact_arcs():
    rng = np.random.default_rng(0)
    for _ in range(10):
        c = rng.normal(0, 0.5, 3)
        n = rng.normal(0, 1, 3)
        n /= np.linalg.norm(n)
        r = rng.uniform(0.02, 0.9)
        a0 = rng.uniform(-np.pi, np.pi)
        P = _arc(c, n, r, np.linspace(a0, a0 + np.pi / 2, 10))
        f = fit_circle(P)
        np.testing.assert_allclose(f.center, c, atol=1e-9)
        np.testing.assert_allclose(f.normal, n, atol=1e-9)  # right-handed for increasing angle
        assert abs(f.radius - r) < 1e-9 and f.m_p < 1e-9 and f.m_c < 1e-9 and f.d_cp < 1e-9
        # reversed order: the normal flips
        np.testing.assert_allclose(fit_circle(P[::-1]).normal, -n, atol=1e-9)


def test_fit_circle_indices_on_noisy_arcs():
    rng = np.random.default_rng(1)
    c, n, r = np.array([0.1, -0.2, 0.9]), np.array([0.0, 1.0, 0.1]), 0.3
    P = _arc(c, n, r, np.linspace(-0.8, 0.8, 10)) + rng.normal(0, 1e-4, (10, 3))
    f = fit_circle(P)
    # Eqs. 8-10 from the fitted plane and circle
    A, B, C, D = f.plane
    dist = np.abs(P @ np.array([A, B, C]) + D)
    assert f.d_cp == pytest.approx(abs(f.center @ np.array([A, B, C]) + D), abs=1e-12)
    assert f.m_p == pytest.approx(np.sqrt(np.mean(dist ** 2)), rel=1e-9)
    assert f.m_c == pytest.approx(
        np.sqrt(np.mean((np.linalg.norm(P - f.center, axis=1) - f.radius) ** 2)), rel=1e-9)
    assert 2e-5 < f.m_p < 2e-4 and 2e-5 < f.m_c < 3e-4
    assert np.linalg.norm(f.center - c) < 2e-3 and abs(f.radius - r) < 2e-3


def test_fit_circle_refuses_lines():
    with pytest.raises(ValueError):
        fit_circle(np.outer(np.arange(5.0), [1.0, 2.0, 3.0]))


def test_sweeps_from_joint_readings():
    home = np.array([0.1, -0.2, 0.3])
    rows = []
    for j in range(3):
        for a in np.linspace(-0.5, 0.5, 4 if j < 2 else 2):
            q = home.copy()
            q[j] += a
            rows.append(q)
    rows.append(home + [0.3, 0.2, -0.1])  # a random pose
    rows.append(home.copy())
    s = find_sweeps(np.array(rows))
    np.testing.assert_allclose(s.home, home)
    assert [len(s.groups[j]) for j in range(3)] == [4, 4, 2]
    assert s.others == (10,) and s.at_home == (11,)


def test_rough_axes_match_truth(sim_offset7, fit_offset7):
    fo, rep, _ = fit_offset7
    t, actual, camera_T_base, *_ = load_truth(sim_offset7)
    pts, dirs = actual.joint_axes(fo.rough.sweeps.home)
    pts = pts @ camera_T_base[:3, :3].T + camera_T_base[:3, 3]
    dirs = dirs @ camera_T_base[:3, :3].T
    for j, a in enumerate(fo.rough.axes):
        assert a is not None
        ang, dist = line_errors(pts[j], dirs[j], a.point, a.direction)
        assert ang < 2e-3 and dist < 2e-3, (a.joint, ang, dist)
        assert dirs[j] @ a.direction > 0.99  # oriented like the URDF axis


def test_rough_model_beats_nominal(fit_offset7):
    _, rep, _ = fit_offset7
    r = rep["residuals_px"]
    assert r["rms_rough"] < r["rms_before"]
    assert r["rms_after"] < r["rms_rough"]


def test_joint_with_too_few_sweep_images_gets_a_message(fit_offset7):
    from pincal.identify.rough import measure_axes, rough_records

    fo, *_ = fit_offset7
    records, board = rough_records(fo.observations)
    for i in fo.rough.sweeps.groups[3][2:]:
        records[i] = None  # only two images of joint 4's sweep left
    Q = fo.observations.joint_values(fo.kin)
    axes, problems = measure_axes(fo.kin, fo.rough.sweeps, Q, records, board)
    assert axes[3] is None and axes[2] is not None
    assert any("joint4" in p and "at least 3" in p for p in problems)


def test_rough_axes_jacobian_matches_finite_differences(fit_offset7):
    """The rough model's analytic Jacobian (joint corrections and the camera twist) against
    central differences, at a point away from zero."""
    from pincal.identify.rough import axes_residuals
    from pincal.model.geometry import look_at

    fo, _, _ = fit_offset7
    kin = fo.kin
    meas = [(j, a) for j, a in enumerate(fo.rough.axes) if a is not None]
    C0 = look_at(np.array([0.3, -1.2, 0.8]), np.zeros(3))
    prior = np.tile(np.r_[np.full(3, 100.0), np.full(3, 20.0)], kin.n)
    z = np.random.default_rng(4).normal(0, [1e-3] * 3 + [3e-3] * 3, (kin.n + 1, 6)).ravel()
    r, J = axes_residuals(kin, meas, fo.rough.sweeps.home, C0, prior, z, jacobian=True)
    h = 1e-6
    num = np.column_stack([
        (axes_residuals(kin, meas, fo.rough.sweeps.home, C0, prior, z + h * e)[0]
         - axes_residuals(kin, meas, fo.rough.sweeps.home, C0, prior, z - h * e)[0]) / (2 * h)
        for e in np.eye(len(z))])
    assert np.allclose(r, axes_residuals(kin, meas, fo.rough.sweeps.home, C0, prior, z)[0])
    scale = np.abs(num).max()
    assert np.abs(J - num).max() < 1e-6 * scale, np.abs(J - num).max() / scale


def test_a_scara_start_keeps_the_camera_near(tmp_path, capsys):
    """All axes vertical (scara4, eye-in-hand, measured poses): the axes do not see the
    camera's offset along them, and the rough solve must not wander up that axis (it had put
    the camera 4900 km up and the board as far down, and the classic fit from there diverged to
    2.5 m). The weak prior on the camera twist keeps the start near: the classic fit at the
    nominal model's millimetres."""
    import json

    from pincal.cli import main
    from pincal.inputs.robots import robot
    from pincal.simulate.rig import SimulationOptions, simulate

    spec = robot("scara4")
    simulate(spec.urdf, tmp_path / "sim", SimulationOptions(
        seed=0, tool_frame=spec.tool_frame, n_random=30, n_heldout=2, mount="eye-in-hand",
        observations="poses"))
    code = main(["fit", "scara4", str(tmp_path / "sim" / "captures"), "-o", str(tmp_path / "f")])
    capsys.readouterr()
    rep = json.loads((tmp_path / "f" / "report.json").read_text())
    assert code in (0, 3) and rep["start"]["used"] == "sweeps"
    assert rep["errors"]["before"]["position_mm"]["rms"] < 5.0  # 2517 mm before the prior
    assert rep["errors"]["rough"]["position_mm"]["rms"] < 5.0
    # the board's height along the common axis, which no row sees, is the start's: near the
    # base (the lines' near meeting point had put it 15 m up), and from there the final solve
    # settles in a few evaluations (it had taken 20; a rendered rig's, 200 and unsettled)
    assert abs(rep["base_T_board"][2][3]) < 1.0, rep["base_T_board"]
    final = rep["convergence"]["solves"][-1]
    assert final[0] == "final" and final[1] <= 6 and "step_tol" in final[2], final


def test_parallel_axes_are_turned_into_place_about_their_common_direction():
    """Kabsch on parallel axis directions leaves the turn about them open: the rough start
    takes it from the axis lines' positions across them (2-D Procrustes), the URDF's axes
    saying they are parallel (not the measured ones, which scatter); axes that are not
    parallel in the URDF keep Kabsch's rotation."""
    from types import SimpleNamespace

    from pincal.identify.rough import _turn_about_common_axis, common_axis

    p_nom = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.1], [0.7, 0.1, 0.1], [0.7, 0.1, 0.3]])
    u_nom = np.tile([0.0, 0.0, 1.0], (4, 1))
    phi = 1.9  # the measured frame: p_nom turned by phi about z, shifted; axis 3 noisy
    R = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    t = np.array([0.2, -0.3, 5.0])
    tilt = np.array([0.0, 0.04, 1.0]) / np.linalg.norm([0.0, 0.04, 1.0])
    meas = [(j, SimpleNamespace(point=R @ p_nom[j] + t, direction=d, point_std=1e-4))
            for j, d in ((0, u_nom[0]), (1, u_nom[1]), (3, tilt))]
    meas.append((2, SimpleNamespace(point=np.zeros(3), direction=-u_nom[2],
                                    point_std=np.inf)))  # a prismatic travel, downward
    d = common_axis(meas, u_nom)
    assert d is not None and np.arccos(d[2]) < 0.02
    turned = _turn_about_common_axis(np.eye(3), p_nom, meas, d)
    assert np.abs(turned - R).max() < 0.02, turned
    bent = u_nom.copy()
    bent[1] = [0.0, 1.0, 0.0]  # an arm's shoulder: not parallel
    assert common_axis(meas, bent) is None


def test_a_prismatic_sweep_gives_its_direction_of_travel():
    """Corners moving on straight lines against the readings (a prismatic joint's sweep, with
    0.02 mm of noise): the direction of travel within 1 mrad, in the readings' sense, with an
    infinite point std (a travel has no position)."""
    from pincal.identify.rough import measure_direction

    rng = np.random.default_rng(4)
    u = np.array([0.3, -0.2, 0.93])
    u /= np.linalg.norm(u)
    q = np.linspace(0.0, 0.1, 8)
    tracks = {k: p0 + np.outer(q, u) + rng.normal(0, 2e-5, (len(q), 3))
              for k, p0 in enumerate(rng.uniform(-0.2, 0.2, (20, 3)))}
    a = measure_direction("slide", tracks, q, list(range(len(q))))
    assert a.kind == "prismatic" and not np.isfinite(a.point_std)
    assert np.arccos(np.clip(a.direction @ u, -1, 1)) < 1e-3
    assert 0 < a.direction_std < 1e-2 and abs(a.angle_span - 0.1) < 1e-12
