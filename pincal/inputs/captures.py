"""A capture folder (docs/spec.md section 1) read and validated; no image is decoded here.

Every problem raises :class:`pincal.errors.CaptureError` naming the file and the line, column or
key at fault. Joint names are checked against the URDF later, by the kinematic model.
"""

from __future__ import annotations

import csv
import difflib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from ..board import DICTIONARIES, BoardSpec, symmetric_chessboard_problem
from ..errors import CaptureError, InputError
from ..model.placement import MOUNTS
from .csvfiles import number_value, read_joints_csv
from .held import with_held
from .measurements import read_points_csv, read_poses_csv

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
OBSERVATIONS = ("images", "poses", "points")
TOP_KEYS = ("board", "camera", "tool_frame", "mount", "observations", "position_std",
            "orientation_std", "initial_guess", "recording", "workcell", "clearance", "session",
            "targets", "sensor_frame", "tolerances", "held_joints")
"""capture.yaml's keys (docs/spec.md section 1); any other is refused."""
LATER_KEYS = ()
"""Keys of docs/spec.md that this version does not read yet: refused, saying so, rather than
ignored (none now)."""
RECORDING_KEYS = ("path", "image_topic", "joint_topic", "camera_info_topic", "still")
STILL_KEYS = ("max_joint_speed", "window")
BOARD_KEYS = {"chessboard": ("type", "inner_corners", "square_size"),
              "charuco": ("type", "squares", "square_size", "marker_size", "dictionary",
                          "first_id")}
CAMERA_KEYS = ("image_size", "K", "dist", "name")
GUESS_KEYS = {"eye-to-hand": ("camera_T_base", "tool_T_board"),
              "eye-in-hand": ("tool_T_camera", "base_T_board")}
"""Optional initial placements in capture.yaml's ``initial_guess`` (4x4 [m]), per mount."""


@dataclass(frozen=True)
class Obstacle:
    """A work-cell obstacle in the root frame [m] (docs/spec.md 1d): a box (``box`` = size
    (3,), centre ``at`` (3,), axis-aligned) or a half-space of free space n.x >= -d (``plane`` =
    (nx, ny, nz, d); the obstacle is the other side)."""

    box: tuple | None = None
    at: tuple = (0.0, 0.0, 0.0)
    plane: tuple | None = None

    def describe(self) -> str:
        if self.box is not None:
            return (f"box {'x'.join(f'{v:g}' for v in self.box)} m at "
                    f"({', '.join(f'{v:g}' for v in self.at)})")
        return f"plane ({', '.join(f'{v:g}' for v in self.plane)})"


def parse_workcell(data: dict, path: Path) -> tuple[tuple, float | None]:
    """(obstacles, clearance [m] or None) of capture.yaml's ``workcell`` and ``clearance``."""
    cell = data.get("workcell") or []
    if not isinstance(cell, list):
        raise CaptureError(str(path), "must be a list of {box, at} or {plane} entries",
                           key="workcell")
    out = []
    for k, e in enumerate(cell):
        key = f"workcell[{k}]"
        if not isinstance(e, dict):
            raise CaptureError(str(path), "must be {box: [x, y, z], at: [x, y, z]} or "
                               "{plane: [nx, ny, nz, d]}", key=key)
        check_keys(e, ("box", "at", "plane"), path, key + ".")
        if ("box" in e) == ("plane" in e):
            raise CaptureError(str(path), "give box (with at) or plane", key=key)
        if "box" in e:
            size = _floats(e["box"], 3, path, key + ".box")
            if min(size) <= 0:
                raise CaptureError(str(path), "sizes must be positive [m]", key=key + ".box")
            out.append(Obstacle(box=size, at=_floats(e.get("at", [0, 0, 0]), 3, path,
                                                     key + ".at")))
        else:
            pl = _floats(e["plane"], 4, path, key + ".plane")
            if np.linalg.norm(pl[:3]) == 0:
                raise CaptureError(str(path), "the normal must not be zero", key=key + ".plane")
            out.append(Obstacle(plane=pl))
    clearance = data.get("clearance")
    if clearance is not None:
        clearance = number_value(clearance, path, "clearance")
        if clearance < 0:
            raise CaptureError(str(path), "must be at least 0 [m]", key="clearance")
    return tuple(out), clearance


def _floats(v, n: int, path: Path, key: str) -> tuple:
    try:
        arr = np.array(v, dtype=float).ravel()
    except (TypeError, ValueError):
        arr = np.array([])
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise CaptureError(str(path), f"must be {n} numbers", key=key)
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class CameraSpec:
    """The camera section of capture.yaml."""

    image_size: tuple[int, int]
    """(width, height) [px]."""
    K: np.ndarray | None = None
    """Camera matrix [px], if given."""
    dist: np.ndarray | None = None
    """OpenCV distortion (k1, k2, p1, p2, k3), if given."""
    source: str = "capture.yaml"
    """Where K and dist came from: capture.yaml, or a recording's camera_info topic."""
    name: str | None = None
    """capture.yaml's camera.name: capture folders fitted together (sessions) whose names agree
    are one camera."""


@dataclass(frozen=True)
class Capture:
    """A validated capture folder."""

    root: Path
    board: BoardSpec | None
    """None for observations other than images."""
    camera: CameraSpec | None
    tool_frame: str
    mount: str
    joint_header: tuple[str, ...]
    """Joint columns of joints.csv (or poses.csv, points.csv), in file order."""
    images: tuple[str, ...]
    """Robot image file names under images/, one per joints.csv row (for poses and points:
    the row ids, one per robot pose)."""
    joint_table: np.ndarray
    """Joint readings (N, len(joint_header)) [rad or m]."""
    intrinsics_images: tuple[str, ...]
    """File names under intrinsics/ (sorted)."""
    warnings: tuple[str, ...] = ()
    observations: str = "images"
    """'images', 'poses' or 'points'."""
    measured: object = None
    """A :class:`pincal.inputs.measurements.PoseTable` or ``PointTable`` (poses, points)."""
    position_std: float | None = None
    """Stated noise of each measured coordinate [m] (poses, points)."""
    orientation_std: float | None = None
    """Stated noise of each measured rotation-vector component [rad] (poses)."""
    initial_guess: dict | None = None
    """{'camera_T_base' | 'tool_T_board' | 'tool_T_camera' | 'base_T_board': 4x4 [m],
    'tool_points': {marker: (3,) [m]}} as given in capture.yaml."""
    tool_poses: bool = False
    """The rows came from tool_poses.csv (the robot is the poses: :mod:`.toolposes`)."""
    recording: object = None
    """A :class:`pincal.inputs.recording.RecordingSpec` when the robot images are a recording's
    frames (``images`` are then their names, ``joint_table`` their interpolated readings)."""
    scan: object = None
    """The recording's :class:`pincal.inputs.recording.Scan`."""
    tolerances: dict | None = None
    """capture.yaml's ``tolerances`` as given (validated: :class:`pincal.identify.tolerances.
    Tolerances`), None when absent."""
    session: str | None = None
    """capture.yaml's ``session``: the folder's label as a session of a fit (report.json
    ``sessions[k].label``), by which ``evaluate`` and ``check`` find its placements; None: the
    folder's name."""
    unrecorded: tuple[str, ...] = ()
    """A tree's chain joints with empty cells, off their rows' paths, filled with 0
    (:func:`pincal.inputs.offpath.filled`)."""
    held_joints: tuple[str, ...] = ()
    """capture.yaml ``held_joints``' names: joints not recorded, their columns (the last of
    ``joint_header``) the values given there."""
    tree: object = None
    """A tree's rig (capture.yaml ``targets`` and ``sensor_frame``:
    :class:`pincal.model.placement.Tree`); None for one target (``tool_frame`` and ``board``).
    ``tool_frame`` is then the first target's frame, ``board`` its board, ``mount`` 'tree'."""
    boards: tuple = ()
    """A tree's boards, one per target (images)."""
    row_target: np.ndarray | None = None
    """A tracker's tree: the target of each row (``ID@TARGET``, index into ``tree.targets``);
    images get theirs at detection (a row per image and target)."""

    @property
    def label(self) -> str:
        """The session label: capture.yaml's ``session``, else the folder's name."""
        return self.session or self.root.resolve().name

    @property
    def yaml_path(self) -> Path:
        return self.root / "capture.yaml"

    @property
    def csv_path(self) -> Path:
        """The file that holds the joint readings (a recording: the bag)."""
        if self.recording is not None:
            return self.recording.path
        if self.tool_poses:
            return self.root / "tool_poses.csv"
        return self.root / {"images": "joints.csv", "poses": "poses.csv",
                            "points": "points.csv"}[self.observations]

    @property
    def joint_source(self) -> str:
        """Where the joint readings' names come from, for messages."""
        if self.recording is not None:
            return f"{self.recording.path} topic {self.recording.joint_topic}"
        return f"{self.csv_path} header"

    def still(self, joint_names) -> tuple[np.ndarray, list[str]]:
        """Recordings: (frame usable (N,) bool, reason per frame: '' or why not) for the given
        chain joints: a frame with no joint reading around it, or taken while one of those
        joints moved faster than ``still.max_joint_speed``, is left out."""
        sc, spec = self.scan, self.recording
        cols = [sc.joint_names.index(n) for n in joint_names if n in sc.joint_names]
        fast = (sc.speed[:, cols] > spec.max_joint_speed).any(axis=1) if cols else \
            np.zeros(len(sc.names), bool)
        reasons = []
        for k in range(len(sc.names)):
            if not sc.covered[k]:
                reasons.append(f"no reading of {spec.joint_topic} before and after its stamp")
            elif fast[k]:
                v = float(sc.speed[k, cols].max())
                reasons.append(f"robot moving ({v:.3g} > {spec.max_joint_speed:g} within "
                               f"{spec.window:g} s)")
            else:
                reasons.append("")
        return np.array([r == "" for r in reasons]), reasons

    def image_path(self, name: str) -> Path:
        return self.root / "images" / name

    def intrinsics_path(self, name: str) -> Path:
        return self.root / "intrinsics" / name

    def joint_values(self, kinematics) -> np.ndarray:
        """Chain joint values (N, n) in chain order; raises JointNameError on a bad header."""
        idx = kinematics.column_indices(list(self.joint_header), self.joint_source)
        return self.joint_table[:, idx]


# ------------------------------------------------------------------------------ capture.yaml
def check_keys(mapping: dict, valid, path: Path, prefix: str = "") -> None:
    """Refuse a key not in ``valid``, naming it and the nearest valid key."""
    for key in mapping:
        if key in valid:
            continue
        if not prefix and key in LATER_KEYS:
            raise CaptureError(str(path), "is not supported by this version of pincal (it "
                               "reads folders of images, recordings, poses.csv and "
                               "points.csv)", key=str(key))
        near = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.5)
        hint = f"did you mean '{near[0]}'? " if near else ""
        raise CaptureError(str(path), f"unknown key; {hint}valid keys here: "
                           + ", ".join(valid), key=prefix + str(key))


def _require(mapping: dict, key: str, path: Path, prefix: str = ""):
    if not isinstance(mapping, dict) or key not in mapping or mapping[key] is None:
        raise CaptureError(str(path), "missing", key=prefix + key)
    return mapping[key]


def _int_pair(v, path: Path, key: str, minimum: int) -> tuple[int, int]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise CaptureError(str(path), f"expected two integers, got {v!r}", key=key)
    out = []
    for item in v:
        if isinstance(item, bool) or not isinstance(item, int) or item < minimum:
            raise CaptureError(str(path), f"expected two integers >= {minimum}, got {v!r}",
                               key=key)
        out.append(int(item))
    return out[0], out[1]


def parse_board(d, path: Path) -> BoardSpec:
    if not isinstance(d, dict):
        raise CaptureError(str(path), "must be a mapping", key="board")
    kind = _require(d, "type", path, "board.")
    if kind in BOARD_KEYS:
        check_keys(d, BOARD_KEYS[kind], path, "board.")
    square = number_value(_require(d, "square_size", path, "board."), path,
                          "board.square_size", True)
    if kind == "chessboard":
        cols, rows = _int_pair(_require(d, "inner_corners", path, "board."), path,
                               "board.inner_corners", 2)
        problem = symmetric_chessboard_problem(cols, rows)
        if problem:
            raise CaptureError(str(path), problem, key="board.inner_corners")
        return BoardSpec("chessboard", cols, rows, square)
    if kind == "charuco":
        sx, sy = _int_pair(_require(d, "squares", path, "board."), path, "board.squares", 3)
        marker = number_value(_require(d, "marker_size", path, "board."), path,
                              "board.marker_size", True)
        if marker >= square:
            raise CaptureError(str(path), "must be smaller than square_size",
                               key="board.marker_size")
        dictionary = str(_require(d, "dictionary", path, "board."))
        if dictionary not in DICTIONARIES:
            raise CaptureError(str(path), f"unknown dictionary '{dictionary}'; valid: "
                               + ", ".join(DICTIONARIES), key="board.dictionary")
        first = d.get("first_id", 0)
        if not isinstance(first, int) or isinstance(first, bool) or first < 0:
            raise CaptureError(str(path), f"'{first}' is not a marker id (an integer, 0 or "
                               "more)", key="board.first_id")
        return BoardSpec("charuco", sx - 1, sy - 1, square, marker, dictionary, first)
    raise CaptureError(str(path), f"'{kind}' is not a board type; valid: chessboard, charuco",
                       key="board.type")


def parse_camera(d, path: Path) -> CameraSpec:
    if not isinstance(d, dict):
        raise CaptureError(str(path), "must be a mapping", key="camera")
    check_keys(d, CAMERA_KEYS, path, "camera.")
    size = _int_pair(_require(d, "image_size", path, "camera."), path, "camera.image_size", 1)
    K = dist = None
    if d.get("K") is not None:
        try:
            K = np.array(d["K"], dtype=float)
        except (TypeError, ValueError):
            raise CaptureError(str(path), "must be a 3x3 matrix of numbers", key="camera.K") \
                from None
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CaptureError(str(path), "must be a 3x3 matrix [[fx, 0, cx], [0, fy, cy], "
                               "[0, 0, 1]] with positive focal lengths", key="camera.K")
    if d.get("dist") is not None:
        try:
            dist = np.array(d["dist"], dtype=float).ravel()
        except (TypeError, ValueError):
            raise CaptureError(str(path), "must be a list of numbers", key="camera.dist") \
                from None
        if dist.size not in (4, 5) or not np.all(np.isfinite(dist)):
            raise CaptureError(str(path), "must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3]",
                               key="camera.dist")
        dist = np.concatenate([dist, np.zeros(5 - dist.size)])
    if (K is None) != (dist is None):
        missing = "dist" if dist is None else "K"
        raise CaptureError(str(path), "K and dist go together: give both or neither",
                           key=f"camera.{missing}")
    name = d.get("name")
    if name is not None and not isinstance(name, str | int):
        raise CaptureError(str(path), "must be a name", key="camera.name")
    return CameraSpec(size, K, dist, name=None if name is None else str(name))


def read_yaml(path: Path) -> dict:
    if not path.is_file():
        raise CaptureError(str(path), "missing (every capture folder needs a capture.yaml)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureError(str(path), f"unreadable ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or "malformed YAML"
        if mark is not None:
            raise CaptureError(str(path), f"malformed YAML: {problem}", line=mark.line + 1,
                               column=mark.column + 1) from None
        raise CaptureError(str(path), f"malformed YAML: {problem}") from None
    if not isinstance(data, dict):
        raise CaptureError(str(path), "must be a YAML mapping with board, camera, tool_frame")
    return data


# ------------------------------------------------------------------------------ the folder
@dataclass(frozen=True)
class Rig:
    """What capture.yaml says of a rig of images, before any image is taken: the board (a
    tree's first), every board of a tree, the tree (None for one chain), the camera, the frame
    the board (a tree's first target) is on, and the mount ('tree' for a tree)."""

    board: BoardSpec
    boards: tuple
    tree: object
    camera: CameraSpec
    tool_frame: str | None
    mount: str


def read_rig(root: str | Path) -> Rig:
    """The rig of a folder of images and joints.csv from its capture.yaml alone (the folder
    may have no image yet: ``pincal watch`` follows it as it is taken); a capture of poses,
    points or a recording is bad input."""
    ypath = Path(root) / "capture.yaml"
    data = read_yaml(ypath)
    if data.get("observations", "images") != "images" or "recording" in data:
        raise InputError(f"{ypath}: watch follows a folder of images and joints.csv",
                         culprit=str(ypath))
    camera = parse_camera(data.get("camera"), ypath)
    if "targets" in data:  # a tree: every board looked for in every image
        tree, boards = parse_tree(data, ypath)
        return Rig(boards[0], tuple(boards), tree, camera, tree.targets[0].frame, "tree")
    return Rig(parse_board(data.get("board"), ypath), (), None, camera, data.get("tool_frame"),
               data.get("mount", "eye-to-hand"))


def read_capture(root: str | Path, require_images: bool = True) -> Capture:
    """Read and validate a capture folder; ``require_images=False`` accepts a folder without
    images/ (a fit rerun from detections.json)."""
    root = Path(root)
    if not root.is_dir():
        raise CaptureError(str(root), "no such capture folder")
    ypath = root / "capture.yaml"
    data = read_yaml(ypath)
    check_keys(data, TOP_KEYS, ypath)
    session = data.get("session")
    if session is not None and (not isinstance(session, str | int) or not str(session).strip()
                                or "/" in str(session)):
        raise CaptureError(str(ypath), f"'{session}' is not a session label (a short name, "
                           "no '/')", key="session")
    tolerances = data.get("tolerances")
    if tolerances is not None:
        from .tolerances import Tolerances

        tolerances = Tolerances.parse(tolerances, str(ypath)).to_dict()
    cap = _read_capture(root, ypath, data, require_images)
    cap = with_held(cap, data.get("held_joints"), ypath)
    return replace(cap, session=None if session is None else str(session).strip(),
                   tolerances=tolerances)



TARGET_KEYS = ("name", "frame", "board", "points")


def _target_points(t: dict, path: Path, where: str, earlier) -> tuple:
    """A tracker target's ``points`` {marker: [x, y, z] [m]}: ((marker, xyz), ...); a marker
    named on two targets is refused (a measured point must say whose it is)."""
    pts = _require(t, "points", path, where + ".")
    if not isinstance(pts, dict) or not pts:
        raise CaptureError(str(path), "must map each marker to its [x, y, z] [m] in the "
                           "target's frame (a start; the fit refines it)", key=f"{where}.points")
    out = []
    for m, xyz in pts.items():
        key = f"{where}.points.{m}"
        if (not isinstance(xyz, list | tuple) or len(xyz) != 3
                or not all(isinstance(v, int | float) and np.isfinite(v) for v in xyz)):
            raise CaptureError(str(path), f"must be [x, y, z] in metres, not {xyz!r}", key=key)
        other = next((x.name for x in earlier if any(n == str(m) for n, _ in x.points)), None)
        if other is not None:
            raise CaptureError(str(path), f"marker '{m}' is on target '{other}' too: a "
                               "measured point must say whose it is", key=key)
        out.append((str(m), tuple(float(v) for v in xyz)))
    return tuple(out)


def parse_tree(data: dict, path: Path):
    """capture.yaml's ``targets`` and ``sensor_frame`` (docs/spec.md 1f): (Tree, boards). Bad
    input: a target without a name or frame, a name twice, a board missing (images), boards
    that cannot be told apart (two chessboards; ChArUco boards whose marker ids overlap), and
    ``tool_frame`` or ``mount`` beside ``targets``."""
    from ..model.placement import Target, Tree

    for key in ("tool_frame", "mount", "board"):
        if key in data:
            raise CaptureError(str(path), f"'{key}' and 'targets' ask for different rigs: a "
                               "tree's targets each name their frame (and board), and "
                               "sensor_frame (or none) says where the camera is", key=key)
    items = data["targets"]
    if not isinstance(items, list) or not items:
        raise CaptureError(str(path), "must be a list of targets ({name, frame, board})",
                           key="targets")
    targets, boards = [], []
    for k, t in enumerate(items):
        where = f"targets[{k}]"
        if not isinstance(t, dict):
            raise CaptureError(str(path), "must be a mapping {name, frame, board}", key=where)
        check_keys(t, TARGET_KEYS, path, where + ".")
        name, frame = t.get("name"), t.get("frame")
        for key, v in (("name", name), ("frame", frame)):
            if not isinstance(v, str) or not v or "@" in v or "/" in v:
                raise CaptureError(str(path), f"must be a name (no '@' or '/'), not {v!r}",
                                   key=f"{where}.{key}")
        if name in [x.name for x in targets]:
            raise CaptureError(str(path), f"target '{name}' is named twice", key=f"{where}.name")
        kind = data.get("observations", "images")
        if kind == "points":
            if "board" in t:
                raise CaptureError(str(path), "a tracker's target carries markers: give "
                                   "points {marker: [x, y, z]} in its frame, not a board",
                                   key=f"{where}.board")
            targets.append(Target(name, frame, _target_points(t, path, where, targets)))
            continue
        if "points" in t:
            raise CaptureError(str(path), "points are a tracker's markers (observations: "
                               f"points); these are {kind}", key=f"{where}.points")
        targets.append(Target(name, frame))
        if kind == "images":
            boards.append(parse_board(_require(t, "board", path, where + "."), path))
    chess = [k for k, b in enumerate(boards) if b.type == "chessboard"]
    if len(boards) > 1 and chess:
        raise CaptureError(str(path), f"target '{targets[chess[0]].name}' has a chessboard: "
                           "boards in one image are told apart by their ChArUco marker ids; "
                           "give each target a ChArUco board", key=f"targets[{chess[0]}].board")
    for a in range(len(boards)):
        for b in range(a + 1, len(boards)):
            A, B = boards[a], boards[b]
            if (A.dictionary == B.dictionary and A.first_id < B.first_id + B.n_markers
                    and B.first_id < A.first_id + A.n_markers):
                raise CaptureError(str(path), f"the boards of targets '{targets[a].name}' "
                                   f"(markers {A.first_id}-{A.first_id + A.n_markers - 1}) and "
                                   f"'{targets[b].name}' (markers {B.first_id}-"
                                   f"{B.first_id + B.n_markers - 1}) share marker ids: an image "
                                   "could not tell them apart; give them first_id apart",
                                   key=f"targets[{b}].board.first_id")
    sensor = data.get("sensor_frame")
    if sensor is not None and (not isinstance(sensor, str) or not sensor):
        raise CaptureError(str(path), "must be a frame name", key="sensor_frame")
    if sensor is not None and data.get("observations") == "points":
        raise CaptureError(str(path), "points are measured by a tracker fixed in the world: "
                           "drop sensor_frame", key="sensor_frame")
    return Tree(tuple(targets), sensor), tuple(boards)


def _read_capture(root: Path, ypath: Path, data: dict, require_images: bool) -> Capture:
    parse_workcell(data, ypath)  # plan's: checked here too, so a typo shows at once
    if "targets" in data:
        tree, boards = parse_tree(data, ypath)
        obs = data.get("observations", "images")
        if obs == "points":
            return _read_tree_points(root, ypath, data, tree)
        if obs == "poses":
            return _read_tree_poses(root, ypath, data, tree)
        if obs != "images":
            raise CaptureError(str(ypath), f"'{obs}' is not a kind of observation; valid: "
                               + ", ".join(OBSERVATIONS), key="observations")
        data = {**data, "tool_frame": tree.targets[0].frame, "board": boards[0].to_dict()}
        cap = _read_capture(root, ypath, {k: v for k, v in data.items()
                                          if k not in ("targets", "sensor_frame")},
                            require_images)
        return replace(cap, tree=tree, boards=boards, mount="tree")
    if "sensor_frame" in data:
        raise CaptureError(str(ypath), "sensor_frame belongs to a tree's capture: give "
                           "targets, or mount: eye-in-hand with tool_frame", key="sensor_frame")
    tool_frame = _require(data, "tool_frame", ypath)
    if not isinstance(tool_frame, str) or not tool_frame:
        raise CaptureError(str(ypath), "must be a frame name", key="tool_frame")
    mount = data.get("mount", "eye-to-hand")
    if mount not in MOUNTS:
        raise CaptureError(str(ypath), f"'{mount}' is not a mount; valid: {', '.join(MOUNTS)}",
                           key="mount")
    obs = data.get("observations", "images")
    if obs not in OBSERVATIONS:
        raise CaptureError(str(ypath), f"'{obs}' is not a kind of observation; valid: "
                           + ", ".join(OBSERVATIONS), key="observations")
    guess = parse_guess(data.get("initial_guess"), ypath, mount)
    if obs != "images":
        return _read_measured(root, ypath, data, obs, tool_frame, mount, guess)
    board = parse_board(_require(data, "board", ypath), ypath)
    if "recording" in data:
        return _read_recording(root, ypath, data, board, tool_frame, mount, guess)
    camera = parse_camera(_require(data, "camera", ypath), ypath)
    images_dir = root / "images"
    if require_images and not images_dir.is_dir():
        raise CaptureError(str(images_dir), "missing: robot images go under images/")
    tool_poses = (root / "tool_poses.csv").exists()
    if tool_poses:
        from .toolposes import POSE_JOINTS, pose_joints, read_tool_poses

        if (root / "joints.csv").exists():
            raise CaptureError(str(root), "holds both joints.csv and tool_poses.csv: give the "
                               "joint readings (with a URDF) or the tool poses (fit "
                               "--hand-eye), not both")
        names, poses = read_tool_poses(root / "tool_poses.csv",
                                       images_dir if require_images else None)
        header, table = POSE_JOINTS, pose_joints(poses)
    else:
        header, names, table = read_joints_csv(root / "joints.csv",
                                               images_dir if require_images else None)
    intr = intrinsics_images(root)
    warnings = []
    if camera.K is None and not intr:
        warnings.append(f"{ypath}: no camera.K/dist and no intrinsics/ images: the intrinsics "
                        "will be calibrated from the robot images alone")
    return Capture(root, board, camera, tool_frame, mount, header, names, table, intr,
                   tuple(warnings), initial_guess=guess, tool_poses=tool_poses)


def parse_recording(d, root: Path, path: Path):
    """capture.yaml's ``recording`` block as a :class:`pincal.inputs.recording.RecordingSpec`."""
    from .recording import RecordingSpec

    if not isinstance(d, dict):
        raise CaptureError(str(path), "must be a mapping", key="recording")
    check_keys(d, RECORDING_KEYS, path, "recording.")
    vals = {}
    for key in ("path", "image_topic", "joint_topic"):
        v = _require(d, key, path, "recording.")
        if not isinstance(v, str) or not v:
            raise CaptureError(str(path), "must be a string", key=f"recording.{key}")
        vals[key] = v
    info = d.get("camera_info_topic")
    if info is not None and (not isinstance(info, str) or not info):
        raise CaptureError(str(path), "must be a topic name", key="recording.camera_info_topic")
    still = d.get("still") or {}
    if not isinstance(still, dict):
        raise CaptureError(str(path), "must be a mapping", key="recording.still")
    check_keys(still, STILL_KEYS, path, "recording.still.")
    bag = Path(vals["path"])
    bag = bag if bag.is_absolute() else root / bag
    kw = {k: number_value(still[k], path, f"recording.still.{k}", positive=True)
          for k in STILL_KEYS if k in still}
    return RecordingSpec(bag, vals["image_topic"], vals["joint_topic"], info, **kw)


def _read_recording(root: Path, ypath: Path, data: dict, board: BoardSpec, tool_frame: str,
                    mount: str, guess: dict | None) -> Capture:
    """A capture folder whose robot images are a recording's frames (docs/spec.md 1c)."""
    from .recording import frames, scan

    spec = parse_recording(data["recording"], root, ypath)
    sc = scan(spec)
    cam = data.get("camera")
    camera = parse_camera(cam, ypath) if cam is not None and "image_size" in cam else None
    size = (camera.image_size if camera is not None else
            sc.camera_info[2] if sc.camera_info is not None else sc.image_size)
    if size is None:  # compressed frames and no camera_info: the first frame says
        gray = next(frames(spec, [0]))[1]
        if gray is None:
            raise CaptureError(str(spec.path), f"the first frame of {spec.image_topic} cannot "
                                               "be decoded")
        size = (int(gray.shape[1]), int(gray.shape[0]))
    K = dist = None
    source = "capture.yaml"
    if camera is not None and camera.K is not None:
        K, dist = camera.K, camera.dist
    elif sc.camera_info is not None and np.any(sc.camera_info[0]):
        K, dist = sc.camera_info[0], sc.camera_info[1]
        source = f"{spec.camera_info_topic} in {spec.path.name}"
    camera = CameraSpec(tuple(int(v) for v in size), K, dist, source)
    intr = intrinsics_images(root)
    warnings = []
    if K is None and not intr:
        warnings.append(f"{ypath}: no camera.K/dist, no camera_info topic and no intrinsics/ "
                        "images: the intrinsics will be calibrated from the frames alone")
    return Capture(root, board, camera, tool_frame, mount, sc.joint_names, sc.names,
                   sc.joints, intr, tuple(warnings), initial_guess=guess, recording=spec,
                   scan=sc)


def intrinsics_images(root: Path) -> tuple[str, ...]:
    """The image files under ``root``/intrinsics (sorted; none without the folder)."""
    d = root / "intrinsics"
    if not d.is_dir():
        return ()
    return tuple(sorted(p.name for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES))


def _transform(v, path: Path, key: str) -> np.ndarray:
    try:
        T = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise CaptureError(str(path), "must be a 4x4 matrix of numbers", key=key) from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CaptureError(str(path), "must be a 4x4 matrix of numbers", key=key)
    R = T[:3, :3]
    if (np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0
            or np.abs(T[3] - [0, 0, 0, 1]).max() > 0):
        raise CaptureError(str(path), "must be a rigid transform (orthonormal rotation, last "
                           "row 0 0 0 1)", key=key)
    return T


def parse_guess(d, path: Path, mount: str) -> dict | None:
    """The optional ``initial_guess`` mapping of capture.yaml."""
    if d is None:
        return None
    if not isinstance(d, dict):
        raise CaptureError(str(path), "must be a mapping", key="initial_guess")
    out: dict = {}
    valid = GUESS_KEYS[mount] + ("tool_points",)
    for key, v in d.items():
        if key not in valid:
            raise CaptureError(str(path), f"unknown key for mount '{mount}'; valid: "
                               + ", ".join(valid), key=f"initial_guess.{key}")
        if key == "tool_points":
            if not isinstance(v, dict) or not v:
                raise CaptureError(str(path), "must map marker names to [x, y, z] [m]",
                                   key="initial_guess.tool_points")
            out[key] = {}
            for m, p in v.items():
                try:
                    arr = np.array(p, dtype=float).ravel()
                except (TypeError, ValueError):
                    arr = np.array([])
                if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                    raise CaptureError(str(path), "must be [x, y, z] [m]",
                                       key=f"initial_guess.tool_points.{m}")
                out[key][str(m)] = arr
        else:
            out[key] = _transform(v, path, f"initial_guess.{key}")
    return out


def _read_measured(root: Path, ypath: Path, data: dict, obs: str, tool_frame: str, mount: str,
                   guess: dict | None) -> Capture:
    pos_std = number_value(_require(data, "position_std", ypath), ypath, "position_std", True)
    ori_std = None
    if obs == "poses":
        ori_std = number_value(_require(data, "orientation_std", ypath), ypath,
                               "orientation_std", True)
        table = read_poses_csv(root / "poses.csv")
    else:
        if mount != "eye-to-hand":
            raise CaptureError(str(ypath), "points are measured by a fixed tracker: only "
                               "mount: eye-to-hand", key="mount")
        table = read_points_csv(root / "points.csv")
    return Capture(root, None, None, tool_frame, mount, table.joint_header, table.ids,
                   table.joint_table, (), (), obs, table, pos_std, ori_std, guess)


def _read_tree_poses(root: Path, ypath: Path, data: dict, tree) -> Capture:
    """A pose sensor's capture of a tree: poses.csv with a ``target`` column, a row per
    measured target pose (``ID@TARGET``)."""
    from .measurements import read_tree_poses_csv

    pos_std = number_value(_require(data, "position_std", ypath), ypath, "position_std", True)
    ori_std = number_value(_require(data, "orientation_std", ypath), ypath, "orientation_std",
                           True)
    table, row_target = read_tree_poses_csv(root / "poses.csv", tree)
    return Capture(root, None, None, tree.targets[0].frame, "tree", table.joint_header,
                   table.ids, table.joint_table, (), (), "poses", table, pos_std, ori_std,
                   None, tree=tree, row_target=row_target)


def _read_tree_points(root: Path, ypath: Path, data: dict, tree) -> Capture:
    """A tracker's capture of a tree: points.csv split into a row per pose id and target
    (``ID@TARGET``: the points of that id on that target's markers), as images are."""
    from .measurements import PointTable

    pos_std = number_value(_require(data, "position_std", ypath), ypath, "position_std", True)
    path = root / "points.csv"
    t = read_points_csv(path, empty_joints=True)
    owner = []
    for m in t.markers:
        k = tree.marker_target(m)
        if k is None:
            known = ", ".join(n for x in tree.targets for n, _ in x.points)
            raise CaptureError(str(path), f"marker '{m}' (column point) is no target's: "
                               f"capture.yaml's targets carry {known}", column="point")
        owner.append(k)
    owner = np.array(owner, int)
    order = [m for x in tree.targets for m, _ in x.points if m in t.markers]
    remap = np.array([order.index(m) for m in t.markers], int)
    ids, table, row_target, pose_of, marker_of, pts, stds = [], [], [], [], [], [], []
    for i, rid in enumerate(t.ids):
        here = np.flatnonzero(t.pose_index == i)
        for k, target in enumerate(tree.targets):
            sel = here[owner[t.marker_index[here]] == k]
            if not sel.size:
                continue
            pose_of += [len(ids)] * sel.size
            ids.append(f"{rid}@{target.name}")
            table.append(t.joint_table[i])
            row_target.append(k)
            marker_of += list(remap[t.marker_index[sel]])
            pts.append(t.points[sel])
            if t.stds is not None:
                stds.append(t.stds[sel])
    split = PointTable(tuple(ids), t.joint_header, np.array(table), tuple(order),
                       np.array(pose_of, int), np.array(marker_of, int), np.vstack(pts),
                       np.vstack(stds) if t.stds is not None else None)
    return Capture(root, None, None, tree.targets[0].frame, "tree", t.joint_header,
                   split.ids, split.joint_table, (), (), "points", split, pos_std, None, None,
                   tree=tree, row_target=np.array(row_target, int))


def write_capture(root: Path, board: BoardSpec, image_size: tuple[int, int], tool_frame: str,
                  joint_names: tuple[str, ...], rows: list[tuple[str, np.ndarray]],
                  K: np.ndarray | None = None, dist: np.ndarray | None = None,
                  mount: str = "eye-to-hand", tolerances: dict | None = None) -> None:
    """Write capture.yaml and joints.csv (the simulator's writer; images are written apart);
    ``tolerances``: capture.yaml's ``tolerances`` (the spread the simulator drew its errors
    from)."""
    root.mkdir(parents=True, exist_ok=True)
    cam: dict = {"image_size": [int(image_size[0]), int(image_size[1])]}
    if K is not None:
        cam["K"] = [[float(v) for v in r] for r in np.asarray(K)]
        cam["dist"] = [float(v) for v in np.asarray(dist).ravel()]
    doc = {"board": board.to_dict(), "camera": cam, "tool_frame": tool_frame, "mount": mount}
    if tolerances:
        doc["tolerances"] = dict(tolerances)
    (root / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with (root / "joints.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", *joint_names])
        for name, q in rows:
            w.writerow([name, *(repr(float(v)) for v in q)])
