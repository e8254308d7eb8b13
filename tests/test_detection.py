"""Board detection: corner order and orientation, ChArUco partial views, records, bad images."""

import shutil

import numpy as np
import pytest

from benchmarking import KINECT_INTRINSICS
from pincal.board import BoardSpec
from pincal.errors import CaptureError
from pincal.inputs.captures import read_capture
from pincal.model.camera import project
from pincal.model.chain import exp6
from pincal.observe.detection import detect_capture
from pincal.observe.record import Observations, observe
from pincal.vision.detect import detect
from pincal.vision.render import Look, UndistortionTable, render

CHESS = BoardSpec("chessboard", 9, 6, 0.03)
CHARUCO = BoardSpec("charuco", 9, 6, 0.03, 0.022, "DICT_5X5_100")


@pytest.fixture(scope="module")
def table():
    return UndistortionTable(KINECT_INTRINSICS, (1920, 1080))


def _pose(board, spin, tilt=(0.3, -0.2), depth=0.9):
    """camera_T_board with the board centre on the optical axis, turned by spin about its z."""
    T = exp6(np.array([0, 0, 0, tilt[0], tilt[1], 0.0])) @ exp6(np.array([0, 0, 0, 0, 0, spin]))
    T[:3, 3] = np.array([0.02, -0.03, depth]) - T[:3, :3] @ board.centre()
    return T


def _error(c, board, T):
    truth = project(board.object_points(c.ids) @ T[:3, :3].T + T[:3, 3], KINECT_INTRINSICS)
    return np.linalg.norm(c.pixels - truth, axis=1)


@pytest.mark.parametrize("spin_deg", [0, 90, 180, 270, 35, 215])
def test_chessboard_order_follows_the_board_frame(table, spin_deg):
    """However the board is turned in the image, corner k is the board's corner k, found to
    0.006-0.013 px on average (the model fit of pincal.vision.subpixel; cornerSubPix's were
    0.013-0.039 px)."""
    T = _pose(CHESS, np.radians(spin_deg))
    img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(spin_deg))
    c = detect(img, CHESS)
    assert c.found and len(c.ids) == CHESS.n_corners
    err = _error(c, CHESS, T)
    assert err.mean() < 0.025 and err.max() < 0.1, (err.mean(), err.max())


@pytest.mark.parametrize("spin_deg", [0, 180, 120])
def test_charuco_full_and_partial(table, spin_deg):
    T = _pose(CHARUCO, np.radians(spin_deg))
    rng = np.random.default_rng(1)
    c = detect(render(T, CHARUCO, KINECT_INTRINSICS, table, Look(), rng), CHARUCO)
    assert c.found and len(c.ids) == CHARUCO.n_corners
    assert _error(c, CHARUCO, T).mean() < 0.03  # OpenCV's own refinement: 0.08 px
    # hide the left half of the board: the rest is still found, with its ids
    s = CHARUCO.square_size
    hide = np.array([[-2 * s, -2 * s, 0], [4.5 * s, -2 * s, 0], [4.5 * s, 7 * s, 0],
                     [-2 * s, 7 * s, 0]]) @ T[:3, :3].T + T[:3, 3]
    occ = project(hide, KINECT_INTRINSICS)
    c2 = detect(render(T, CHARUCO, KINECT_INTRINSICS, table, Look(), rng, occ), CHARUCO)
    assert c2.found and 10 <= len(c2.ids) < CHARUCO.n_corners
    assert np.all(c2.ids % CHARUCO.cols >= 5)  # only the visible columns
    assert _error(c2, CHARUCO, T).mean() < 0.03


def test_far_charuco_corners_are_fitted_along_their_lines(table):
    """Squares of about 26 px: the disc about a corner that holds no marker is 3 px, on which
    the fit hardly moves from OpenCV's corner (0.033 px mean, 0.17 px worst on these three
    views); the pixels along the corner's lines between the squares' edges and their markers
    give 0.013 px, 0.05 px worst."""
    errs = []
    for spin in (0.3, 1.9, 4.0):
        T = _pose(CHARUCO, spin, depth=1.2)
        c = detect(render(T, CHARUCO, KINECT_INTRINSICS, table, Look(), np.random.default_rng(3)),
                   CHARUCO)
        assert c.found
        errs.append(_error(c, CHARUCO, T))
    e = np.concatenate(errs)
    assert len(e) >= 100
    assert e.mean() < 0.02 and e.max() < 0.08, (e.mean(), e.max())


def test_image_without_board(table):
    blank = np.full((1080, 1920), 110, np.uint8)
    for board in (CHESS, CHARUCO):
        c = detect(blank, board)
        assert not c.found and c.reason


def test_records_round_trip(tmp_path, detections_offset7):
    path = tmp_path / "observations.json"
    detections_offset7.write(path)
    back = Observations.read(path)
    assert len(back.images) == len(detections_offset7.images)
    for a, b in zip(back.images, detections_offset7.images, strict=True):
        assert a.image == b.image and a.found == b.found
        np.testing.assert_array_equal(a.pixels, b.pixels)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.camera_T_board, b.camera_T_board)
        np.testing.assert_array_equal(a.pixel_std, b.pixel_std)
    # every corner of a found board has its predicted std from the model fit: on these clean
    # renders a few thousandths of a pixel to a few hundredths
    std = np.concatenate([r.pixel_std for r in back.images if r.found])
    assert np.isfinite(std).mean() > 0.95
    assert 0.001 < np.nanmedian(std) < 0.03 and np.nanmax(std) < 0.2, (np.nanmedian(std),
                                                                        np.nanmax(std))
    np.testing.assert_array_equal(back.camera.K, detections_offset7.camera.K)
    np.testing.assert_array_equal(back.joint_table, detections_offset7.joint_table)
    back.write(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == path.read_bytes()


def test_pnp_poses_are_consistent(detections_offset7):
    for r in detections_offset7.images:
        assert r.rms_px < 0.3
        assert r.camera_T_board[2, 3] > 0.5  # in front of the camera
        # z of the board points away from the camera
        centre = r.camera_T_board[:3, :3] @ CHESS.centre() + r.camera_T_board[:3, 3]
        assert r.camera_T_board[:3, 2] @ centre > 0


def test_corrupt_image_is_named(tmp_path, sim_offset7):
    root = tmp_path / "captures"
    shutil.copytree(sim_offset7 / "captures", root)
    (root / "images" / "j2_03.png").write_bytes(b"not a png at all")
    with pytest.raises(CaptureError) as e:
        detect_capture(read_capture(root), workers=1)
    assert "j2_03.png" in str(e.value) and "corrupt" in str(e.value)


def test_image_without_board_is_left_out(tmp_path, sim_offset7):
    root = tmp_path / "captures"
    shutil.copytree(sim_offset7 / "captures", root)
    from pincal.vision.render import write_png

    write_png(root / "images" / "j1_00.png", np.full((1080, 1920), 100, np.uint8))
    det = detect_capture(read_capture(root))
    bad = [r for r in det.images if not r.found]
    assert [r.image for r in bad] == ["j1_00.png"] and "no chessboard" in bad[0].reason


def test_charuco_capture_end_to_end(tmp_path):
    """A simulated ChArUco capture: partial views join the intrinsics and the fit runs."""
    from pincal.inputs.robots import robot
    from pincal.model.chain import KinematicModel
    from pincal.options import FitOptions
    from pincal.pipeline import run_fit
    from pincal.simulate.rig import SimulationOptions, simulate

    spec = robot("offset7")
    simulate(spec.urdf, tmp_path, SimulationOptions(seed=3, tool_frame="flange", board=CHARUCO,
                                                     sweep_count=5, n_heldout=0))
    obs = observe(read_capture(tmp_path / "captures"))
    assert obs.board.type == "charuco"
    assert abs(obs.camera.K[0, 0] - 1060.0) < 2.0
    fo = run_fit(KinematicModel.from_urdf(spec.urdf, spec.tool_frame), obs, FitOptions())
    assert fo.fine.sigma_px < 0.15


def test_board_pose_of_corners_on_one_line_is_refused():
    """A partial ChArUco view along one row has no plane: no pose, rather than a NaN one (it
    reached the fit as NaN before)."""
    from pincal.model.camera import Intrinsics
    from pincal.vision.pnp import board_pose

    ids = np.array([45, 46, 47, 48, 49, 53])  # row 5 of a 9 x 6 board
    P = CHARUCO.object_points(ids)
    px = project(P + [0.01, 0.02, 1.0], KINECT_INTRINSICS)
    px = px + np.random.default_rng(0).normal(0, 0.05, px.shape)
    intr = Intrinsics.from_vector(KINECT_INTRINSICS, (1920, 1080))
    T, rms = board_pose(P, px, intr.K, intr.dist)
    assert T is None and rms == np.inf


def test_a_corner_that_disagrees_with_its_neighbours_is_left_out(table):
    """The local homography check: exact corners pass; one pulled by 0.8 px (a cable, a
    glare, an occluder's edge across it) is named, its neighbours are not."""
    from pincal.vision.detect import local_outliers

    T = _pose(CHESS, 0.4)
    px = project(CHESS.object_points() @ T[:3, :3].T + T[:3, 3], KINECT_INTRINSICS)
    ids = np.arange(CHESS.n_corners)
    assert not local_outliers(px, ids, CHESS).any()
    noisy = px + np.random.default_rng(2).normal(0, 0.06, px.shape)  # detection's noise
    assert not local_outliers(noisy, ids, CHESS).any()
    pulled = noisy.copy()
    pulled[22] += [0.8, 0.3]
    bad = local_outliers(pulled, ids, CHESS)
    assert bad[22] and bad.sum() == 1
    # a grid corner (three neighbours) or one beside corners left out (an occluder's edge) is
    # judged from the corners within two squares: 1.5 px off is named (and at most its
    # neighbours, whose homographies it pulls), 0.06 px noise is not
    c = CHESS.cols
    for k, gone in ((0, []), (c - 1, []), (c + 1, [1, c, 2, 2 * c])):
        kept = np.setdiff1d(ids, gone)
        assert not local_outliers(noisy[kept], kept, CHESS).any()
        off = noisy.copy()
        off[k] += [1.2, -0.9]
        bad = kept[local_outliers(off[kept], kept, CHESS)]
        near = (np.abs(bad % c - k % c) <= 1) & (np.abs(bad // c - k // c) <= 1)
        assert k in bad and near.all(), (k, bad)


def test_realistic_images_are_detected_without_biased_corners(table):
    """A realistic render (defocus, smear, glare, a cable across the board, JPEG): the board is
    found, and the corners kept are near the truth: those under the cable or the glare, which
    the model fit does not describe, are left out (before that check, corners up to 0.75 px off
    were kept and left to the fit's own corner rejection)."""
    from pincal.vision.render import Realism

    T = _pose(CHESS, 0.2)
    real = Realism(glare_p=1.0, cable_p=1.0)
    lost = 0
    for seed in range(4):
        img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(seed),
                     realism=real)
        c = detect(img, CHESS)
        if not c.found:
            lost += 1
            continue
        err = _error(c, CHESS, T)
        assert err.max() < 0.15 and err.mean() < 0.04, (seed, err.max(), err.mean())
        assert len(c.ids) >= CHESS.n_corners // 2, len(c.ids)
    assert lost <= 1


def test_runs_are_cut_by_length_and_shrink_at_the_end():
    """Runs of consecutive images, each flagged to follow the one before (a small joint step)
    except a run's first; with the number of images known the last runs are short, so no
    worker waits long for another at the end."""
    from pincal.observe.detection import chains, runs

    follows = [False, True, True, False, True, False, False] + [True] * 3
    assert chains(follows, length=3) == [[0, 1, 2], [3, 4, 5], [6, 7, 8], [9]]
    flags = [f for run in runs(range(10), follows, 3) for _, f in run]
    assert flags == [False, True, True, False, True, False, False, True, True, False]
    assert [len(c) for c in chains([True] * 40, length=8, total=40)] == [8, 8, 8, 6, 4, 2, 2,
                                                                         1, 1]
    assert chains([]) == []


def test_a_search_started_where_the_board_was_finds_the_same_corners(sim_offset7, monkeypatch):
    """Each sweep image is searched first in the region about the board of the image before
    (its joints a sweep's step away): the same boards and corners as a search of the whole
    image (to 0.02 px: cornerSubPix starts elsewhere), the same with any number of workers."""
    from pincal.observe.detection import capture_follows, chains, find_corners

    cap = read_capture(sim_offset7 / "captures")
    follows = capture_follows(cap)
    n = len(cap.images)
    assert not any(follows[n:])  # intrinsics images: no joints, no hint
    # the paper's protocol: every joint's sweep of 10 angles, each after its first follows
    assert sum(follows[:n]) >= 6 * 8
    paths = [cap.image_path(m) for m in cap.images][:40]
    import pincal.vision.detect as vd

    found_in_region = []
    find = vd._find

    def spy(gray, board, region=None, **kw):
        r = find(gray, board, region, **kw)
        if region is not None:
            found_in_region.append(r is not None)
        return r

    from pincal.observe.kept import forget

    monkeypatch.setattr(vd, "_find", spy)
    forget()  # each search made here, none taken from an earlier one of the process
    hinted = find_corners(paths, cap.board, workers=1, follows=follows[:40])
    monkeypatch.undo()
    assert len(found_in_region) >= 25 and all(found_in_region)
    forget()
    parallel = find_corners(paths, cap.board, workers=2, follows=follows[:40])
    plain = find_corners(paths, cap.board, workers=1)
    assert len(chains(follows[:40])) < 20
    for p in paths:
        assert hinted[p].found and plain[p].found
        assert np.array_equal(hinted[p].pixels, parallel[p].pixels)
        assert np.array_equal(hinted[p].ids, plain[p].ids)
        assert np.abs(hinted[p].pixels - plain[p].pixels).max() < 0.02


def test_a_wrong_hint_falls_back_to_the_whole_image(table):
    """A region that misses the board, or holds only part of it, costs a search there, not the
    board."""
    T = _pose(CHESS, np.radians(20))
    img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(3))
    plain = detect(img, CHESS)
    assert plain.found
    w = plain.pixels.max(axis=0) - plain.pixels.min(axis=0)
    elsewhere = np.array([[20.0, 20.0], [60.0, 40.0]])
    half_of_it = plain.pixels[plain.pixels[:, 0] < plain.pixels[:, 0].mean()] - [w[0], 0]
    for hint in (elsewhere, half_of_it):
        c = detect(img, CHESS, hint)
        assert c.found and np.array_equal(c.ids, plain.ids)
        assert np.abs(c.pixels - plain.pixels).max() < 0.02


def _spy_find(monkeypatch) -> list:
    """Every region search of pincal.vision.detect from now on, as (in a region, at half
    resolution, found) in a list."""
    import pincal.vision.detect as vd

    calls = []
    find = vd._find

    def spy(gray, board, region=None, half_res=False, search=None):
        r = find(gray, board, region, half_res, search)
        calls.append((region is not None, half_res, r is not None))
        return r

    monkeypatch.setattr(vd, "_find", spy)
    return calls


def test_a_close_board_seen_earlier_gets_a_half_resolution_search(table, monkeypatch):
    """An image with no board just before it to search about, but a close board seen earlier
    in its run (its corner spacing over 36 px), is searched in the whole image at half
    resolution first: the corners of a full-resolution search; a small board seen earlier
    leaves the search at full resolution."""

    T = _pose(CHESS, np.radians(-15), depth=0.5)
    img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(5))
    plain = detect(img, CHESS)
    assert plain.found
    calls = _spy_find(monkeypatch)
    c = detect(img, CHESS, None, scale=50.0)
    assert calls == [(False, True, True)]
    assert np.array_equal(c.ids, plain.ids)
    assert np.abs(c.pixels - plain.pixels).max() < 0.02
    calls.clear()
    detect(img, CHESS, None, scale=20.0)
    assert calls == [(False, False, True)]


def test_a_close_board_is_searched_at_half_resolution(table, monkeypatch):
    """A board seen just before with corners over 36 px apart is searched for in its region at
    half resolution; cornerSubPix and the model fit at full resolution give the corners of a
    search of the whole image."""
    import pincal.vision.detect as vd

    T = _pose(CHESS, np.radians(10), depth=0.5)
    img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(4))
    plain = detect(img, CHESS)
    assert plain.found and vd.hint_spacing(plain.pixels, CHESS) > 50
    calls = _spy_find(monkeypatch)
    c = detect(img, CHESS, plain.pixels + [15.0, -10.0])
    assert calls == [(True, True, True)]
    assert np.array_equal(c.ids, plain.ids)
    assert np.abs(c.pixels - plain.pixels).max() < 0.02
    assert _error(c, CHESS, T).mean() < 0.025


def test_a_search_of_unchanged_files_is_not_made_again(tmp_path, sim_offset7, monkeypatch):
    """The corners of runs a process searched before are kept (pincal.observe.kept) by each
    file's path and stat: a second search of the same images searches none and gives the same
    corners (copies: a caller's change does not reach the next); an image rewritten with
    another's bytes and modification time (shutil.copy2) is searched anew, and so is a file
    changed within RECENT_NS of the search (and then not kept)."""
    import os
    import time

    import pincal.observe.detection as det
    from pincal.observe import kept

    root = tmp_path / "captures"
    shutil.copytree(sim_offset7 / "captures", root)
    cap = read_capture(root)
    paths = [cap.image_path(m) for m in cap.images][:12]
    old = time.time_ns() - 10 ** 9
    for p in paths:
        os.utime(p, ns=(old, old))
    time.sleep(kept.RECENT_NS / 1e9)  # their change times old enough to trust
    searched = []
    chain = det._chain
    monkeypatch.setattr(det, "_chain", lambda job: searched.append(job) or chain(job))
    kept.forget()
    first = det.find_corners(paths, cap.board, workers=1)
    assert sum(len(j) for j in searched) == 12
    first[paths[0]].pixels[:] = 0.0
    searched.clear()
    again = det.find_corners(paths, cap.board, workers=1)
    assert searched == []
    assert again[paths[0]].found and not np.any(again[paths[0]].pixels == 0.0)
    fresh = det.find_corners(paths, cap.board, workers=1)
    assert all(np.array_equal(again[p].pixels, fresh[p].pixels) for p in paths)
    # paths[1] rewritten with paths[2]'s bytes and times: its run searched again (that run
    # alone), and its corners now paths[2]'s
    shutil.copy2(paths[2], paths[1])

    def runs_searched():
        return [[image for _, image, _ in job] for job in searched]
    searched.clear()
    got = det.find_corners(paths, cap.board, workers=1)
    assert len(runs_searched()) == 1 and str(paths[1]) in runs_searched()[0]
    assert np.array_equal(got[paths[1]].pixels, fresh[paths[2]].pixels)
    searched.clear()
    det.find_corners(paths, cap.board, workers=1)
    assert len(runs_searched()) == 1 and str(paths[1]) in runs_searched()[0]  # not kept
    time.sleep(kept.RECENT_NS / 1e9)
    det.find_corners(paths, cap.board, workers=1)
    searched.clear()
    det.find_corners(paths, cap.board, workers=1)
    assert searched == []
