"""Recordings (ROS bags) as captures: ROS 1 and ROS 2 (sqlite3, mcap), raw and compressed frames,
with and without camera_info; frames taken while the robot moves are left out and named; the
fit on a recording is the fit on the same images as PNG files; bad recordings exit 2."""

import json

import numpy as np
import pytest
import yaml

from conftest import run_cli
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.simulate.recording import recording_of_capture

URDF = robot("offset7").urdf


run = run_cli


K = np.array([[1060.0, 0, 961.5], [0, 1058.0, 539.0], [0, 0, 1]])


def make_recording(captures, out, fmt="ros2-mcap", compressed=False, camera_info=True,
                   info_in_yaml=False, drop_joint=None, image_topic="/camera/image_raw"):
    """A capture folder whose robot images are a recording of ``captures``' images."""
    return recording_of_capture(captures, out, fmt, compressed,
                                (K, np.zeros(5), (1920, 1080)) if camera_info else None,
                                info_in_yaml, drop_joint, image_topic)


@pytest.mark.parametrize("fmt, compressed", [("ros2-mcap", False), ("ros2-sqlite3", True),
                                             ("ros1", False)])
def test_a_recording_fits_as_its_images_do(fit_offset7, sim_offset7, tmp_path, capsys, fmt,
                                           compressed):
    _, rep_png, _ = fit_offset7
    cap, moving = make_recording(sim_offset7 / "captures", tmp_path / "cap", fmt, compressed,
                                 camera_info=fmt != "ros1")
    before = sorted(p.name for p in cap.rglob("*"))
    code, out, err = run(capsys, "fit", URDF, cap, "-o", tmp_path / "fit")
    assert code == 0, err
    assert sorted(p.name for p in cap.rglob("*")) == before  # nothing under the capture written
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    left = {i["image"]: i["reason"] for i in rep["images"] if not i["used"]}
    assert moving and set(moving) <= set(left)
    assert all(left[m].startswith("robot moving") for m in moving)
    used = [i for i in rep["images"] if i["used"]]
    assert len(used) == len([i for i in rep_png["images"] if i["used"]])
    assert all(i["image"].startswith("/camera/image_raw@") for i in rep["images"])
    # the same pixels: the same corners, so the same calibration (intrinsics calibrated here
    # as for the PNG folder: capture.yaml names no camera_info topic)
    for k in ("mean_before", "mean_after", "rms_after"):
        assert rep["residuals_px"][k] == pytest.approx(rep_png["residuals_px"][k], rel=1e-6)
    obs = json.loads((tmp_path / "fit" / "observations.json").read_text())
    assert {r["name"] for r in obs["rows"]} == {i["image"] for i in rep["images"]}


def test_camera_info_gives_the_intrinsics(sim_offset7, tmp_path):
    cap, _ = make_recording(sim_offset7 / "captures", tmp_path / "cap", info_in_yaml=True)
    c = read_capture(cap)
    assert c.camera.source.startswith("/camera/camera_info")
    assert c.camera.K[0, 0] == 1060.0 and c.camera.image_size == (1920, 1080)
    missing, _ = make_recording(sim_offset7 / "captures", tmp_path / "no_info", "ros2-sqlite3",
                                camera_info=False, info_in_yaml=True)
    with pytest.raises(Exception) as exc:
        read_capture(missing)
    assert "/camera/camera_info" in str(exc.value) and "/joint_states" in str(exc.value)


def test_bad_recordings_exit_2_naming_the_culprit(sim_offset7, tmp_path, capsys):
    cap, _ = make_recording(sim_offset7 / "captures", tmp_path / "nojoint", "ros2-sqlite3",
                            drop_joint="joint3")
    code, _, err = run(capsys, "fit", URDF, cap, "-o", tmp_path / "o1")
    assert code == 2 and "joint3" in err and "/joint_states" in err
    cap, _ = make_recording(sim_offset7 / "captures", tmp_path / "notopic", "ros2-mcap",
                            image_topic="/camera/nope")
    code, _, err = run(capsys, "fit", URDF, cap, "-o", tmp_path / "o2")
    assert code == 2 and "/camera/nope" in err
    assert "/camera/image_raw (sensor_msgs/msg/Image)" in err and "/joint_states" in err
    doc = yaml.safe_load((cap / "capture.yaml").read_text())
    doc["recording"]["path"] = "elsewhere.mcap"
    (cap / "capture.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run(capsys, "fit", URDF, cap, "-o", tmp_path / "o3")
    assert code == 2 and "elsewhere.mcap" in err
    doc["recording"]["stil"] = {}
    (cap / "capture.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run(capsys, "fit", URDF, cap, "-o", tmp_path / "o4")
    assert code == 2 and "recording.stil" in err and "still" in err


def test_simulate_bag_records_as_a_robot_would(tmp_path, capsys):
    code, out, err = run(capsys, "simulate", URDF, tmp_path / "sim", "--seed", "2", "--bag",
                         "--heldout", "3")
    assert code == 0, err
    cap = tmp_path / "sim" / "captures"
    assert not (cap / "joints.csv").exists() and not (cap / "images").exists()
    truth = json.loads((tmp_path / "sim" / "truth" / "truth.json").read_text())
    c = read_capture(cap)
    assert c.recording.camera_info_topic == "/camera/camera_info"
    moving = set(truth["recording"]["moving_frames"])
    still, reasons = c.still(c.joint_header)
    assert {n for n, ok in zip(c.images, still, strict=True) if not ok} == moving
    assert set(truth["recording"]["frames"]) == set(c.images) - moving
    # the joint states at 50 Hz: the frames' readings are the poses' (held still)
    q_of = truth["images"]
    for name, q in zip(c.images, c.joint_table, strict=True):
        if name in truth["recording"]["frames"]:
            assert np.allclose(q, q_of[truth["recording"]["frames"][name]], atol=1e-12)


def test_frame_encodings():
    """sensor_msgs/Image's mono8, bgr8 and rgb8 (rows padded to a step) to grey, as OpenCV
    converts them; another encoding is refused by name."""
    import cv2

    from pincal.vision.detect import gray_from_encoded, gray_from_raw

    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    want = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    pad = np.zeros((5, 3 * 7 + 3), np.uint8)  # step 24 > 21
    pad[:, :21] = bgr.reshape(5, 21)
    assert np.array_equal(gray_from_raw(pad.tobytes(), 5, 7, 24, "bgr8"), want)
    assert np.array_equal(gray_from_raw(bgr[:, :, ::-1].tobytes(), 5, 7, 21, "rgb8"), want)
    assert np.array_equal(gray_from_raw(want.tobytes(), 5, 7, 7, "mono8"), want)
    with pytest.raises(ValueError, match="bayer_rggb8"):
        gray_from_raw(want.tobytes(), 5, 7, 7, "bayer_rggb8")
    ok, png = cv2.imencode(".png", want)
    assert np.array_equal(gray_from_encoded(png.tobytes()), want)
