"""Several capture folders in one fit (sessions): one robot, each folder its own camera and board
placement, against the simulator's truth per session (simulate --sessions); the diagnosis of a
capture whose board moved halfway; the refusals."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmarking import joined
from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.model.geometry import invert
from pincal.outputs.report.diagnosis import diagnose
from pincal.simulate.rig import SimulationOptions, simulate
from pincal.simulate.sessions import session_moves, simulate_sessions


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """offset7, three sessions of 14 random poses (no sweeps), the camera moved by 20 mm and 2
    degrees and the board by 10 mm and 2 degrees between sessions, and their fit."""
    root = tmp_path_factory.mktemp("sessions")
    spec = robot("offset7")
    simulate_sessions(spec.urdf, root / "sim", SimulationOptions(
        seed=6, tool_frame=spec.tool_frame, sweep_count=0, n_random=14, n_heldout=4), 3)
    folders = [root / "sim" / f"s{k}" / "captures" for k in (1, 2, 3)]
    code = main(["fit", "offset7", *map(str, folders), "-o", str(root / "fit")])
    assert code == 0
    return root, folders


def _truth(folder: Path) -> dict:
    return json.loads((folder.parent / "truth" / "truth.json").read_text())


def test_each_session_has_its_placements_and_the_kinematics_are_shared(sessions):
    root, folders = sessions
    rep = json.loads((root / "fit" / "report.json").read_text())
    assert [s["label"] for s in rep["sessions"]] == ["s1", "s2", "s3"]
    assert rep["start"]["used"] == "hand_eye" and rep["residuals_px"]["rms_after"] < 0.03
    names = [p["name"] for p in rep["parameters"]]
    assert "camera_T_base@s2.tx" in names and "tool_T_board@s3.rz" in names
    t0 = _truth(folders[0])
    C0, B0 = np.array(rep["sessions"][0]["camera_T_base"]), np.array(
        rep["sessions"][0]["tool_T_board"])
    for s, folder in zip(rep["sessions"], folders, strict=True):
        assert s["used"] == len(s["images"]) >= 12
        assert s["images"][0].startswith(s["label"] + "/")
        assert s["residuals_px"]["rms_after"] < 0.03 < 1.0 < s["residuals_px"]["rms_before"]
        t = _truth(folder)
        # each session's camera and board relative to the first session's, against the truth
        # (the root frame itself is a gauge the images cannot fix: relative moves they can)
        C, B = np.array(s["camera_T_base"]), np.array(s["tool_T_board"])
        dc = C @ invert(C0) @ invert(np.array(t["camera_T_base"]) @ invert(
            np.array(t0["camera_T_base"])))
        db = invert(invert(B0) @ B) @ invert(np.array(t0["tool_T_board"])) @ np.array(
            t["tool_T_board"])
        for d in (dc, db):
            assert np.linalg.norm(d[:3, 3]) < 5e-5  # 0.05 mm
            assert np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))) < 0.01
    # the report's top-level placements are the last session's (the rig as it stands now)
    assert rep["camera_T_base"] == rep["sessions"][-1]["camera_T_base"]
    assert rep["diagnosis"] == [] and rep["verdict"]["ok"]


def test_the_last_sessions_heldout_images_and_a_re_registered_first_one(sessions, capsys):
    """evaluate uses the report's placements (the last session's); the first session's held-out
    images need its own placements: --reregister finds them, the kinematics held."""
    root, folders = sessions
    report = str(root / "fit" / "report.json")
    for folder, extra, limit in ((folders[2], [], 0.05), (folders[0], ["--reregister"], 0.05)):
        out = root / f"ev_{folder.parent.name}.json"
        code = main(["evaluate", "offset7", str(folder.parent / "heldout"), "--calibration",
                     report, "-o", str(out), *extra])
        assert code == 0
        ev = json.loads(out.read_text())
        assert ev["after"]["px"]["rms"] < limit < 1.0 < ev["before"]["px"]["rms"], ev["after"]
    capsys.readouterr()


def test_summary_and_page_show_the_sessions_and_a_rerun_gives_the_same_bytes(sessions, capsys):
    root, folders = sessions
    page = (root / "fit" / "report.html").read_text()
    assert "Sessions (3" in page and "camera from 1st [mm]" in page
    rerun = root / "rerun"
    code = main(["fit", "offset7", "--observations", str(root / "fit" / "observations.json"),
                 "-o", str(rerun)])
    text = capsys.readouterr().out
    assert code == 0 and "3 sessions, the kinematics shared" in text
    assert (rerun / "observations.json").read_bytes() == (
        root / "fit" / "observations.json").read_bytes()
    a, b = (json.loads((p / "report.json").read_text()) for p in (root / "fit", rerun))
    assert a["sessions"] == b["sessions"] and a["parameters"] == b["parameters"]
    obs = json.loads((root / "fit" / "observations.json").read_text())
    assert [s["rows"] for s in obs["sessions"]] == [len(s["images"]) for s in a["sessions"]]


def _cut(folder: Path, out: Path, rows: slice) -> Path:
    """A capture folder with only some of its rows (their images), intrinsics/ kept."""
    shutil.copytree(folder, out)
    lines = (out / "joints.csv").read_text().splitlines()
    kept = lines[1:][rows]
    (out / "joints.csv").write_text("\n".join([lines[0], *kept]) + "\n")
    for p in (out / "images").iterdir():
        if p.name not in {r.split(",")[0] for r in kept}:
            p.unlink()
    return out


def test_a_capture_whose_board_moved_is_diagnosed_and_fits_as_two_sessions(
        board_moved_capture, capsys, tmp_path):
    """30 random poses, the board re-bolted 4 mm and 1 degree off before the 21st: one folder
    is diagnosed (the run named, "give them as a session of their own"); the two parts as two
    sessions fit to the noise, the board's move measured."""
    one, moved_rig, _, moved = board_moved_capture
    before = _cut(one, tmp_path / "before", slice(0, 20))
    after = _cut(moved_rig, tmp_path / "after", slice(20, None))
    code = main(["fit", "offset7", str(one), "-o", str(tmp_path / "fit1")])
    text = capsys.readouterr().out
    rep = json.loads((tmp_path / "fit1" / "report.json").read_text())
    (d,) = rep["diagnosis"]
    assert code in (0, 3) and d["kind"] == "run" and d["rows"] == moved and d["ratio"] > 3
    assert "session of their own" in d["message"] and "DIAGNOSIS" in text
    code = main(["fit", "offset7", str(before), str(after), "-o", str(tmp_path / "fit2")])
    rep2 = json.loads((tmp_path / "fit2" / "report.json").read_text())
    assert code == 0 and rep2["diagnosis"] == []
    assert rep2["residuals_px"]["rms_after"] < 0.03 < 0.3 < rep["residuals_px"]["rms_after_all"]
    a, b = (np.array(s["tool_T_board"]) for s in rep2["sessions"])
    move = invert(a) @ b
    assert np.linalg.norm(move[:3, 3]) * 1e3 == pytest.approx(4.0, abs=0.05)


def test_a_session_that_fits_worse_than_the_others_is_named():
    images = [{"image": f"{s}/p{k:02d}.png", "rms_px_after": v}
              for s, v in (("a", 0.1), ("b", 0.12), ("c", 0.9)) for k in range(10)]
    sessions = [{"label": s, "captures": f"{s}/", "images": [i["image"] for i in images
                                                             if i["image"].startswith(s)]}
                for s in "abc"]
    (d,) = diagnose({"images": images, "sessions": sessions})
    assert d["kind"] == "session" and d["session"] == "c" and d["ratio"] == pytest.approx(
        0.9 / np.sqrt(0.1 * 0.12))
    assert "session c (c/)" in d["message"] and "pincal check" in d["message"]
    # within a session, a run: named with its session (the session as a whole not flagged)
    for k in range(13, 17):
        images[k]["rms_px_after"] = 0.6
    for i in images[20:]:
        i["rms_px_after"] = 0.11
    (d,) = diagnose({"images": images, "sessions": sessions})
    assert d["kind"] == "run" and d["session"] == "b" and d["rows"] == [
        f"b/p{k:02d}.png" for k in range(3, 7)]
    assert "of session b" in d["message"]


def _edited(folder: Path, out: Path, **changes) -> Path:
    shutil.copytree(folder, out)
    y = yaml.safe_load((out / "capture.yaml").read_text())
    for key, value in changes.items():
        section, _, field = key.partition("__")
        if field:
            y[section][field] = value
        else:
            y[section] = value
    (out / "capture.yaml").write_text(yaml.safe_dump(y))
    return out


def test_sessions_that_cannot_be_one_robot_are_refused(sessions, capsys, tmp_path):
    root, folders = sessions
    K1 = [[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]]
    K2 = [[1010.0, 0.0, 960.0], [0.0, 1010.0, 540.0], [0.0, 0.0, 1.0]]
    bad = [
        ([folders[0], _edited(folders[1], tmp_path / "tool", tool_frame="link6")],
         "tool/capture.yaml: tool_frame 'link6' differs from 'flange'"),
        ([_edited(folders[0], tmp_path / "k1", camera__name="left", camera__K=K1,
                  camera__dist=[0.0] * 5),
          _edited(folders[1], tmp_path / "k2", camera__name="left", camera__K=K2,
                  camera__dist=[0.0] * 5)],
         "k2/capture.yaml: camera.K differs from"),
        ([folders[0], folders[0]], "given twice"),
    ]
    for given, words in bad:
        code = main(["fit", "offset7", *map(str, given), "-o", str(tmp_path / "never")])
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, err
    code = main(["fit", "offset7", str(folders[0]), str(folders[1]), "--params", "paper", "-o",
                 str(tmp_path / "never")])
    assert code == 2 and "one session" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_moves_are_seeded():
    a, b = session_moves(6, 3), session_moves(6, 3)
    assert a == b and a[0] == {} and a[1] != a[2]
    assert np.linalg.norm(a[1]["camera_moved"][:3]) == pytest.approx(0.02)
    assert np.degrees(np.linalg.norm(a[2]["board_moved"][3:])) == pytest.approx(2.0)


def test_two_cameras_on_the_same_poses_are_two_sessions(tmp_path, capsys):
    """Two cameras (their own names, focal lengths 1060 and 900 px, the second 158 mm from the
    first) see the same 25 poses: each session keeps its camera's intrinsics (held), the
    placements come out against the truth, the fit at the noise, and the rerun from
    observations.json gives the same bytes."""
    from pincal.simulate.rig import KINECT_K, simulate

    spec = robot("offset7")
    K2 = np.array(KINECT_K, float)
    K2[0, 0] = K2[1, 1] = 900.0
    base = dict(seed=4, tool_frame=spec.tool_frame, sweep_count=0, n_random=25, n_heldout=0)
    simulate(spec.urdf, tmp_path / "a", SimulationOptions(**base))
    simulate(spec.urdf, tmp_path / "b", SimulationOptions(
        **base, K=tuple(map(tuple, K2)), camera_moved=(0.15, 0.05, 0.0, 0.0, 0.1, 0.05)))
    folders = [_edited(tmp_path / d / "captures", tmp_path / n, camera__name=n)
               for d, n in (("a", "left"), ("b", "right"))]
    code = main(["fit", "offset7", *map(str, folders), "-o", str(tmp_path / "fit")])
    text = capsys.readouterr().out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    assert code == 0 and rep["residuals_px"]["rms_after"] < 0.03
    a, b = rep["sessions"]
    assert (a["camera"], b["camera"]) == ("left", "right") and "camera" in text
    assert abs(a["intrinsics"]["K"][0][0] - 1060) < 1 and abs(b["intrinsics"]["K"][0][0] - 900) < 1
    assert rep["intrinsics"]["K"] == b["intrinsics"]["K"]  # the last session's camera
    t_a, t_b = (json.loads((tmp_path / d / "truth" / "truth.json").read_text()) for d in "ab")
    fit_rel = np.array(b["camera_T_base"]) @ invert(np.array(a["camera_T_base"]))
    true_rel = np.array(t_b["camera_T_base"]) @ invert(np.array(t_a["camera_T_base"]))
    assert np.linalg.norm(fit_rel[:3, 3] - true_rel[:3, 3]) < 1e-4
    code = main(["fit", "offset7", "--observations", str(tmp_path / "fit" / "observations.json"),
                 "-o", str(tmp_path / "rerun")])
    capsys.readouterr()
    assert code == 0 and (tmp_path / "rerun" / "observations.json").read_bytes() == (
        tmp_path / "fit" / "observations.json").read_bytes()
    assert json.loads((tmp_path / "rerun" / "report.json").read_text())["sessions"] == \
        rep["sessions"]


def test_the_same_poses_seeing_the_board_apart_are_named(sessions, capsys, tmp_path):
    """The three sessions' images as one folder (the same 14 joint configurations in each, the
    camera and board moved between): the fit cannot hold them and says why, naming the first
    row taken after a move; a single capture of distinct poses has no such entry."""
    root, folders = sessions
    one = joined(folders, tmp_path / "one")
    code = main(["fit", "offset7", str(one), "-o", str(tmp_path / "fit")])
    text = capsys.readouterr().out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    (d,) = [d for d in rep["diagnosis"] if d["kind"] == "repeat"]
    assert code == 3 and d["first"].startswith("s2_") and "session of their own" in d["message"]
    assert all(a.split("_")[1] == b.split("_")[1] and mm > 2 for a, b, mm, _ in d["pairs"])
    assert "DIAGNOSIS" in text
    fitted = json.loads((root / "fit" / "report.json").read_text())
    assert not [d for d in fitted["diagnosis"] if d["kind"] == "repeat"]


def test_an_evaluation_against_another_sessions_placement_is_never_silent(sessions, capsys,
                                                                          tmp_path):
    """The first session's held-out images scored with the placements held (the last
    session's) fit far worse than the calibration and re-registered they fit: exit 3 naming
    --reregister. Labelled as that session (capture.yaml session:), they are scored with its
    placements; with --reregister, re-registered."""
    root, folders = sessions
    report = str(root / "fit" / "report.json")
    held = folders[0].parent / "heldout"
    code = main(["evaluate", "offset7", str(held), "--calibration", report, "-o",
                 str(tmp_path / "ev.json")])
    err = capsys.readouterr().err
    assert code == 3 and "--reregister" in err and "session: one of s1, s2, s3" in err, err
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert ev["placement"] == "held" and not ev["verdict"]["ok"]
    assert ev["verdict"]["held"] > 10 * ev["verdict"]["reregistered"]
    labelled = tmp_path / "labelled"
    labelled.mkdir()
    (labelled / "images").symlink_to(held / "images")
    shutil.copy(held / "joints.csv", labelled / "joints.csv")
    (labelled / "capture.yaml").write_text((held / "capture.yaml").read_text()
                                           + "session: s1\n")
    for extra, placement in (([], "session s1"), (["--reregister"], "reregistered")):
        code = main(["evaluate", "offset7", str(labelled), "--calibration", report, "-o",
                     str(tmp_path / "ev2.json"), *extra])
        assert code == 0, capsys.readouterr().err
        ev = json.loads((tmp_path / "ev2.json").read_text())
        assert ev["placement"] == placement and ev["after"]["px"]["rms"] < 0.05
    capsys.readouterr()


def test_sessions_weigh_their_own_noise(tmp_path, capsys):
    """Two tracker sessions of the same poses, the second three times as noisy as the first
    (its noise drawn anew, the stated noise the same): each session's noise estimated within
    20%, the noisier one weighed a ninth, and the joint fit's tool points (robot frame, aligned
    on the truth) at least as close to the truth on the first session's held-out poses as the
    first session alone; with one noise level for both, worse than it."""
    from pincal.inputs.captures import read_capture
    from pincal.model.chain import KinematicModel
    from pincal.model.geometry import rigid_fit

    spec = robot("offset7")
    simulate_sessions(spec.urdf, tmp_path / "sim", SimulationOptions(
        seed=4, tool_frame=spec.tool_frame, sweep_count=0, n_random=30, n_heldout=20,
        observations="points"), 2, noise_factors=(1.0, 3.0))
    folders = [str(tmp_path / "sim" / f"s{k}" / "captures") for k in (1, 2)]
    sim = tmp_path / "sim" / "s1"
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    held = read_capture(sim / "heldout")
    Q = held.joint_table[:, actual.column_indices(list(held.joint_header), "heldout")]

    def tool_error(out):  # RMS [mm] of the markers at the held-out poses, against the truth
        rep = json.loads((out / "report.json").read_text())
        cal = KinematicModel.from_urdf(out / rep["model_file"], rep["tool_frame"])
        ms = sorted(rep["tool_points"])
        pts = [(k.forward(Q), np.array([p[m] for m in ms])) for k, p in
               ((cal, rep["tool_points"]), (actual, t["tool_points"]))]
        (Fc, Pc), (Fa, Pa) = pts
        C = (np.einsum("nij,kj->nki", Fc[:, :3, :3], Pc) + Fc[:, None, :3, 3]).reshape(-1, 3)
        A = (np.einsum("nij,kj->nki", Fa[:, :3, :3], Pa) + Fa[:, None, :3, 3]).reshape(-1, 3)
        G = rigid_fit(C, A)
        return float(np.sqrt(np.mean(np.sum((C @ G[:3, :3].T + G[:3, 3] - A) ** 2, 1))) * 1e3)

    errors = {}
    for label, args in (("weighed", folders), ("one level", [*folders, "--no-session-noise"]),
                        ("first alone", folders[:1])):
        out = tmp_path / label.replace(" ", "_")
        assert main(["fit", "offset7", *args, "-o", str(out)]) == 0
        errors[label] = tool_error(out)
        if label == "weighed":
            rep = json.loads((out / "report.json").read_text())
            noise = [s["noise"] for s in rep["sessions"]]
            for n, truth_mm in zip(noise, (0.1, 0.3), strict=True):
                assert n["unit"] == "mm" and abs(n["sigma"] / truth_mm - 1) < 0.2, noise
                assert not n["kinematics_disagree"]
            assert 0.08 < noise[1]["weight"] < 0.14 and rep["diagnosis"] == []
    capsys.readouterr()
    assert errors["weighed"] <= errors["first alone"] < errors["one level"], errors


def test_the_joint_that_changed_between_sessions_is_named_and_freed(tmp_path, capsys):
    """The same offset7 and poses in two sessions, joint4's origin turned by 3 mrad before the
    second (a repair): the diagnosis names both sessions' kinematics as disagreeing, and
    joint4 first among the joints whose own values the rows ask for (report.json
    sessions[k].noise.differing_joints, the message); ``--per-session auto`` then gives
    joint4 a placement of its own per session, and finds the turn."""
    spec = robot("offset7")
    base = dict(seed=4, tool_frame=spec.tool_frame, sweep_count=0, n_random=30, n_heldout=2,
                observations="points")
    simulate(spec.urdf, tmp_path / "a", SimulationOptions(**base))
    simulate(spec.urdf, tmp_path / "b", SimulationOptions(
        **base, joint_moved=(3, 0.0, 0.0, 0.0, 0.003, 0.0, 0.0)))
    out = tmp_path / "fit"
    code = main(["fit", "offset7", str(tmp_path / "a" / "captures"),
                 str(tmp_path / "b" / "captures"), "-o", str(out)])
    capsys.readouterr()
    rep = json.loads((out / "report.json").read_text())
    assert code in (0, 3)
    told = [d for d in rep["diagnosis"] if d["kind"] == "session_kinematics"]
    assert told and all(d["joints"][0] == "joint4" for d in told), told
    differ = rep["sessions"][1]["noise"]["differing_joints"]
    assert differ[0]["joint"] == "joint4" and differ[0]["p_value"] < 1e-3
    assert "joint4 (F = " in told[0]["message"]

    # --per-session auto frees joint4 alone (one joint a round, while a session disagrees),
    # finds its turn within 3 sigma, and each session's rows are then fitted by its own
    # kinematics: at the noise (0.1 mm a point) where the shared kinematics leave more
    per = tmp_path / "per"
    code = main(["fit", "offset7", str(tmp_path / "a" / "captures"),
                 str(tmp_path / "b" / "captures"), "-o", str(per), "--per-session", "auto"])
    capsys.readouterr()
    assert code == 0
    rep = json.loads((per / "report.json").read_text())
    assert rep["per_session"]["from_diagnosis"] == ["joint4"], rep["per_session"]
    assert [r["disagree"] for r in rep["per_session"]["rounds"]] == [True, False]
    assert not [d for d in rep["diagnosis"] if d["kind"] == "session_kinematics"]
    turn = next(p for p in rep["parameters"] if p["name"] == "joint4@a.rx")
    assert turn["kind"] == "session_joint" and turn["joint"] == "joint4"
    assert abs(turn["estimate"] + 0.003) < 3 * turn["std"] < 1e-3, turn
    # the last session's kinematics are calibrated.urdf's, the first's add its change
    assert rep["sessions"][1]["joints"]["joint4"]["rx"]["change"] == 0.0
    own = rep["sessions"][0]["joints"]["joint4"]["rx"]
    assert abs(own["value"] - rep["sessions"][1]["joints"]["joint4"]["rx"]["value"]
               - turn["estimate"]) < 1e-12
    rms = {}
    for fit in ("fit", "per"):
        for s in ("a", "b"):  # evaluate finds the session by its folder, named alike
            ev = tmp_path / f"ev-{fit}-{s}.json"
            assert main(["evaluate", "offset7", str(tmp_path / s / "captures"), "--calibration",
                         str(tmp_path / fit / "report.json"), "-o", str(ev)]) == 0
            e = json.loads(ev.read_text())
            assert e["placement"] == f"session {s}"
            rms[fit, s] = e["after"]["position_mm"]["rms"]
    capsys.readouterr()
    assert max(rms["per", "a"], rms["per", "b"]) < 0.2 < min(rms["fit", "a"], rms["fit", "b"]), rms
    # calibrated.urdf, given to evaluate, is the last session's chain: the first's change added
    ev = tmp_path / "ev-urdf.json"
    assert main(["evaluate", str(per / "calibrated.urdf"), str(tmp_path / "a" / "captures"),
                 "--calibration", str(per / "report.json"), "-o", str(ev)]) == 0
    e = json.loads(ev.read_text())
    assert e["urdf"] == "calibrated" and abs(e["after"]["position_mm"]["rms"]
                                              - rms["per", "a"]) < 1e-6
    # check judges a tracker's rows by the error expected at its markers (accuracy.captured.
    # rows), not at the tool frame's origin, where the flange's slide along joint7 is bounded by
    # its tolerance alone (over a millimetre) and rows judged by it would pass whatever they
    # showed
    cap = rep["accuracy"]["captured"]
    assert cap["rows"]["point"] == "the markers' centroid"
    assert cap["rows"]["expected_rms_mm"] < 0.25 < 1.0 < cap["expected_rms_mm"], cap
    assert main(["check", "offset7", str(tmp_path / "a" / "captures"), "--calibration",
                 str(per / "report.json"), "-o", str(tmp_path / "chk")]) == 0
    res = json.loads((tmp_path / "chk" / "check.json").read_text())["residual_mm"]
    assert res["calibration"] == cap["rows"]["expected_rms_mm"] and res["limit"] < 0.3, res
    # what a fit of one session, or with terms, cannot take is refused by name
    for extra, word in ((["--per-session", "joint9"], "joint9"),
                        (["--per-session", "joint4.qq"], "qq"),
                        (["--per-session", "joint4", "--model", "full"], "--model full")):
        code = main(["fit", "offset7", str(tmp_path / "a" / "captures"),
                     str(tmp_path / "b" / "captures"), "-o", str(tmp_path / "bad"), *extra])
        assert code == 2 and word in capsys.readouterr().err
    code = main(["fit", "offset7", str(tmp_path / "a" / "captures"), "-o", str(tmp_path / "bad"),
                 "--per-session", "joint4"])
    assert code == 2 and "several capture folders" in capsys.readouterr().err


def test_a_reading_outside_the_limits_names_its_own_sessions_file(tmp_path, capsys):
    """Two tracker sessions, a joint reading of the second beyond the URDF's limits: exit 2
    naming that session's points.csv (not a path made of both folders) and the row."""
    spec = robot("offset7")
    base = dict(seed=4, tool_frame=spec.tool_frame, sweep_count=0, n_random=10, n_heldout=2,
                observations="points")
    for name in ("a", "b"):
        simulate(spec.urdf, tmp_path / name, SimulationOptions(**base))
    table = tmp_path / "b" / "captures" / "points.csv"
    rows = [r.split(",") for r in table.read_text().splitlines()]
    col = rows[0].index("joint1")
    first = rows[1][0]
    for r in rows[1:]:
        if r[0] == first:
            r[col] = "9.0"
    table.write_text("\n".join(",".join(r) for r in rows) + "\n")
    code = main(["fit", "offset7", str(tmp_path / "a" / "captures"),
                 str(tmp_path / "b" / "captures"), "-o", str(tmp_path / "fit")])
    err = capsys.readouterr().err
    assert code == 2 and f"{table}, row 'b/{first}', joint 'joint1'" in err, err
    assert " + " not in err


def test_per_session_auto_may_free_a_joint_the_report_does_not_name():
    """A session's per-joint F tests (pincal.identify.variance.differing_joints): joint a's
    own values remove a large share of the residual (F ~ 390), joint b's a little (p 3.4e-3,
    as the Motoman grid's r_b). The report names a alone (p < DISAGREE_P = 1e-3); ``--per-session
    auto`` may free b too (p < SELECT_P = 1e-2); at the noise alone a joint is freed in about
    one draw in a hundred (the test's level: the F distribution is the right one)."""
    from pincal.identify.variance import DISAGREE_P, SELECT_P, differing_joints

    J = np.random.default_rng(0).normal(size=(300, 4))  # columns: a placement, a, b, b
    noise = np.random.default_rng(1).normal(size=300)
    of = [None, "a", "b", "b"]
    r = noise + J[:, 1] + 0.04 * J[:, 3]
    named = differing_joints([(r, J)], of)[0]
    free = differing_joints([(r, J)], of, SELECT_P)[0]
    assert [d[0] for d in named] == ["a"] and [d[0] for d in free] == ["a", "b"]
    assert DISAGREE_P < free[1][2] < SELECT_P and abs(free[1][2] - 3.4e-3) < 2e-4
    assert free[0][1] > 300 and named[0] == free[0]
    rng = np.random.default_rng(2)
    draws = [differing_joints([(rng.normal(size=300) + 0.3 * J[:, 0], J)], of, SELECT_P)[0]
             for _ in range(1000)]
    rate = {j: sum(any(d[0] == j for d in got) for got in draws) / 1000 for j in "ab"}
    assert all(0.004 < v < 0.02 for v in rate.values()), rate
