"""The command line on bad input: exit status 2, the culprit named, no traceback, inputs intact.

Most cases call pincal.cli.main in-process (its return value is the exit status); one runs the
real `python -m pincal` to check the status the shell sees.
"""

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.vision.render import write_png

URDF = robot("offset7").urdf


def tree_digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(Path(root).rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture
def captures(tmp_path, sim_offset7):
    """A copy of the session's captures with only the first 12 robot images (fast to detect)."""
    src = sim_offset7 / "captures"
    dst = tmp_path / "captures"
    (dst / "images").mkdir(parents=True)
    lines = (src / "joints.csv").read_text().splitlines()
    keep = lines[:13]
    for line in keep[1:]:
        name = line.split(",")[0]
        shutil.copy(src / "images" / name, dst / "images" / name)
    (dst / "joints.csv").write_text("\n".join(keep) + "\n")
    shutil.copy(src / "capture.yaml", dst / "capture.yaml")
    held = sim_offset7 / "heldout" / "capture.yaml"  # K and dist given: no intrinsics images
    (dst / "capture.yaml").write_text(held.read_text())
    return dst


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err + out
    return code, err


def check(capsys, captures, tmp_path, expect, *extra, urdf=URDF, out=None):
    before = tree_digest(captures)
    urdf_before = Path(urdf).read_bytes() if Path(urdf).is_file() else None
    code, err = run(capsys, "fit", urdf, captures, "-o", out or tmp_path / "out", *extra)
    assert code == 2, err
    for e in expect:
        assert e in err, err
    assert tree_digest(captures) == before
    if urdf_before is not None:
        assert Path(urdf).read_bytes() == urdf_before
    return err


def test_missing_capture_yaml(capsys, captures, tmp_path):
    (captures / "capture.yaml").unlink()
    check(capsys, captures, tmp_path, ["capture.yaml", "missing"])


def test_unreadable_joints_csv(capsys, captures, tmp_path):
    (captures / "joints.csv").unlink()
    check(capsys, captures, tmp_path, ["joints.csv", "missing"])


def test_malformed_yaml(capsys, captures, tmp_path):
    (captures / "capture.yaml").write_text("board: {type: chessboard\ncamera: [")
    check(capsys, captures, tmp_path, ["capture.yaml", "line", "column"])


def test_missing_board(capsys, captures, tmp_path):
    import yaml

    doc = yaml.safe_load((captures / "capture.yaml").read_text())
    del doc["board"]
    (captures / "capture.yaml").write_text(yaml.safe_dump(doc))
    check(capsys, captures, tmp_path, ["capture.yaml", "key 'board'", "missing"])


def test_joint_not_in_urdf_lists_valid(capsys, captures, tmp_path):
    p = captures / "joints.csv"
    p.write_text(p.read_text().replace("joint3", "elbow", 1))
    check(capsys, captures, tmp_path, ["'elbow'", "joint3", "joints.csv"])


def test_misspelt_joint_is_refused_before_the_heavy_libraries(captures, tmp_path):
    """The URDF's joint names are read with the standard library's XML parser: a misspelt
    header exits 2 before the image search starts and before SciPy and Pinocchio load."""
    p = captures / "joints.csv"
    p.write_text(p.read_text().replace("joint3", "elbow", 1))
    script = ("import sys; from pincal.cli import main; "
              f"rc = main(['fit', {str(URDF)!r}, {str(captures)!r}, '-o', "
              f"{str(tmp_path / 'out')!r}]); "
              "print(sorted(m for m in ('scipy', 'pinocchio', 'cv2') if m in sys.modules)); "
              "sys.exit(rc)")
    run_ = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run_.returncode == 2, run_.stderr
    assert "column 'elbow' names no joint of offset7.urdf" in run_.stderr
    assert "joint 'joint3' is on the chain to 'flange' but has no column" in run_.stderr
    assert run_.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("bad,expect", [("abc", "'abc' is not a number"), ("nan", "nan"),
                                        (None, "expected 8 values")])
def test_bad_rows(capsys, captures, tmp_path, bad, expect):
    p = captures / "joints.csv"
    lines = p.read_text().splitlines()
    cells = lines[3].split(",")
    if bad is None:
        lines[3] = ",".join(cells[:4])
    else:
        cells[2] = bad
        lines[3] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    check(capsys, captures, tmp_path, ["joints.csv, line 4", expect])


def test_missing_image(capsys, captures, tmp_path):
    name = sorted((captures / "images").iterdir())[4]
    name.unlink()
    check(capsys, captures, tmp_path, [name.name, "not found"])


def test_corrupt_image(capsys, captures, tmp_path):
    name = sorted((captures / "images").iterdir())[2]
    name.write_bytes(b"\x89PNG but not really")
    check(capsys, captures, tmp_path, [name.name, "corrupt"])


def test_tool_frame_not_in_urdf(capsys, captures, tmp_path):
    p = captures / "capture.yaml"
    p.write_text(p.read_text().replace("tool_frame: flange", "tool_frame: tool_flange"))
    check(capsys, captures, tmp_path, ["'tool_flange'", "flange", "offset7.urdf"])


def test_malformed_urdf(capsys, captures, tmp_path):
    bad = tmp_path / "arm.urdf"
    bad.write_text("<robot name='arm'><link name='a'></robot")
    check(capsys, captures, tmp_path, ["arm.urdf"], urdf=bad)


def test_missing_urdf(capsys, captures, tmp_path):
    check(capsys, captures, tmp_path, ["nope.urdf", "no such file"], urdf=tmp_path / "nope.urdf")


def test_no_board_found(capsys, captures, tmp_path):
    for p in (captures / "images").iterdir():
        write_png(p, np.full((1080, 1920), 100, np.uint8))
    check(capsys, captures, tmp_path, ["found in none", "capture.yaml"])


def test_too_few_boards(capsys, captures, tmp_path):
    imgs = sorted((captures / "images").iterdir())
    for p in imgs[3:]:
        write_png(p, np.full((1080, 1920), 100, np.uint8))
    check(capsys, captures, tmp_path, ["found in 3 robot images", "at least 6"])


def test_joint_readings_in_degrees(capsys, captures, tmp_path):
    """joints.csv written in degrees: refused, naming the row, joint, value and limits."""
    path = captures / "joints.csv"
    lines = path.read_text().splitlines()
    rows = [lines[0]] + [",".join([c[0]] + [repr(float(np.degrees(float(v)))) for v in c[1:]])
                         for c in (line.split(",") for line in lines[1:])]
    path.write_text("\n".join(rows) + "\n")
    err = check(capsys, captures, tmp_path, ["joints.csv", "outside the joint's limits",
                                             "look like degrees", "radians"])
    assert "row '" in err and "joint '" in err and "[-3.14159, 3.14159] rad" in err


@pytest.mark.parametrize("edit,expect", [
    (("mount: eye-to-hand", "mout: eye-in-hand"), ["key 'mout'", "did you mean 'mount'?"]),
    (("square_size:", "sqare_size:"), ["key 'board.sqare_size'", "did you mean 'square_size'?"]),
    (("image_size:", "image_size: [1920, 1080]\n  focal:"), ["key 'camera.focal'"]),
])
def test_unknown_capture_yaml_key_names_the_nearest(capsys, captures, tmp_path, edit, expect):
    y = captures / "capture.yaml"
    text = y.read_text()
    assert edit[0] in text
    if edit[0] == "image_size:":  # a key added under camera:
        text = text.replace("camera:\n", "camera:\n  focal: 1000\n")
    else:
        text = text.replace(edit[0], edit[1])
    y.write_text(text)
    check(capsys, captures, tmp_path, ["capture.yaml", *expect])


def test_option_conflicts_refused_before_any_image_is_decoded(capsys, captures, tmp_path):
    """--params paper with an eye-in-hand rig, or with --refine-intrinsics: refused first, even
    though every image is corrupt (detection would otherwise fail on the first one)."""
    for p in (captures / "images").iterdir():
        p.write_bytes(b"not a png")
    check(capsys, captures, tmp_path, ["--params paper", "--refine-intrinsics"], "--params",
          "paper", "--refine-intrinsics")
    check(capsys, captures, tmp_path, ["--refine-intrinsics", "--hold-intrinsics", "opposite"],
          "--refine-intrinsics", "--hold-intrinsics")
    y = captures / "capture.yaml"
    y.write_text(y.read_text().replace("mount: eye-to-hand", "mount: eye-in-hand"))
    check(capsys, captures, tmp_path, ["--params paper", "eye-in-hand"], "--params", "paper")


def test_output_inside_captures(capsys, captures, tmp_path):
    check(capsys, captures, tmp_path, ["inside the input folder"], out=captures / "out")
    check(capsys, captures, tmp_path, ["inside the input folder"], out=captures)


def test_output_overwriting_the_urdf(capsys, captures, tmp_path):
    urdf = tmp_path / "calibrated.urdf"
    urdf.write_bytes(URDF.read_bytes())
    check(capsys, captures, tmp_path, ["would overwrite"], urdf=urdf, out=tmp_path)


def test_an_output_folder_that_cannot_be_written_is_refused_before_detection(capsys, captures,
                                                                             tmp_path):
    """An OUT through a file, or on a file system that makes no folders (/proc): exit 2 naming
    OUT, before any image is decoded (every image is corrupt, so detection would fail first),
    and nothing is left behind."""
    for p in (captures / "images").iterdir():
        p.write_bytes(b"not a png")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    outs = [blocker / "out" / "deeper"] + ([Path("/proc/pincal-out")] if Path("/proc/self").is_dir()
                                           else [])
    for out in outs:
        err = check(capsys, captures, tmp_path, [str(out), "cannot be written"], out=out)
        assert "corrupt" not in err and "internal error" not in err
    assert not (blocker / "out").exists() and blocker.read_text() == ""


def test_the_writability_probe_leaves_nothing_behind(tmp_path):
    from pincal.outputs.folder import check_writable

    check_writable(tmp_path / "a" / "b" / "c")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()
    check_writable(tmp_path / "kept")
    assert list((tmp_path / "kept").iterdir()) == []


@pytest.mark.parametrize("field, value", [("pixels", float("nan")), ("joints", float("nan")),
                                          ("camera_T_board", float("inf"))])
def test_a_non_finite_number_in_observations_json_names_its_row_and_field(capsys, fit_offset7,
                                                                          tmp_path, field, value):
    import json

    d = json.loads((fit_offset7[2] / "observations.json").read_text())
    i = next(k for k, r in enumerate(d["rows"]) if r["found"] and k > 2)
    row = d["rows"][i]
    if field == "pixels":
        row["pixels"][4][1] = value
    elif field == "joints":
        row["joints"][2] = value
    else:
        row["camera_T_board"][0][3] = value
    f = tmp_path / "observations.json"
    f.write_text(json.dumps(d))  # json writes NaN and Infinity, and reads them back
    before = f.read_bytes()
    code, err = run(capsys, "fit", URDF, "--observations", f, "-o", tmp_path / "out")
    assert code == 2, err
    assert f"rows[{i}].{field}" in err and f"row {i} ('{row['name']}')" in err, err
    assert "not finite" in err and "internal error" not in err
    assert f.read_bytes() == before and not (tmp_path / "out").exists()


def test_real_exit_status_and_stderr(captures, tmp_path):
    (captures / "capture.yaml").unlink()
    p = subprocess.run([sys.executable, "-m", "pincal", "fit", str(URDF), str(captures), "-o",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2
    assert "capture.yaml" in p.stderr and "Traceback" not in p.stderr


PAPER_DH = {"d": [85, 85, 350, 100, 300, 64, 42],  # [mm], the paper's Tables 1 and 4
            "alpha": [-90, -90, 90, -90, -90, 90, 0]}  # [deg], Table 4's ideal signs


def test_info_shows_the_papers_table(capsys):
    """info reads the D-H table back off the URDF's geometry: the paper's offset arm."""
    code = main(["info", str(URDF), "--tool-frame", "flange"])
    out = capsys.readouterr().out
    assert code == 0
    block = out.split("classic D-H")[1].split("modified D-H")[0]
    rows = [line.split() for line in block.splitlines() if line.startswith("joint")]
    assert [r[0] for r in rows] == [f"joint{k}" for k in range(1, 8)]
    np.testing.assert_allclose([float(r[2]) for r in rows], PAPER_DH["d"], atol=1e-3)
    np.testing.assert_allclose([float(r[4]) for r in rows], PAPER_DH["alpha"], atol=1e-3)
    assert "revolute" in out and "-180.0" in out and " deg" in out
    # a known robot's name works where no such file exists (a non-editable install)
    assert main(["info", "offset7", "--tool-frame", "flange"]) == 0
    assert capsys.readouterr().out == out


def test_info_shows_prismatic_limits_in_mm(capsys, tmp_path):
    text = URDF.read_text().replace('type="revolute"', 'type="prismatic"', 1)
    lim = text.split('type="prismatic"', 1)[1].split("<limit", 1)[1].split("/>", 1)[0]
    text = text.replace(lim, ' lower="-0.25" upper="0.5" effort="10" velocity="1" ', 1)
    (tmp_path / "slide.urdf").write_text(text)
    assert main(["info", str(tmp_path / "slide.urdf"), "--tool-frame", "flange"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines()
               if line.strip().startswith("joint1 "))
    assert row.split()[1:] == ["prismatic", "-250.0", "500.0", "mm"], row


@pytest.mark.parametrize("cmd", ["fit", "evaluate", "simulate", "demo", "info", "plan"])
def test_help(capsys, cmd):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out and f"python -m pincal {cmd}" in out


def test_every_fit_and_plan_option_has_a_flag_or_a_reason():
    """options.py is the one home of the knobs: each has a flag (parsed onto it) or a reason."""
    from dataclasses import fields

    from pincal.cli import build_parser, options_from
    from pincal.options import FitOptions, PlanOptions, documented_fields, flag_of

    docs = (Path(__file__).resolve().parent.parent / "docs" / "commands.md").read_text()
    for cls, argv in ((FitOptions, ["fit", "u.urdf", "caps", "-o", "out"]),
                      (PlanOptions, ["plan", "u.urdf", "--capture", "c.yaml", "--calibration",
                                     "r.json", "-o", "p.csv"])):
        for name, _default, flag, help_, why in documented_fields(cls):
            assert help_ and (flag or why), name
            assert f"`{name}`" in docs, f"docs/commands.md does not list {name}"
        # the defaults parse back to the dataclass's defaults, one to one
        assert options_from(build_parser().parse_args(argv), cls) == cls()
        for f in fields(cls):
            flag = flag_of(f)
            if (flag is None or isinstance(f.default, (bool, str, tuple))
                    or f.metadata["kind"] is str):
                continue
            value = f.default * 2 if f.default else 1
            got = options_from(build_parser().parse_args(argv + [flag, str(value)]), cls)
            assert getattr(got, f.name) == value, f.name


def test_python_m_pincal_beside_a_folder_named_pincal(tmp_path):
    """From the folder holding a clone named pincal, python -m pincal still runs pincal."""
    (tmp_path / "pincal").mkdir()
    p = subprocess.run([sys.executable, "-m", "pincal", "info", "offset7", "--tool-frame",
                        "flange"], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "classic D-H" in p.stdout and "joint7" in p.stdout


def test_a_mimic_joint_is_calibrated(capsys, captures, tmp_path):
    """A URDF whose joint7 mimics joint6: info says so, a joints.csv column for it is refused
    (its reading follows joint6's); simulate writes no column for it, and the fit calibrates its
    placement like any joint's (its parameters in report.json, each one held with a reason:
    its offset merged into the target's placement as for any last joint; its origin corrected
    in calibrated.urdf, which still couples it)."""
    from test_jacobians import mimic_urdf

    urdf = mimic_urdf(tmp_path)
    assert main(["info", str(urdf), "--tool-frame", "flange"]) == 0
    assert "joint7: mimics joint6 (q = 0.5 q_joint6 + 0.1" in capsys.readouterr().out
    check(capsys, captures, tmp_path, ["joint 'joint7' mimics 'joint6'", "leave it out"],
          urdf=urdf)
    # simulate and fit: joint7 has no column, its placement is fitted, its <mimic> kept
    assert main(["simulate", str(urdf), str(tmp_path / "sim"), "--tool-frame", "flange",
                 "--observations", "poses", "--random", "30", "--heldout", "5"]) == 0
    assert (tmp_path / "sim" / "captures" / "poses.csv").read_text().split("\n")[0].endswith(
        "joint5,joint6")
    assert main(["fit", str(urdf), str(tmp_path / "sim" / "captures"), "-o",
                 str(tmp_path / "fit")]) == 0
    import json


    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    mine = [p for p in rep["parameters"] if p["joint"] == "joint7"]
    assert sum(p["identifiable"] for p in mine) >= 2, mine  # the last joint: the rest merge
    fixed = rep["identifiability"]["fixed"]  # (its offset into the target's placement) or
    assert all(fixed[p["name"]] for p in mine if not p["identifiable"])  # are seen weakly
    assert "tool_T_board" in fixed["joint7.rz"]
    assert rep["errors"]["after"]["position_mm"]["mean"] < 0.25
    cal = (tmp_path / "fit" / "calibrated.urdf").read_text()
    block = cal[cal.index('<joint name="joint7"'):]
    block = block[:block.index("</joint>")]
    nominal = urdf.read_text()
    nominal = nominal[nominal.index('<joint name="joint7"'):]
    assert block != nominal[:nominal.index("</joint>")] and "<mimic" in block
    from pincal.model.chain import KinematicModel

    kin = KinematicModel.from_urdf(tmp_path / "fit" / "calibrated.urdf", "flange")
    assert kin.mimics == {"joint7": ("joint6", 0.5, 0.1)}  # the calibrated URDF still couples


def test_realism_flag(tmp_path, capsys):
    """--realism KEY=VALUE: the strengths reach the simulator; an unknown key or a negative
    strength is bad input naming the flag."""
    from pincal.cli import build_parser, simulation_options

    args = build_parser().parse_args(["simulate", "offset7", str(tmp_path / "s"), "--realism",
                                      "jpeg_quality=70,cable_p=0"])
    real = simulation_options(args).realism
    assert real.jpeg_quality == 70 and real.cable_p == 0 and real.glare > 0
    args = build_parser().parse_args(["simulate", "offset7", str(tmp_path / "s"), "--realism"])
    assert simulation_options(args).realism.jpeg_quality == 90
    args = build_parser().parse_args(["simulate", "offset7", str(tmp_path / "s")])
    assert simulation_options(args).realism is None
    for bad in ("jpg=70", "glare=-1", "glare=lots"):
        code = main(["simulate", "offset7", str(tmp_path / "s"), "--realism", bad])
        err = capsys.readouterr().err
        assert code == 2 and "--realism" in err and "Traceback" not in err
    assert not (tmp_path / "s").exists()


def test_a_folder_named_like_a_robot_does_not_hide_it(capsys, tmp_path, monkeypatch):
    """`fit panda ...` run where an earlier fit wrote ./panda/: the name still means the robot;
    a folder that is no robot's name is refused as a folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "offset7").mkdir()
    assert main(["info", "offset7", "--tool-frame", "flange"]) == 0
    assert "joint7" in capsys.readouterr().out
    (tmp_path / "arm").mkdir()
    code, err = run(capsys, "info", "arm", "--tool-frame", "flange")
    assert code == 2 and "arm: a folder, not a URDF file" in err
