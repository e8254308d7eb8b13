"""The simulator: geometry of the rig, faults, determinism, and corners as rendered."""

import json

import numpy as np
import pytest

from conftest import assert_close, load_truth
from pincal.board import BoardSpec
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.camera import project
from pincal.model.chain import KinematicModel
from pincal.model.geometry import rotation_angle
from pincal.simulate.rig import SimulationOptions, simulate
from pincal.vision.detect import detect
from pincal.vision.render import Look, UndistortionTable, render


def test_truth_robot_is_nominal_with_recorded_errors(sim_offset7):
    t, actual, *_ = load_truth(sim_offset7)
    nominal = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    x = np.array([t["joint_corrections"][n] for n in nominal.joint_names])
    q = nominal.random_joint_values(np.random.default_rng(0), 10)
    np.testing.assert_allclose(actual.forward(q), nominal.with_corrections(x).forward(q),
                               atol=1e-12)
    # the paper's scale: millimetres and tenths of a degree
    assert 5e-4 < np.abs(x[:, :3]).mean() < 5e-3
    assert np.radians(0.03) < np.abs(x[:, 3:]).mean() < np.radians(1.0)


def test_camera_is_a_few_degrees_off_the_root_axes(sim_offset7):
    t, *_ = load_truth(sim_offset7)
    R = np.array(t["camera_T_base"])[:3, :3]
    # each camera axis, seen in the root frame, against its nearest root axis
    off = [np.degrees(np.arccos(np.max(np.abs(R[i])))) for i in range(3)]
    assert 0.5 < max(off) < 8.0, off


def test_board_mount_is_six_dimensional(sim_offset7):
    t, *_ = load_truth(sim_offset7)
    T = np.array(t["tool_T_board"])
    ideal = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    assert np.degrees(rotation_angle(ideal.T @ T[:3, :3])) > 0.5


def test_protocol_and_visibility(sim_offset7, detections_offset7):
    t, actual, camera_T_base, tool_T_board, intr = load_truth(sim_offset7)
    cap = read_capture(sim_offset7 / "captures")
    sweeps = [n for n in cap.images if n.startswith("j")]
    assert len(sweeps) + len(t["skipped"]) == 70
    assert len(sweeps) >= 63  # an operator loses at most a tenth of the sweep
    assert len([n for n in cap.images if n.startswith("r")]) == 5
    assert len(cap.intrinsics_images) == 12
    home = np.array(t["home"])
    np.testing.assert_array_equal(home, 0.0)  # the paper's zero home
    q = cap.joint_table
    for row, name in zip(q, cap.images, strict=True):
        if name.startswith("j"):  # one joint moves, the others sit at home, within +-45 deg
            moved = np.flatnonzero(np.abs(row - home) > 1e-12)
            assert len(moved) <= 1 and np.all(np.abs(row - home) <= np.radians(45) + 1e-12)
    # every rendered pose shows the whole board to the detector (an independent check of the
    # simulator's visibility test)
    assert [r.image for r in detections_offset7.images] == list(cap.images)
    assert all(r.found and len(r.ids) == cap.board.n_corners for r in detections_offset7.images)
    held = read_capture(sim_offset7 / "heldout")
    assert held.camera.K is not None and len(held.images) == 6


def test_detected_corners_match_truth_projection(sim_offset7, detections_offset7):
    """The pixel conventions of renderer, detector and camera model agree: no 0.2 px bias."""
    t, actual, camera_T_base, tool_T_board, intr = load_truth(sim_offset7)
    errs = []
    for r in detections_offset7.images:
        assert r.found, r.image
        T = camera_T_base @ actual.forward(np.array(t["images"][r.image])[None])[0] @ tool_T_board
        pts = detections_offset7.board.object_points(r.ids) @ T[:3, :3].T + T[:3, 3]
        errs.append(r.pixels - project(pts, intr.vector()))
    e = np.vstack(errs)
    assert np.linalg.norm(e, axis=1).mean() < 0.1
    assert np.all(np.abs(e.mean(axis=0)) < 0.02), e.mean(axis=0)


@pytest.mark.parametrize("angle_deg", [0.0, 0.5])
def test_a_board_square_to_the_image_is_rendered_without_a_staircase(angle_deg):
    """Edges parallel to the pixel rows and columns: point-sampling the squares (S = 4) put
    every corner of such a board up to 0.18 px (0.10 px mean) off; the squares averaged over
    each pixel leave 0.012 px mean, 0.02 px worst (at 0.5°: 0.009 and 0.016), over eight
    sub-pixel shifts of a render without noise."""
    board = BoardSpec("chessboard", 7, 5, 0.02)
    intr = np.r_[900.0, 900.0, 320.0, 240.0, np.zeros(5)]
    table = UndistortionTable(intr, (640, 480))
    a = np.radians(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    errs = []
    for shift in np.arange(8) / 8.0:
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = [-0.06 + shift * 0.5 / 900.0, -0.04 + shift * 0.37 * 0.5 / 900.0, 0.5]
        img = render(T, board, intr, table, Look(noise_sigma=0.0), np.random.default_rng(0))
        d = detect(img, board)
        assert d.found
        P = board.object_points(d.ids) @ R.T + T[:3, 3]
        errs.append(np.linalg.norm(d.pixels - project(P, intr), axis=1))
    e = np.concatenate(errs)
    assert e.mean() < 0.02 and e.max() < 0.04, (e.mean(), e.max())


def test_intrinsics_recovered_from_simulated_images(sim_offset7, detections_offset7):
    t, *_ = load_truth(sim_offset7)
    K, Kt = detections_offset7.camera.K, np.array(t["K"])
    assert abs(K[0, 0] - Kt[0, 0]) < 1.0 and abs(K[1, 1] - Kt[1, 1]) < 1.0
    assert abs(K[0, 2] - Kt[0, 2]) < 3.0 and abs(K[1, 2] - Kt[1, 2]) < 3.0
    assert detections_offset7.camera.rms_px < 0.2
    assert detections_offset7.camera.source == "intrinsics and robot images"
    assert 0 < detections_offset7.camera.std["fx"] < 1.0


def _tiny(out, **kw):
    spec = robot("offset7")
    opts = dict(seed=9, tool_frame="flange", sweep_count=2, n_heldout=1, n_intrinsics=1,
                workers=2)
    opts.update(kw)
    return simulate(spec.urdf, out, SimulationOptions(**opts))


def test_faults_are_injected_and_recorded(tmp_path):
    s = _tiny(tmp_path, corrupt_fraction=0.5, n_occluded=2)
    t = json.loads((tmp_path / "truth" / "truth.json").read_text())
    cap = read_capture(tmp_path / "captures")
    assert s["corrupted"] == len(t["corrupted"]) == round(0.5 * len(cap.images))
    assert len(t["occluded"]) == 2
    rows = dict(zip(cap.images, cap.joint_table, strict=True))
    for c in t["corrupted"]:
        j = cap.joint_header.index(c["joint"])
        delta = rows[c["image"]] - np.array(t["images"][c["image"]])
        assert abs(abs(delta[j]) - np.radians(3.0)) < 1e-12
        assert np.count_nonzero(delta) == 1


def test_same_seed_same_bytes(tmp_path, monkeypatch):
    """Rendered anew both times (no render cache), in two processes and in one."""
    from pincal.simulate.cache import ENV

    monkeypatch.delenv(ENV, raising=False)
    _tiny(tmp_path / "a")
    _tiny(tmp_path / "b", workers=1)
    for rel in ("captures/joints.csv", "captures/capture.yaml", "truth/truth.json",
                "truth/truth.urdf", "captures/images/j3_01.png", "heldout/images/h000.png",
                "captures/intrinsics/i00.png"):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel


@pytest.mark.parametrize("mount", ["eye-to-hand", "eye-in-hand"])
@pytest.mark.parametrize("name", ["scara4", "gantry4"])
def test_every_simulated_pose_is_within_the_joint_limits(tmp_path, mount, name):
    """A SCARA (RRPR, the quill's travel 0 .. 0.2 m) and a gantry (three travels from 0): the
    sweeps, random and held-out poses all within the URDF's limits (prismatic ones in metres,
    swept +-50 mm about home, cut at a limit), so that fit accepts every row the simulator
    writes."""
    from pincal.simulate.rig import PRISMATIC_SPAN_M, SimulationOptions, simulate

    spec = robot(name)
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    simulate(spec.urdf, tmp_path / "sim", SimulationOptions(
        seed=2, tool_frame=spec.tool_frame, n_random=20, n_heldout=10, mount=mount,
        observations="poses"))
    truth = json.loads((tmp_path / "sim" / "truth" / "truth.json").read_text())
    Q = np.array([*truth["images"].values(), *truth["heldout"].values()])
    lo, hi = kin.limits()
    assert len(Q) > 40 and np.all(Q >= lo) and np.all(Q <= hi)
    for k, c in enumerate(kin.chain):  # every travel swept, within +-50 mm of home
        if c.kind == "prismatic":
            sweep = [q[k] for image, q in truth["images"].items()
                     if image.startswith(f"j{k + 1}_")]  # sweep images: j<index>_
            assert len(sweep) >= 5 and np.ptp(sweep) <= 2 * PRISMATIC_SPAN_M + 1e-12


def test_the_render_cache_gives_the_bytes_a_render_gives(tmp_path, monkeypatch):
    """With PINCAL_RENDER_CACHE set, a second simulation of the same rig copies every image
    from the cache, byte for byte what rendering gives; another seed's images are not taken
    from it."""
    from pincal.simulate import cache

    monkeypatch.setenv(cache.ENV, str(tmp_path / "cache"))
    _tiny(tmp_path / "a")
    kept = sorted((tmp_path / "cache").rglob("*.png"))
    n_images = len(list((tmp_path / "a").rglob("*.png")))
    assert len(kept) == n_images > 3
    _tiny(tmp_path / "b")
    assert sorted((tmp_path / "cache").rglob("*.png")) == kept  # every one a hit
    monkeypatch.delenv(cache.ENV)
    _tiny(tmp_path / "c")
    for p in (tmp_path / "a").rglob("*.png"):
        rel = p.relative_to(tmp_path / "a")
        assert (tmp_path / "b" / rel).read_bytes() == (tmp_path / "c" / rel).read_bytes(), rel
    monkeypatch.setenv(cache.ENV, str(tmp_path / "cache"))
    _tiny(tmp_path / "d", seed=10)
    assert len(list((tmp_path / "cache").rglob("*.png"))) > n_images


def test_a_smaller_image_is_the_same_lens_on_fewer_pixels(tmp_path):
    """--image-scale 0.5: images half as wide and high, K with them (fx, fy halved, the
    principal point where the pixel centres put it), the distortion unchanged; every point
    projects where the full-size camera puts it, scaled about the pixel centres."""
    import cv2

    from pincal.model.camera import Intrinsics

    full = Intrinsics(np.array([[1060.0, 0, 961.5], [0, 1058.0, 539.0], [0, 0, 1]]),
                      np.array([0.06, -0.12, 0.0008, -0.0012, 0.03]), (1920, 1080))
    half = full.scaled(0.5)
    assert half.image_size == (960, 540)
    assert_close(half.K[:2, :2], full.K[:2, :2] / 2, 1e-12)
    p = np.random.default_rng(0).uniform([-0.4, -0.3, 0.8], [0.4, 0.3, 1.6], (50, 3))
    assert_close(project(p, half.vector()), (project(p, full.vector()) + 0.5) * 0.5 - 0.5,
                 1e-9)
    assert full.scaled(1.0) is full
    _tiny(tmp_path, image_scale=0.5)
    t = json.loads((tmp_path / "truth" / "truth.json").read_text())
    assert t["image_size"] == [960, 540]
    assert_close(np.array(t["K"]), half.K, 1e-12)
    img = cv2.imread(str(tmp_path / "captures" / "images" / "j3_01.png"), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (540, 960)
