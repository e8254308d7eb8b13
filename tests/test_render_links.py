"""The robot's links in rendered images (simulate --draw-links): in front of the board where they
pass between it and the camera, behind it elsewhere; detection rejects a chessboard they cut and
keeps a ChArUco board's visible corners, unbiased."""

import numpy as np
import pytest

from benchmarking import KINECT_INTRINSICS
from pincal.board import BoardSpec
from pincal.model.camera import project
from pincal.model.chain import KinematicModel, exp6
from pincal.simulate.evaluation import robot_frame_corner_error
from pincal.vision.bodies import DARK, NEAR_M, SPAN, draw_polygons, split_at_board
from pincal.vision.detect import detect
from pincal.vision.render import Look, UndistortionTable, render

CHESS = BoardSpec("chessboard", 9, 6, 0.03)
CHARUCO = BoardSpec("charuco", 9, 6, 0.03, 0.022, "DICT_5X5_100")
QUIET = Look(noise_sigma=0.0)


@pytest.fixture(scope="module")
def table():
    return UndistortionTable(KINECT_INTRINSICS, (1920, 1080))


def _pose(board, depth=0.9):
    T = exp6(np.array([0, 0, 0, 0.25, -0.15, 0.1]))
    T[:3, 3] = np.array([0.02, -0.03, depth]) - T[:3, :3] @ board.centre()
    return T


def _box(lo, hi, T):
    """A box's 8 vertices (given in the frame of T, mapped by T) and 12 triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                  for z in (lo[2], hi[2])])
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return V @ T[:3, :3].T + T[:3, 3], F


def _in_board(board, T, shape, margin_px=3):
    """bool image: the pixels well inside the board's outline."""
    import cv2

    uv = project(board.outline(16) @ T[:3, :3].T + T[:3, 3], KINECT_INTRINSICS)
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(uv).astype(np.int32)], 1)
    return cv2.erode(mask, np.ones((2 * margin_px + 1,) * 2, np.uint8)).astype(bool)


def test_a_link_behind_the_board_is_hidden_by_it(table):
    """A box beyond the board (in board coordinates z > 0, away from the camera), wider than
    the board: not one pixel of the board changes, and the box shows around it."""
    T = _pose(CHESS)
    s = CHESS.square_size
    box = _box([-4 * s, -4 * s, 0.01], [14 * s, 11 * s, 0.05], T)
    plain = render(T, CHESS, KINECT_INTRINSICS, table, QUIET, np.random.default_rng(0))
    drawn = render(T, CHESS, KINECT_INTRINSICS, table, QUIET, np.random.default_rng(0),
                   bodies=[box])
    inside = _in_board(CHESS, T, plain.shape)
    assert np.array_equal(plain[inside], drawn[inside])
    assert np.count_nonzero(plain[~inside] != drawn[~inside]) > 20000
    assert detect(drawn, CHESS).found


def test_a_link_in_front_hides_corners(table):
    """A bar across the middle of the board, between it and the camera: its pixels are the
    link's shade; the chessboard is then not found (reason given); a ChArUco board keeps its
    visible corners, none biased by the bar's edges."""
    s = CHESS.square_size
    for board in (CHESS, CHARUCO):
        T = _pose(board)
        bar = _box([3.6 * s, -3 * s, -0.08], [5.4 * s, 10 * s, -0.04], T)
        img = render(T, board, KINECT_INTRINSICS, table, QUIET, np.random.default_rng(1),
                     bodies=[bar])
        mid = project(np.array([[4.5 * s, 2.5 * s, -0.08]]) @ T[:3, :3].T + T[:3, 3],
                      KINECT_INTRINSICS)[0]
        level = float(img[int(round(mid[1])), int(round(mid[0]))])
        assert DARK - 2 <= level <= DARK + SPAN + 2
        c = detect(img, board)
        if board is CHESS:
            assert not c.found and "no chessboard" in c.reason
            continue
        assert c.found and 15 <= len(c.ids) < board.n_corners
        col = c.ids % board.cols  # inner corner i sits at x = (i + 1) s on the printed board
        hidden = ((col + 1) * s > 3.4 * s) & ((col + 1) * s < 5.6 * s)
        assert not hidden.any(), c.ids[hidden]
        truth = project(board.object_points(c.ids) @ T[:3, :3].T + T[:3, 3], KINECT_INTRINSICS)
        err = np.linalg.norm(c.pixels - truth, axis=1)
        assert err.mean() < 0.1 and err.max() < 0.3, err.max()


def test_a_link_through_the_board_plane_is_cut_by_it():
    """A triangle piercing the board's plane is split there: the parts' areas add up to the
    triangle's, and each part lies on its side of the plane."""
    T = _pose(CHESS)
    V = np.array([[0.1, 0.05, -0.05], [0.2, 0.05, 0.05], [0.1, 0.15, 0.05]])
    Vc = V @ T[:3, :3].T + T[:3, 3]
    front, back = split_at_board([(Vc, np.array([[0, 1, 2]]))], T)
    assert len(front) == 1 and len(back) == 1

    def area(p):
        return 0.5 * sum(np.linalg.norm(np.cross(p[i] - p[0], p[i + 1] - p[0]))
                         for i in range(1, len(p) - 1))

    assert abs(area(front[0]) + area(back[0]) - area(Vc)) < 1e-12
    zb = lambda P: ((P - T[:3, 3]) @ T[:3, :3])[:, 2]  # noqa: E731 - board z of points
    assert np.all(zb(front[0]) <= 1e-12) and np.all(zb(back[0]) >= -1e-12)


def _draw_one_by_one(img, polys, intrinsics):
    """The polygons filled as draw_polygons describes them, one at a time: far to near by
    mean depth, each shaded by the angle between its normal and the ray to its centre."""
    import cv2

    h, w = img.shape
    for k in np.argsort(-np.array([p[:, 2].mean() for p in polys]), kind="stable"):
        p = polys[k]
        if p[:, 2].min() < NEAR_M:
            continue
        nrm, view = np.cross(p[1] - p[0], p[2] - p[0]), p.mean(axis=0)
        lam = abs(float(nrm @ view)) / float(np.linalg.norm(nrm) * np.linalg.norm(view))
        uv = project(p, intrinsics)
        if (uv[:, 0].max() < 0 or uv[:, 1].max() < 0 or uv[:, 0].min() >= w
                or uv[:, 1].min() >= h):
            continue
        pts = np.round(np.clip(uv, -4 * w, 4 * w) * 16).astype(np.int32)
        cv2.fillConvexPoly(img, pts, DARK + SPAN * lam, cv2.LINE_8, 4)


def test_polygons_drawn_together_are_the_ones_drawn_one_by_one():
    """draw_polygons computes every polygon's depth, shade and pixels at once: the image is the
    one a fill per polygon gives, pixel for pixel, with triangles and clipped quadrilaterals,
    polygons behind the near plane, beside or across the image's edge, overlapping."""
    rng = np.random.default_rng(5)
    polys = []
    for k in range(400):
        centre = rng.uniform([-0.6, -0.4, -0.05], [0.6, 0.4, 1.5])
        n = 3 if k % 3 else 4
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        r = rng.uniform(0.005, 0.08)
        polys.append(centre + np.column_stack([r * np.cos(ang), r * np.sin(ang),
                                               rng.uniform(-0.02, 0.02, n)]))
    for z in (0.004, 0.01, 0.015):  # before the near plane, in front of the lens
        polys.append(np.array([[-0.001, -0.001, z], [0.002, -0.0005, z], [0.0, 0.002, z]]))
    assert sum(p[:, 2].min() < NEAR_M for p in polys) > 5
    together = np.full((1080, 1920), 105.0, np.float32)
    draw_polygons(together, polys, KINECT_INTRINSICS)
    one_by_one = np.full((1080, 1920), 105.0, np.float32)
    _draw_one_by_one(one_by_one, polys, KINECT_INTRINSICS)
    assert np.count_nonzero(together != 105.0) > 50_000
    assert np.array_equal(together, one_by_one)


def test_simulate_draws_the_robot(tmp_path):
    """simulate --draw-links on the offset arm: the board is a plate on the flange (its face
    along the tool's +z), the arm shows in every image, the corners found are unbiased by it,
    and the fit on these images recovers the arm."""
    import json

    import cv2

    from pincal.inputs.captures import read_capture
    from pincal.inputs.robots import robot
    from pincal.observe.detection import find_corners
    from pincal.options import FitOptions
    from pincal.pipeline import fit_outcome
    from pincal.simulate.rig import SimulationOptions, simulate

    spec = robot("offset7")
    simulate(spec.urdf, tmp_path, SimulationOptions(seed=9, tool_frame="flange", sweep_count=4,
                                                    n_heldout=0, n_intrinsics=1, n_random=6,
                                                    workers=2, draw_links=True))
    t = json.loads((tmp_path / "truth" / "truth.json").read_text())
    B = np.array(t["tool_T_board"])
    assert B[:3, 2] @ np.array([0, 0, -1.0]) > np.cos(np.radians(15))  # face along tool +z
    cap = read_capture(tmp_path / "captures")
    truth = KinematicModel.from_urdf(tmp_path / "truth" / "truth.urdf", "flange")
    C = np.array(t["camera_T_base"])
    iv = np.concatenate([np.array(t["K"])[[0, 1, 0, 1], [0, 1, 2, 2]], t["dist"]])
    table = UndistortionTable(iv, tuple(t["image_size"]))
    found = find_corners([cap.image_path(n) for n in cap.images], cap.board)
    n_found = 0
    for name in cap.images:
        T = C @ truth.forward(np.array(t["images"][name])[None])[0] @ B
        img = cv2.imread(str(cap.image_path(name)), 0).astype(float)
        plain = render(T, cap.board, iv, table, Look(), np.random.default_rng(0))
        assert np.count_nonzero(np.abs(img - plain) > 25) > 2000, name  # the arm is in view
        c = found[cap.image_path(name)]
        if c.found:
            n_found += 1
            want = project(cap.board.object_points(c.ids) @ T[:3, :3].T + T[:3, 3], iv)
            assert np.linalg.norm(c.pixels - want, axis=1).mean() < 0.1, name
    assert n_found >= 0.8 * len(cap.images)
    fo = fit_outcome(spec.urdf, tmp_path / "captures", FitOptions())
    Q = np.array([t["images"][n] for n in cap.images])
    cal, _, B_cal, _ = fo.model.state(fo.fine.x)
    err = robot_frame_corner_error(cal, B_cal, truth, B, Q, cap.board.object_points())
    assert err.mean() < 1e-4, err.mean()  # [m]: the board corners in the root frame


@pytest.mark.parametrize("name", ["panda", "ur5", "offset7"])
def test_drawn_meshes_are_the_checked_ones(name):
    """What simulate draws (yourdfpy + trimesh, placed by yourdfpy's kinematics) is what plan
    checks and view3d.html shows (Pinocchio's geometry model and kinematics): the same
    elements, the same placed vertices at a random pose with corrected joint placements."""
    from pincal.body.collision import LinkGeometry, package_dirs
    from pincal.body.meshes import RobotMeshes
    from pincal.inputs.robots import robot

    spec = robot(name)
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(5)
    q = rng.uniform(-1, 1, kin.n)
    corr = rng.normal(0, 0.01, (kin.n, 6))
    drawn = RobotMeshes(spec.urdf, package_dirs()).at(dict(zip(kin.joint_names, q, strict=True)),
                                                      dict(zip(kin.joint_names, corr,
                                                               strict=True)))
    checked = {n: (V, F) for n, V, F in LinkGeometry(spec.urdf, kin.joint_names).at(q, corr)}
    assert sorted(n for n, _, _ in drawn) == sorted(checked)
    for n, V, F in drawn:
        W, G = checked[n]
        if n.startswith("link"):  # offset7's cylinders: tessellated by each library its way
            np.testing.assert_allclose(V.mean(axis=0), W.mean(axis=0), atol=1e-12)
            np.testing.assert_allclose(V.min(axis=0), W.min(axis=0), atol=1e-3)
            np.testing.assert_allclose(V.max(axis=0), W.max(axis=0), atol=1e-3)
        else:  # the same mesh files (and the Panda fingers' boxes), read by trimesh and by
            # Pinocchio's loader: the same vertices; the triangles as many (a box's faces may
            # be split along the other diagonal, and trimesh drops degenerate ones)
            np.testing.assert_allclose(V, W, atol=1e-12)
            assert 0.98 * len(G) <= len(F) <= len(G), (n, len(F), len(G))
