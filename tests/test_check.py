"""pincal check and evaluate --reregister (identify/reregister.py): a calibration judged on new
images of the same rig, of the rig with its camera or board moved, and of the robot with a
joint changed, against the known truth of the simulator."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.simulate.rig import SimulationOptions, simulate

SEED = 2


def _sim(out: Path, **kw) -> Path:
    spec = robot("offset7")
    base = dict(seed=SEED, tool_frame=spec.tool_frame, sweep_count=0)
    simulate(spec.urdf, out, SimulationOptions(**{**base, **kw}))
    return out


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A calibration of offset7 from 30 random poses, and new images (8, K and dist given) of
    the same rig, of it with the camera moved by 5 mm and 1 degree, with the board re-bolted 3
    mm off, and with joint 4's placement 0.5 mm off."""
    root = tmp_path_factory.mktemp("check")
    sim = _sim(root / "sim", n_random=30, n_heldout=8)
    code = main(["fit", "offset7", str(sim / "captures"), "-o", str(root / "fit")])
    assert code == 0
    new = {"same": sim / "heldout"}
    for name, kw in (("camera", {"camera_moved": (0.005, 0, 0, 0, 0, np.radians(1.0))}),
                     ("board", {"board_moved": (0, 0.003, 0, 0, 0, 0)}),
                     ("joint", {"joint_moved": (3, 0.0005, 0, 0, 0, 0, 0)})):
        new[name] = _sim(root / name, n_random=0, n_heldout=8, n_intrinsics=0, **kw) / "heldout"
    return root / "fit" / "report.json", new


def _check(capsys, report, folder, out):
    code = main(["check", "offset7", str(folder), "--calibration", str(report), "-o", str(out)])
    text, err = capsys.readouterr()
    assert "Traceback" not in text + err
    return code, json.loads((out / "check.json").read_text()), text


def test_the_same_rig_is_valid(calibrated, capsys, tmp_path):
    report, new = calibrated
    code, c, text = _check(capsys, report, new["same"], tmp_path / "c")
    assert code == 0 and c["verdict"] == "valid", c["residual_px"]
    r = c["residual_px"]
    assert r["now"] <= r["limit"] == pytest.approx(1.5 * r["calibration"])
    assert c["moved"]["camera_mm"] < 5 * c["moved_std"]["camera_mm"] + 0.01
    assert "VALID" in text and not (tmp_path / "c" / "report.json").exists()
    # the held-out poses against the joint ranges the calibration's captures covered
    far = c["outside_captured"]
    assert far["of"] == c["rows"] and 0 <= far["rows"] <= far["of"]
    assert (f"{far['rows']} of {far['of']} rows lie outside" in text) == (far["rows"] > 0)


def test_a_moved_camera_is_found_measured_and_re_registered(calibrated, capsys, tmp_path):
    report, new = calibrated
    code, c, text = _check(capsys, report, new["camera"], tmp_path / "c")
    assert code == 0 and c["verdict"] == "moved"
    m, sd = c["moved"], c["moved_std"]
    assert abs(m["camera_mm"] - 5.0) < max(4 * sd["camera_mm"], 0.05), (m, sd)
    assert abs(m["camera_deg"] - 1.0) < max(4 * sd["camera_deg"], 0.005), (m, sd)
    assert m["board_mm"] < 0.05 and c["residual_px"]["reregistered"] <= c["residual_px"]["limit"]
    # the re-registered calibration: the same kinematics, evaluated on the moved rig's images,
    # fit them as the calibration fits its own rig
    moved_rep = tmp_path / "c" / "report.json"
    assert json.loads(moved_rep.read_text())["camera_T_base"] == c["placements"]["camera_T_base"]
    code, c2, _ = _check(capsys, moved_rep, new["camera"], tmp_path / "c2")
    assert code == 0 and c2["verdict"] == "valid"


def test_a_re_bolted_board_is_moved_not_changed(calibrated, capsys, tmp_path):
    report, new = calibrated
    code, c, _ = _check(capsys, report, new["board"], tmp_path / "c")
    assert code == 0 and c["verdict"] == "moved"
    assert abs(c["moved"]["board_mm"] - 3.0) < 0.05 and c["moved"]["camera_mm"] < 0.1


def test_a_changed_joint_is_changed_with_exit_3(calibrated, capsys, tmp_path):
    report, new = calibrated
    code, c, text = _check(capsys, report, new["joint"], tmp_path / "c")
    assert code == 3 and c["verdict"] == "changed" and "CHANGED" in text
    assert c["residual_px"]["reregistered"] > c["residual_px"]["limit"]


def test_evaluate_reregister_judges_the_kinematics_alone(calibrated, capsys, tmp_path):
    """On the moved camera's images the calibration scores pixels of the move, and says so
    (exit 3 naming --reregister); re-registered, what the held-out images of the unmoved rig
    score."""
    report, new = calibrated
    scores = {}
    for name, extra, status in (("held", [], 3), ("re", ["--reregister"], 0)):
        out = tmp_path / f"{name}.json"
        code = main(["evaluate", "offset7", str(new["camera"]), "--calibration", str(report),
                     "-o", str(out)] + extra)
        assert code == status and ("--reregister" in capsys.readouterr().err) == (status == 3)
        scores[name] = json.loads(out.read_text())
    assert scores["held"]["placement"] == "held" and not scores["held"]["verdict"]["ok"]
    assert scores["re"]["placement"] == "reregistered"
    assert scores["held"]["after"]["px"]["mean"] > 1.0
    assert scores["re"]["after"]["px"]["mean"] < 0.02 and scores["re"]["reregistered"]
    assert abs(scores["re"]["moved"]["after"]["camera_mm"] - 5.0) < 0.05


def test_a_report_of_another_robot_or_tool_frame_is_bad_input(calibrated, capsys, tmp_path):
    report, new = calibrated
    code = main(["check", str(robot("ur5").urdf), str(new["same"]), "--calibration",
                 str(report)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err, err
    folder = tmp_path / "other"
    folder.mkdir()
    for p in new["same"].iterdir():
        if p.is_file():
            (folder / p.name).write_bytes(p.read_bytes())
    (folder / "images").symlink_to(new["same"] / "images")
    y = folder / "capture.yaml"
    y.write_text(y.read_text().replace("tool_frame: flange", "tool_frame: link7"))
    code = main(["check", "offset7", str(folder), "--calibration", str(report)])
    err = capsys.readouterr().err
    assert code == 2 and "tool_frame" in err and "Traceback" not in err, err


def test_a_refocused_camera_gets_its_intrinsics_re_estimated(calibrated, capsys, tmp_path):
    """New images with intrinsics/ images of their own, of a camera moved (5 mm, 1 degree) and
    refocused (focal lengths 1% longer): check re-estimates K and dist from them, re-registers,
    says moved, and writes camera_info.yaml; held at the calibration's intrinsics instead (the
    same images without intrinsics/), the re-registered residual is far worse."""
    report, _ = calibrated
    from pincal.simulate.rig import KINECT_K

    K = np.array(KINECT_K, float)
    K[0, 0] *= 1.01
    K[1, 1] *= 1.01
    sim = _sim(tmp_path / "refocused", n_random=10, n_heldout=0, K=tuple(map(tuple, K)),
               camera_moved=(0.005, 0, 0, 0, 0, np.radians(1.0)))
    code, c, text = _check(capsys, report, sim / "captures", tmp_path / "c")
    i = c["intrinsics"]
    assert code == 0 and c["verdict"] == "moved" and i["re_estimated"], c["residual_px"]
    assert abs(i["change_px"]["fx"] - 0.01 * KINECT_K[0][0]) < 1.0, i["change_px"]
    assert abs(np.array(i["K"])[0, 0] - K[0, 0]) < 1.0
    assert "intrinsics re-estimated" in text
    info = yaml.safe_load((tmp_path / "c" / "camera_info.yaml").read_text())
    assert abs(info["camera_matrix"]["data"][0] - K[0, 0]) < 1.0
    moved = json.loads((tmp_path / "c" / "report.json").read_text())
    assert moved["intrinsics"]["K"] == i["K"]
    held = tmp_path / "held"
    shutil.copytree(sim / "captures", held)
    shutil.rmtree(held / "intrinsics")
    code, c2, _ = _check(capsys, report, held, tmp_path / "c2")
    assert not c2["intrinsics"]["re_estimated"]
    assert not (tmp_path / "c2" / "camera_info.yaml").exists()
    assert c2["residual_px"]["reregistered"] > 3 * c["residual_px"]["reregistered"]
