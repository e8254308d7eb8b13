"""Boards the corner search missed, found where the fit puts them (pincal.observe.recovery,
pincal.vision.detect.guided)."""

import json
import shutil

import cv2
import numpy as np
import pytest

from benchmarking import KINECT_INTRINSICS
from conftest import load_truth
from pincal.board import BoardSpec
from pincal.commands.fit import fit
from pincal.inputs.robots import robot
from pincal.model.camera import project
from pincal.model.chain import exp6
from pincal.observe.record import Observations
from pincal.options import FitOptions
from pincal.outputs.report.summary import fit_summary
from pincal.pipeline import fit_outcome
from pincal.vision.detect import detect, guided
from pincal.vision.render import Look, Realism, UndistortionTable, render, write_png

CHESS = BoardSpec("chessboard", 9, 6, 0.03)


@pytest.fixture(scope="module")
def table():
    return UndistortionTable(KINECT_INTRINSICS, (1920, 1080))


def _truth(T, board=CHESS):
    return project(board.object_points() @ T[:3, :3].T + T[:3, 3], KINECT_INTRINSICS)


def _pose(spin=0.3, depth=0.9):
    T = exp6(np.array([0, 0, 0, 0.3, -0.2, 0.0])) @ exp6(np.array([0, 0, 0, 0, 0, spin]))
    T[:3, 3] = np.array([0.02, -0.03, depth]) - T[:3, :3] @ CHESS.centre()
    return T


def test_a_board_half_hidden_is_found_where_it_is_predicted(table):
    """An occluder over the left third of the board: the search finds nothing (it needs every
    corner); from a prediction 0.2 px off (a fit's error), the visible corners are found to
    0.03 px mean and 0.1 px worst, none under the occluder or within half a square of its edge
    biased; a prediction 3 px off (a wrong model), a blank image and a prediction outside the
    image give nothing."""
    T = _pose()
    s = CHESS.square_size
    hide = np.array([[-2 * s, -2 * s, 0], [2.5 * s, -2 * s, 0], [2.5 * s, 7 * s, 0],
                     [-2 * s, 7 * s, 0]]) @ T[:3, :3].T + T[:3, 3]
    img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(3),
                 project(hide, KINECT_INTRINSICS))
    assert not detect(img, CHESS).found
    truth = _truth(T)
    rng = np.random.default_rng(4)
    pred = truth + rng.normal(0, 0.2 / np.sqrt(2), truth.shape)
    c = guided(img, CHESS, pred, tol_px=0.6)  # as pincal.observe.recovery allows a fit of 0.12 px
    assert c.found
    err = np.linalg.norm(c.pixels - truth[c.ids], axis=1)
    assert err.mean() < 0.03 and err.max() < 0.1, (err.mean(), err.max())
    cols = c.ids % CHESS.cols
    assert cols.min() >= 3  # the hidden columns 0-2 (and the corners at the edge, x = 2.5 s)
    assert len(c.ids) >= 5 * CHESS.rows  # the visible columns 3-8, their corners all kept
    assert not guided(img, CHESS, truth + [3.0, -2.0]).found
    assert not guided(np.full_like(img, 110), CHESS, pred, tol_px=0.6).found
    assert not guided(img, CHESS, truth + [2500.0, 0.0]).found


def test_a_board_crossed_by_a_cable_is_found_again(table):
    """Realistic renders with a cable across the board (and glare, blur, noise, JPEG): of the
    ones the search misses, the corners away from the cable come back near the truth."""
    T = _pose(0.2)
    real = Realism(glare_p=1.0, cable_p=1.0)
    missed = 0
    for seed in range(8):
        img = render(T, CHESS, KINECT_INTRINSICS, table, Look(), np.random.default_rng(seed),
                     realism=real)
        if detect(img, CHESS).found:
            continue
        missed += 1
        c = guided(img, CHESS, _truth(T))
        assert c.found, seed
        err = np.linalg.norm(c.pixels - _truth(T)[c.ids], axis=1)
        assert err.max() < 0.15 and err.mean() < 0.05, (seed, err.max(), err.mean())
        assert len(c.ids) >= CHESS.n_corners // 2, (seed, len(c.ids))
    assert missed >= 1  # the case this is for happened


def _cable(path, pixels, width=12):
    """A dark line across a board image through two of its corners' neighbourhood."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    a, b = pixels[2 * CHESS.cols + 1], pixels[3 * CHESS.cols + 7]
    cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), 30, width, cv2.LINE_AA)
    write_png(path, img)


CROSSED = ("j3_00.png", "j4_09.png")


@pytest.fixture(scope="module")
def crossed_capture(tmp_path_factory, sim_offset7, detections_offset7):
    """The session's offset7 captures with a cable painted across two sweep ends' boards."""
    root = tmp_path_factory.mktemp("crossed") / "captures"
    shutil.copytree(sim_offset7 / "captures", root)
    by_name = {r.image: r for r in detections_offset7.images}
    for name in CROSSED:
        _cable(root / "images" / name, by_name[name].pixels)
    return root


def test_fit_recovers_boards_a_cable_crosses(tmp_path, sim_offset7, crossed_capture):
    """Two sweep ends (j3_00, j4_09) with a cable painted across their boards: the search
    misses them, fit finds them where its first pass puts them, says so (report.json, the
    summary, observations.json), and their corners lie within 0.1 px of the truth; a rerun from
    observations.json gives the same model; --no-recover leaves them out."""
    root, crossed = crossed_capture, CROSSED
    spec = robot("offset7")
    rep = fit(spec.urdf, root, tmp_path / "out", FitOptions(), png=False)
    got = {i["image"]: i for i in rep["images"]}
    assert all(got[n]["recovered"] and got[n]["used"] for n in crossed)
    assert sum(i["recovered"] for i in rep["images"]) == 2
    assert rep["seconds"]["recover"] > 0
    assert "found where the first fit put it" in (tmp_path / "out" / "report.html").read_text()
    assert ("2 boards the search missed found where the first fit put them (j3_00.png, "
            "j4_09.png") in fit_summary(rep, tmp_path / "out")
    obs = Observations.read(tmp_path / "out" / "observations.json")
    t, kin, C, B, intr = load_truth(sim_offset7)
    for r in obs.images:
        if r.image not in crossed:
            assert not r.recovered
            continue
        assert r.recovered and len(r.ids) >= 30
        q = np.array(t["images"][r.image])
        Tc = C @ kin.forward(q[None])[0] @ B
        truth = project(obs.board.object_points(r.ids) @ Tc[:3, :3].T + Tc[:3, 3],
                        intr.vector())
        assert np.linalg.norm(r.pixels - truth, axis=1).max() < 0.1
    again = fit(spec.urdf, None, tmp_path / "again", FitOptions(),
                observations=tmp_path / "out" / "observations.json", png=False)
    assert (tmp_path / "again" / "calibrated.urdf").read_bytes() == \
        (tmp_path / "out" / "calibrated.urdf").read_bytes()
    assert "recover" not in again["seconds"]
    without = fit_outcome(spec.urdf, root, FitOptions(recover_boards=False))
    assert [r.image for r in without.observations.images if not r.found] == list(crossed)
    assert json.loads((tmp_path / "out" / "report.json").read_text())["options"][
        "recover_boards"] is True


def test_nothing_is_recovered_on_a_board_that_is_not_there(tmp_path, sim_offset7):
    """An image whose board is painted over: the model puts the board there, the image has
    none of its corners, the image stays out."""
    root = tmp_path / "captures"
    shutil.copytree(sim_offset7 / "captures", root)
    write_png(root / "images" / "j1_00.png", np.full((1080, 1920), 100, np.uint8))
    fo = fit_outcome(robot("offset7").urdf, root, FitOptions())
    rec = {r.image: r for r in fo.observations.images}["j1_00.png"]
    assert not rec.found and not rec.recovered and "no chessboard" in rec.reason
    assert "recover" in fo.seconds


def test_a_recording_recovers_the_same_boards(tmp_path, crossed_capture):
    """The same capture as a ROS 2 recording: the frames of the two crossed boards are decoded
    again from the bag and give the same corners as the PNG files."""
    from test_recording import make_recording

    png = fit_outcome(robot("offset7").urdf, crossed_capture, FitOptions())
    cap, _ = make_recording(crossed_capture, tmp_path / "cap")
    bag = fit_outcome(robot("offset7").urdf, cap, FitOptions())
    got = [r for r in bag.observations.images if r.recovered]
    want = [r for r in png.observations.images if r.recovered]
    assert len(got) == len(want) == 2
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a.ids, b.ids) and np.allclose(a.pixels, b.pixels, atol=1e-9)
