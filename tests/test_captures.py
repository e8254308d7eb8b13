"""The capture folder reader: every error names the file and the line, column or key at fault."""

import numpy as np
import pytest

from pincal.errors import CaptureError, JointNameError
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel

YAML = """board:
  type: chessboard
  inner_corners: [9, 6]
  square_size: 0.03
camera:
  image_size: [1920, 1080]
tool_frame: flange
mount: eye-to-hand
"""
HEADER = "image," + ",".join(f"joint{i}" for i in range(1, 8))


def make(tmp_path, yaml_text=YAML, rows=None, header=HEADER, images=("a.png", "b.png")):
    root = tmp_path / "cap"
    (root / "images").mkdir(parents=True)
    for name in images:
        (root / "images" / name).write_bytes(b"\x89PNG")
    if yaml_text is not None:
        (root / "capture.yaml").write_text(yaml_text)
    if rows is None:
        rows = [f"{n}," + ",".join(["0.1"] * 7) for n in images]
    if header is not None:
        (root / "joints.csv").write_text("\n".join([header, *rows]) + "\n")
    return root


def error_of(root):
    with pytest.raises(CaptureError) as e:
        read_capture(root)
    return str(e.value)


def test_valid_folder(tmp_path):
    cap = read_capture(make(tmp_path))
    assert cap.images == ("a.png", "b.png")
    assert cap.board.cols == 9 and cap.board.rows == 6 and cap.board.square_size == 0.03
    assert cap.joint_table.shape == (2, 7)
    assert cap.warnings  # no K and no intrinsics/: said so
    kin = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    np.testing.assert_array_equal(cap.joint_values(kin), 0.1)


def test_missing_yaml(tmp_path):
    assert "capture.yaml: missing" in error_of(make(tmp_path, yaml_text=None))


def test_malformed_yaml_has_line_and_column(tmp_path):
    msg = error_of(make(tmp_path, yaml_text="board: [1, 2\ncamera: {"))
    assert "capture.yaml" in msg and "line" in msg and "column" in msg


@pytest.mark.parametrize("old,new,key", [
    ("  type: chessboard\n", "", "board.type"),
    ("  square_size: 0.03\n", "  square_size: -1\n", "board.square_size"),
    ("  type: chessboard\n", "  type: checkers\n", "board.type"),
    ("  inner_corners: [9, 6]\n", "  inner_corners: [8, 6]\n", "board.inner_corners"),
    ("  inner_corners: [9, 6]\n", "  inner_corners: [9]\n", "board.inner_corners"),
    ("tool_frame: flange\n", "", "tool_frame"),
    ("mount: eye-to-hand\n", "mount: on-the-wall\n", "mount"),
    ("  image_size: [1920, 1080]\n", "  image_size: [1920, 1080]\n  K: [[1, 0], [0, 1]]\n",
     "camera.K"),
    ("  image_size: [1920, 1080]\n",
     "  image_size: [1920, 1080]\n  K: [[1000, 0, 960], [0, 1000, 540], [0, 0, 1]]\n",
     "camera.dist"),
])
def test_yaml_key_errors(tmp_path, old, new, key):
    assert old in YAML
    msg = error_of(make(tmp_path, yaml_text=YAML.replace(old, new)))
    assert f"key '{key}'" in msg, msg


def test_symmetric_chessboard_is_refused_with_reason(tmp_path):
    msg = error_of(make(tmp_path, yaml_text=YAML.replace("[9, 6]", "[8, 6]")))
    assert "180" in msg and "ChArUco" in msg


def test_charuco_dictionary(tmp_path):
    text = YAML.replace("  type: chessboard\n  inner_corners: [9, 6]\n",
                        "  type: charuco\n  squares: [10, 7]\n  marker_size: 0.022\n"
                        "  dictionary: DICT_5X5_100\n")
    cap = read_capture(make(tmp_path, yaml_text=text))
    assert cap.board.type == "charuco" and (cap.board.cols, cap.board.rows) == (9, 6)
    msg = error_of(make(tmp_path / "x", yaml_text=text.replace("DICT_5X5_100", "DICT_9X9")))
    assert "board.dictionary" in msg and "DICT_5X5_100" in msg


def test_missing_joints_csv(tmp_path):
    assert "joints.csv: missing" in error_of(make(tmp_path, header=None))


def test_header_must_start_with_image(tmp_path):
    msg = error_of(make(tmp_path, header=HEADER.replace("image", "file")))
    assert "joints.csv, line 1, column 1" in msg


def test_duplicate_joint_column(tmp_path):
    msg = error_of(make(tmp_path, header=HEADER + ",joint3",
                        rows=["a.png," + ",".join(["0"] * 8), "b.png," + ",".join(["0"] * 8)]))
    assert "line 1" in msg and "joint3" in msg and "twice" in msg


def test_short_row(tmp_path):
    msg = error_of(make(tmp_path, rows=["a.png," + ",".join(["0"] * 7), "b.png,0,0"]))
    assert "joints.csv, line 3" in msg and "expected 8 values, got 3" in msg


def test_non_numeric_value(tmp_path):
    msg = error_of(make(tmp_path, rows=["a.png,0,0,abc,0,0,0,0", "b.png," + ",".join(["0"] * 7)]))
    assert "line 2, column joint3" in msg and "'abc' is not a number" in msg


def test_nan_value(tmp_path):
    msg = error_of(make(tmp_path, rows=["a.png," + ",".join(["0"] * 7), "b.png,0,0,0,0,nan,0,0"]))
    assert "line 3, column joint5" in msg and "nan" in msg


def test_missing_image(tmp_path):
    msg = error_of(make(tmp_path, rows=["a.png," + ",".join(["0"] * 7),
                                        "c.png," + ",".join(["0"] * 7)]))
    assert "line 3, column image" in msg and "'c.png' not found" in msg


def test_duplicate_image(tmp_path):
    msg = error_of(make(tmp_path, rows=["a.png," + ",".join(["0"] * 7),
                                        "a.png," + ",".join(["0"] * 7)]))
    assert "line 3" in msg and "twice" in msg


def test_no_rows(tmp_path):
    assert "no rows" in error_of(make(tmp_path, rows=[]))


def test_unknown_joint_name_lists_valid_ones(tmp_path):
    cap = read_capture(make(tmp_path, header=HEADER.replace("joint7", "wrist")))
    kin = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    with pytest.raises(JointNameError) as e:
        cap.joint_values(kin)
    assert "'wrist'" in str(e.value) and "joint7" in str(e.value) and "joints.csv" in str(e.value)


def test_a_missing_column_of_the_chain_is_named_as_missing(tmp_path):
    """A Unitree G1's left wrist: the waist's joints sit on the chain from the pelvis, and a
    table without their columns is told so, with the columns the chain needs (not that they
    are no joints of the chain)."""
    from pincal.errors import MissingColumnError
    from pincal.inputs.robots import example_robot_data_dir

    urdf = example_robot_data_dir() / "g1_description" / "urdf" / "g1_29dof_rev_1_0.urdf"
    kin = KinematicModel.from_urdf(urdf, "left_wrist_yaw_link")
    names = [n for n in kin.joint_names if not n.startswith("waist")]
    with pytest.raises(MissingColumnError) as e:
        kin.column_indices(names, "poses.csv header")
    msg = str(e.value)
    assert "joint 'waist_yaw_joint' is on the chain from 'pelvis' to 'left_wrist_yaw_link'" in msg
    assert "has no column" in msg and "waist_roll_joint, waist_pitch_joint" in msg
    assert "the chain needs the columns: waist_yaw_joint" in msg and "not a movable" not in msg


@pytest.mark.parametrize("style", ["bom-crlf", "semicolon"])
def test_csv_as_spreadsheets_write_it(tmp_path, style):
    """Excel's "CSV UTF-8" (a byte-order mark, CRLF) and a European spreadsheet's (';' and
    decimal commas) read as the plain file."""
    rows = ["a.png," + ",".join(["0.125"] * 7), "b.png," + ",".join(["-0.5"] * 7)]
    plain = read_capture(make(tmp_path / "plain", rows=rows))
    root = make(tmp_path / style, rows=rows)
    text = (root / "joints.csv").read_text()
    if style == "bom-crlf":
        data = b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode()
    else:
        data = "\r\n".join(ln.replace(",", ";").replace("0.", "0,")
                           for ln in text.splitlines()).encode()
    (root / "joints.csv").write_bytes(data)
    cap = read_capture(root)
    assert cap.joint_header == plain.joint_header and cap.images == plain.images
    assert np.array_equal(cap.joint_table, plain.joint_table)


def test_every_table_reads_a_byte_order_mark(tmp_path):
    from pincal.inputs.csvfiles import read_csv_rows
    from pincal.inputs.measurements import read_points_csv, read_poses_csv
    from pincal.inputs.toolposes import read_tool_poses

    bom = b"\xef\xbb\xbf"
    (tmp_path / "points.csv").write_bytes(bom + b"id,point,x,y,z,j1\r\nr0,m0,0.1,0.2,0.3,0.5\r\n")
    assert read_points_csv(tmp_path / "points.csv").points.shape == (1, 3)
    (tmp_path / "poses.csv").write_bytes(bom + b"id,x,y,z,qw,qx,qy,qz,j1\r\n"
                                         b"r0,0,0,1,1,0,0,0,0.5\r\n")
    assert read_poses_csv(tmp_path / "poses.csv").poses.shape == (1, 4, 4)
    (tmp_path / "tool_poses.csv").write_bytes(bom + b"image,x,y,z,qw,qx,qy,qz\r\n"
                                              b"a.png,0,0,1,1,0,0,0\r\n")
    names, poses = read_tool_poses(tmp_path / "tool_poses.csv", None)
    assert names == ("a.png",) and poses.shape == (1, 4, 4)
    (tmp_path / "task.csv").write_bytes(bom + b"id;j1\r\np1;0,25\r\n")
    assert read_csv_rows(tmp_path / "task.csv", "task pose", "id,<joint>") == [
        ["id", "j1"], ["p1", "0.25"]]
