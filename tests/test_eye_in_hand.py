"""An eye-in-hand rig (camera on the tool, board fixed in the world): simulate, fit, evaluate,
with known truth."""

import json

import numpy as np
import pytest

from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.options import FitOptions
from pincal.outputs.fit_files import write_outputs
from pincal.pipeline import fit_outcome
from pincal.simulate.evaluation import robot_frame_corner_error
from pincal.simulate.rig import SimulationOptions, simulate


@pytest.fixture(scope="module")
def eih(tmp_path_factory):
    spec = robot("offset7")
    out = tmp_path_factory.mktemp("eih")
    simulate(spec.urdf, out, SimulationOptions(seed=1, tool_frame=spec.tool_frame,
                                                mount="eye-in-hand", n_heldout=8))
    return out


def test_eye_in_hand_recovers_the_truth(eih, tmp_path, capsys):
    spec = robot("offset7")
    t = json.loads((eih / "truth" / "truth.json").read_text())
    assert t["mount"] == "eye-in-hand" and "tool_T_camera" in t and "camera_T_base" not in t
    fo = fit_outcome(spec.urdf, eih / "captures", FitOptions())
    rep = write_outputs(fo, FitOptions(), spec.urdf, tmp_path / "fit", figures=False)
    assert "tool_T_camera" in rep and "base_T_board" in rep and "camera_T_base" not in rep
    assert any(p["name"].startswith("camera_T_tool.") for p in rep["parameters"])
    # the camera mount and the calibrated chain against the truth: a board-sized grid on the
    # camera body, in the root frame, over the held-out poses
    actual = KinematicModel.from_urdf(eih / "truth" / "truth.urdf", t["tool_frame"])
    cal = KinematicModel.from_urdf(tmp_path / "fit" / "calibrated.urdf", t["tool_frame"])
    Q = np.array(list(t["heldout"].values()))
    grid = np.array([[x, y, 0.0] for x in (-0.12, 0.0, 0.12) for y in (-0.075, 0.075)])
    err = robot_frame_corner_error(cal, np.array(rep["tool_T_camera"]), actual,
                                   np.array(t["tool_T_camera"]), Q, grid)
    assert err.mean() < 0.05e-3, err.mean()
    # reloaded, calibrated.urdf is the fitted chain
    kin, S, G, _ = fo.model.state(fo.fine.x)
    np.testing.assert_allclose(cal.forward(Q), kin.forward(Q), atol=1e-9)
    # evaluate on the held-out images: the classic model's error cut by 98% or more
    code = main(["evaluate", str(spec.urdf), str(eih / "heldout"), "--calibration",
                 str(tmp_path / "fit" / "report.json"), "-o", str(tmp_path / "ev.json")])
    assert code == 0, capsys.readouterr().err
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert ev["mean_px_after"] < 0.1 and ev["mean_px_after"] < 0.02 * ev["mean_px_before"]
    # observations.json reruns the eye-in-hand fit without the images, to the same bytes
    code = main(["fit", str(spec.urdf), "--observations",
                 str(tmp_path / "fit" / "observations.json"), "-o", str(tmp_path / "again")])
    assert code == 0, capsys.readouterr().err
    for f in ("calibrated.urdf", "observations.json"):
        assert (tmp_path / "fit" / f).read_bytes() == (tmp_path / "again" / f).read_bytes(), f


def test_eye_in_hand_with_the_intrinsics_refined(eih):
    """--refine-intrinsics on the camera-on-the-tool rig: no joint offset that matters is fixed
    and no good image rejected. With cornerSubPix's corners a weak mix of k2 and k3 stood
    here for a fixed parameter, and judged in unit-column units joint5's slide had been fixed
    for it (8 good images then rejected, the chain 1.1 mm off; now they are judged in units of
    each parameter's useful precision). With the model-fitted corners calibrateCamera's prior
    on the intrinsics is tight enough that the mix is not weak: nothing of them is fixed."""
    spec = robot("offset7")
    t = json.loads((eih / "truth" / "truth.json").read_text())
    fo = fit_outcome(spec.urdf, eih / "captures", FitOptions(refine_intrinsics=True))
    pm = fo.model.parameters
    fixed = [pm.names[i] for i in fo.fine.identifiability.fixed]
    assert "joint5.tz" not in fixed
    assert not fo.fine.rejected_images
    kin, S, _, intr = fo.model.state(fo.fine.x)
    actual = KinematicModel.from_urdf(eih / "truth" / "truth.urdf", t["tool_frame"])
    Q = np.array(list(t["heldout"].values()))
    grid = np.array([[x, y, 0.0] for x in (-0.12, 0.0, 0.12) for y in (-0.075, 0.075)])
    err = robot_frame_corner_error(kin, np.linalg.inv(S), actual, np.array(t["tool_T_camera"]),
                                   Q, grid)
    assert err.mean() < 0.05e-3, err.mean()
    K = np.array(t["K"])
    assert abs(intr[0] - K[0, 0]) < 1.0 and abs(intr[1] - K[1, 1]) < 1.0  # fx, fy [px]



def test_a_board_partly_hidden_is_found_where_the_fit_puts_it(eih, tmp_path):
    """Eye-in-hand too (the prediction composes tool_T_camera^-1 . root_T_tool^-1 .
    base_T_board): something in front of two columns of one board, the search misses it, the
    fit finds the rest where it puts it, its corners within 0.1 px of the truth."""
    import shutil

    import cv2

    from pincal.inputs.captures import read_capture
    from pincal.model.camera import Intrinsics, project
    from pincal.model.placement import Mount
    from pincal.vision.render import write_png

    t = json.loads((eih / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(eih / "truth" / "truth.urdf", t["tool_frame"])
    mount = Mount(t["mount"])
    S, G = mount.from_report(t, "truth.json")
    intr = Intrinsics(np.array(t["K"]), np.array(t["dist"]), tuple(t["image_size"])).vector()
    root = tmp_path / "captures"
    shutil.copytree(eih / "captures", root)
    name = "j2_09.png" if (root / "images" / "j2_09.png").exists() else sorted(
        p.name for p in (root / "images").glob("j2_*.png"))[-1]
    spec = robot("offset7")
    board = read_capture(root).board

    def truth(n):
        T = mount.compose(S, actual.forward(np.array(t["images"][n])[None]), G)[0]
        return project(board.object_points() @ T[:3, :3].T + T[:3, 3], intr)

    px = truth(name)
    img = cv2.imread(str(root / "images" / name), cv2.IMREAD_GRAYSCALE)
    # something dark in front of the board's first two columns of corners
    g = px.reshape(board.rows, board.cols, 2)
    step = g[:, 2] - g[:, 1]
    hide = np.concatenate([g[:, 0] - 2 * step, (g[:, 1] + 0.5 * step)[::-1]])
    cv2.fillPoly(img, [np.round(hide).astype(np.int32)], 30, cv2.LINE_AA)
    write_png(root / "images" / name, img)
    fo = fit_outcome(spec.urdf, root, FitOptions())
    rec = {r.image: r for r in fo.observations.images}[name]
    assert rec.recovered and len(rec.ids) >= 6 * board.rows, (rec.found, len(rec.ids))
    assert (rec.ids % board.cols).min() >= 2
    assert np.linalg.norm(rec.pixels - px[rec.ids], axis=1).max() < 0.1
    assert sum(r.recovered for r in fo.observations.images) == 1
