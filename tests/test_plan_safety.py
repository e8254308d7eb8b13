"""plan proposes only runnable poses: on the Panda of example-robot-data with its SRDF and a cell
of two boxes (a pillar beside the arm, a shelf above it), every pose is within the limits, free
of self-collision and clear of the cell by the clearance (checked here independently, with
Pinocchio and coal distances on the collision meshes), the simulator finds the board in each,
and they are ordered for short joint travel; the line-of-sight test sees a link in the way."""

import csv
import json

import coal
import numpy as np
import pinocchio as pin
import pytest
import yaml

from pincal.body.collision import check_pose, line_of_sight, package_dirs
from pincal.commands.fit import fit
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import example_robot_data_dir, robot
from pincal.model.chain import KinematicModel
from pincal.observe.record import observe
from pincal.options import PlanOptions
from pincal.plan.poses import load_rig, order_by_travel, plan, root_T_camera, safety_model, travel
from pincal.simulate.rig import SimulationOptions, build_rig, simulate

SPEC = robot("panda")
SRDF = example_robot_data_dir() / "panda_description" / "srdf" / "panda.srdf"
CELL = [{"box": [0.12, 0.12, 1.6], "at": [0.3, -0.5, 0.8]},   # a pillar beside the arm
        {"box": [0.8, 0.8, 0.03], "at": [0.3, 0.0, 1.05]}]    # a shelf above it
CLEARANCE = 0.03


def sim_options(**kw):
    return SimulationOptions(seed=4, tool_frame=SPEC.tool_frame, sweep_count=5, n_heldout=0,
                             n_intrinsics=8, **kw)


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A Panda rig (rendered, fitted), its capture.yaml with the cell, and 10 planned poses."""
    root = tmp_path_factory.mktemp("panda_cell")
    simulate(SPEC.urdf, root / "sim", sim_options())
    rep = fit(SPEC.urdf, root / "sim" / "captures", root / "fit")
    assert rep["verdict"]["ok"]
    cap_yaml = root / "sim" / "captures" / "capture.yaml"
    doc = yaml.safe_load(cap_yaml.read_text())
    doc.update(workcell=CELL, clearance=CLEARANCE)
    cap_yaml.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = root / "planned.csv"
    s = plan(SPEC.urdf, cap_yaml, root / "fit" / "report.json", out,
             PlanOptions(n=10, candidates=800, seed=0), srdf=SRDF)
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    Q = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    return root, cap_yaml, s, Q


def _independent_model():
    model, geom = pin.buildModelsFromUrdf(str(SPEC.urdf), package_dirs(),
                                          geometry_types=[pin.GeometryType.COLLISION])[:2]
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, str(SRDF))
    return model, geom


def test_every_planned_pose_is_runnable(planned):
    _, _, s, Q = planned
    assert Q.shape == (10, 7)
    kin = KinematicModel.from_urdf(SPEC.urdf, SPEC.tool_frame)
    lo, hi = kin.limits()
    assert np.all(Q >= lo) and np.all(Q <= hi)
    # the cell mattered: some candidates were turned down for it, and for self-collision
    assert s["rejected"]["work cell"] > 0 and s["rejected"]["self-collision"] > 0
    model, geom = _independent_model()
    data, gdata = model.createData(), pin.GeometryData(geom)
    boxes = [(coal.Box(*c["box"]), coal.Transform3s(np.eye(3), np.array(c["at"], float)))
             for c in CELL]
    moving = [k for k, g in enumerate(geom.geometryObjects) if g.parentJoint != 0]
    for q_chain in Q:
        q = pin.neutral(model)
        for name, v in zip(kin.joint_names, q_chain, strict=True):
            q[model.joints[model.getJointId(name)].idx_q] = v
        pin.computeDistances(model, data, geom, gdata, q)
        self_d = min(r.min_distance for r in gdata.distanceResults)
        assert self_d > 0.0, self_d
        for k in moving:
            g, M = geom.geometryObjects[k], gdata.oMg[k]
            for shape, T in boxes:
                res = coal.DistanceResult()
                d = coal.distance(g.geometry, coal.Transform3s(M.rotation, M.translation),
                                  shape, T, coal.DistanceRequest(), res)
                assert d >= CLEARANCE - 1e-6, (g.name, d)


def test_the_simulator_finds_the_board_in_every_planned_pose(planned, tmp_path):
    root, _, _, Q = planned
    truth = json.loads((root / "sim" / "truth" / "truth.json").read_text())
    opts = sim_options(extra_poses=str(root / "planned.csv"))
    kin = KinematicModel.from_urdf(SPEC.urdf, SPEC.tool_frame)
    rig = build_rig(kin, opts, np.random.default_rng(opts.seed))
    np.testing.assert_allclose(rig.sensor, truth["camera_T_base"], atol=1e-12)  # the same rig
    simulate(SPEC.urdf, tmp_path / "rendered", opts)
    cap = read_capture(tmp_path / "rendered" / "captures")
    planned_names = [n for n in cap.images if n.startswith("plan_")]
    assert len(planned_names) == len(Q)
    found = {r.image: len(r.ids) for r in observe(cap).images if r.found}
    assert all(found.get(n) == opts.board.n_corners for n in planned_names), found


def test_planned_poses_are_ordered_for_short_travel(planned):
    root, _, s, Q = planned
    with open(root / "sim" / "captures" / "joints.csv", newline="") as fh:
        last = np.array([float(v) for v in list(csv.reader(fh))[-1][1:]])  # the last captured
    assert s["travel_rad"] == pytest.approx(travel(Q, last))
    assert s["travel_rad"] <= s["travel_unordered_rad"] + 1e-12


def test_order_by_travel_beats_the_given_order():
    rng = np.random.default_rng(3)
    Q = rng.uniform(-2, 2, (9, 4))
    start = np.zeros(4)
    order = order_by_travel(Q, start)
    assert sorted(order) == list(range(9))
    assert travel(Q[order], start) < travel(Q, start)


def test_line_of_sight_sees_a_link_in_the_way(planned):
    root, cap_yaml, _, Q = planned
    rig = load_rig(SPEC.urdf, cap_yaml, root / "fit" / "report.json")
    sm = safety_model(rig, SPEC.urdf, CLEARANCE, SRDF)
    q = Q[0]
    assert not check_pose(sm, q).reason
    T = root_T_camera(rig, q) @ rig.camera_T_board(q[None])[0]
    b = rig.board
    corners = b.object_points(np.array([0, b.cols - 1, b.n_corners - 1, b.n_corners - b.cols]))
    pts = corners @ T[:3, :3].T + T[:3, 3]
    C = root_T_camera(rig, q)
    assert line_of_sight(sm, q, C, pts) == ""  # the planned view is clear
    # a camera looking at the board past the elbow: the board centre, the elbow, the camera in
    # a line (the elbow's geometry then lies inside the viewing pyramid)
    elbow = rig.kin.joint_frames(q)[3, :3, 3]
    centre = pts.mean(axis=0)
    behind = np.eye(4)
    behind[:3, 3] = centre + 3.0 * (elbow - centre)
    assert line_of_sight(sm, q, behind, pts).startswith("panda_link")


def test_the_minimum_square_size_is_the_detectors():
    """A 9x6 board whose smallest square is min_square_px in the image is found at any tilt
    plan accepts; at two thirds of it, it is lost: the limit is the detector's."""
    from benchmarking import KINECT_INTRINSICS
    from pincal.board import BoardSpec
    from pincal.model.chain import exp6
    from pincal.plan.visibility import square_px
    from pincal.vision.detect import detect
    from pincal.vision.render import Look, UndistortionTable, render

    board = BoardSpec("chessboard", 9, 6, 0.03)
    table = UndistortionTable(KINECT_INTRINSICS, (1920, 1080))
    limit = PlanOptions().min_square_px
    rng = np.random.default_rng(7)

    def at_size(px, tilt):
        T = exp6(np.array([0, 0, 0, *tilt, rng.uniform(-0.5, 0.5)]))
        T[:3, 3] = [rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), 1.0]
        T[:3, 3] -= T[:3, :3] @ board.centre()
        for _ in range(6):  # scale the depth until the smallest square is px wide
            T[:3, 3] *= square_px(T, board, KINECT_INTRINSICS) / px
        return T

    for tilt in ([0.0, 0.0], [0.5, 0.0], [0.0, -0.6], [0.4, 0.4]):
        T = at_size(limit, tilt)
        assert abs(square_px(T, board, KINECT_INTRINSICS) - limit) < 0.05
        img = render(T, board, KINECT_INTRINSICS, table, Look(), rng)
        assert detect(img, board).found, tilt
    lost = sum(not detect(render(at_size(limit * 2 / 3, [0.2, 0.1]), board, KINECT_INTRINSICS,
                                 table, Look(), rng), board).found for _ in range(3))
    assert lost >= 2


def test_link_meshes_follow_the_calibrated_placements():
    """The 3-D view's bodies: a joint's corrected placement moves every link after it, and
    only those, by the correction (the same exp as calibrated.urdf)."""
    from pincal.body.collision import link_meshes

    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    q = np.random.default_rng(1).uniform(-1, 1, kin.n)
    corr = np.zeros((kin.n, 6))
    corr[3, :3] = [0.01, -0.02, 0.005]  # joint4 moved along its own axes
    a = link_meshes(spec.urdf, kin.joint_names, np.zeros((kin.n, 6)), q)
    b = link_meshes(spec.urdf, kin.joint_names, corr, q)
    moved = [float(np.abs(Vb - Va).max()) for (_, Va, _), (_, Vb, _) in zip(a, b, strict=True)]
    assert [n for n, _, _ in a] == [f"link{k}_0" for k in range(1, 8)]
    assert max(moved[:3]) < 1e-12 and min(moved[3:]) > 5e-3
    # the translation of link4's mesh is the correction in joint4's frame before its motion
    J = kin.with_corrections(corr).joint_frames(q)[3]
    J0 = kin.joint_frames(q)[3]
    np.testing.assert_allclose((b[3][1] - a[3][1]).mean(axis=0), J[:3, 3] - J0[:3, 3],
                               atol=1e-9)
    # several answers from one load: the same as one at a time
    both = link_meshes(spec.urdf, kin.joint_names, np.stack([np.zeros((kin.n, 6)), corr]), q)
    for one, other in ((both[0], a), (both[1], b)):
        for (_, V1, F1), (_, V2, F2) in zip(one, other, strict=True):
            assert np.array_equal(V1, V2) and np.array_equal(F1, F2)


def test_link_meshes_are_loaded_once_and_again_when_the_urdf_changes(tmp_path):
    """The 3-D view's meshes are loaded once per process for a URDF and chain (a humanoid's
    take a second); a URDF rewritten at the same path is read anew."""
    from pincal.body import collision

    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    urdf = tmp_path / "arm.urdf"
    text = spec.urdf.read_text()
    urdf.write_text(text)
    q, zero = np.zeros(kin.n), np.zeros((kin.n, 6))
    first = collision._loaded(urdf, kin.joint_names)
    assert collision._loaded(urdf, kin.joint_names) is first
    a = collision.link_meshes(urdf, kin.joint_names, zero, q)
    # the first link's cylinder moved 0.1 m up: a new file, read anew
    old = '<collision>\n      <origin xyz="0 0 0.045" rpy="0 0 0"/>'
    assert old in text
    urdf.write_text(text.replace(old, old.replace("0.045", "0.145"), 1))
    assert collision._loaded(urdf, kin.joint_names) is not first
    b = collision.link_meshes(urdf, kin.joint_names, zero, q)
    np.testing.assert_allclose((b[0][1] - a[0][1]).mean(axis=0), [0, 0, 0.1], atol=1e-12)
    assert all(np.array_equal(Va, Vb) for (_, Va, _), (_, Vb, _) in zip(a[1:], b[1:],
                                                                          strict=True))


def test_collision_geometry_from_yourdfpy_and_trimesh_matches_pinocchios():
    """plan's collision model (the Panda's elements read with yourdfpy and trimesh, given to
    coal) against Pinocchio's own URDF loading of them: the same elements on the same joints,
    and the same distance between every pair of links at random poses (to 1 µm)."""
    from pincal.body.collision import geometry_model
    from pincal.body.meshes import collision_elements

    ref_model, ref = pin.buildModelsFromUrdf(str(SPEC.urdf), package_dirs(),
                                             geometry_types=[pin.GeometryType.COLLISION])[:2]
    model = pin.buildModelFromUrdf(str(SPEC.urdf))
    ours = geometry_model(model, collision_elements(SPEC.urdf, package_dirs()))
    names = [g.name for g in ref.geometryObjects]
    assert [g.name for g in ours.geometryObjects] == names
    assert ([g.parentJoint for g in ours.geometryObjects]
            == [g.parentJoint for g in ref.geometryObjects])
    for geom in (ref, ours):
        geom.addAllCollisionPairs()
    rng = np.random.default_rng(3)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    for _ in range(3):
        q = lo + rng.uniform(0, 1, model.nq) * (hi - lo)
        d = []
        for m, geom in ((ref_model, ref), (model, ours)):
            data, gdata = m.createData(), pin.GeometryData(geom)
            pin.computeDistances(m, data, geom, gdata, q)
            d.append(np.array([r.min_distance for r in gdata.distanceResults]))
        np.testing.assert_allclose(d[1], d[0], atol=1e-6)
