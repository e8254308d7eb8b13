"""Where the arms used by the demo, tests and benchmarks live.

* ``offset7``: the paper's arm; the family of robots that are not six-axis arms:
  ``scara4``, a 4-axis SCARA (RRPR, all axes vertical), ``gantry4``, a Cartesian gantry with a
  wrist (PPPR), ``arm5``, a 5-axis arm (three parallel pitch axes) and ``positioner3``, a 3-axis
  part positioner (turn, tilt, face plate); and ``ic_positioner``: the two-axis positioner
  whose measured poses are in the repository's ``robots/ic_positioner_poses/``; they ship
  inside the package (``pincal/data/``, written by the generators in the repository's
  ``robots/``);
* ``panda`` and ``ur5``: from example-robot-data, whose version 6 ships the files only, under
  ``<site-packages>/cmeel.prefix/share/example-robot-data/robots/``.

Trees (docs/spec.md 1f) carry a :class:`TreePreset`, the rig ``simulate`` draws on them by
default: ``g1`` (example-robot-data's Unitree G1, 29 joints: the torso's RGB-D camera
``d435_link`` looking at a board on each wrist), ``baxter`` (a camera fixed in front seeing a
board on each hand) and ``cell8`` (package data: a 6-axis arm carrying the camera and a
two-axis positioner carrying the board).
"""

from __future__ import annotations

import site
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from ..errors import InputError

PACKAGE_ROBOTS = Path(__file__).resolve().parent.parent / "data"
"""The URDFs shipped inside the package."""
FAMILY = ("scara4", "gantry4", "arm5", "positioner3")
"""The robots that are not six-axis arms (robots/make_family.py), their tool frame 'flange'."""
TREES = ("g1", "baxter", "cell8")
"""The trees (:class:`TreePreset`)."""
KNOWN = ("offset7", "ic_positioner", *FAMILY, "panda", "ur5", *TREES)


@dataclass(frozen=True)
class TreePreset:
    """A tree's simulated rig: its targets, the frame carrying the camera, a home pose with
    every board in view and the random poses' ranges."""

    targets: tuple
    """((name, frame), ...)."""
    sensor_frame: str | None
    """None: the camera fixed in front of the robot."""
    home: dict
    """{joint: value [rad]}; the others 0."""
    random_range_deg: float = 20.0
    spans_deg: dict | None = None
    camera_distance: float = 0.9
    """A fixed camera's distance to the boards' middle at home [m]."""


G1_HOME = {"left_shoulder_pitch_joint": -0.5, "right_shoulder_pitch_joint": -0.5,
           "left_shoulder_roll_joint": 0.1, "right_shoulder_roll_joint": -0.1,
           "left_elbow_joint": 0.9, "right_elbow_joint": 0.9}
"""Both hands before the chest, 0.15 m either side of the torso camera's line of sight."""
BAXTER_HOME = {"left_s0": -0.08, "left_s1": -1.0, "left_e0": -1.19, "left_e1": 1.94,
               "left_w0": 0.67, "left_w1": 1.03, "left_w2": -0.5,
               "right_s0": 0.08, "right_s1": -1.0, "right_e0": 1.19, "right_e1": 1.94,
               "right_w0": -0.67, "right_w1": 1.03, "right_w2": 0.5}
"""Baxter's untucked pose: both hands 0.57 m in front, 0.18 m either side."""
TREE_PRESETS = {
    "g1": TreePreset((("left", "left_wrist_yaw_link"), ("right", "right_wrist_yaw_link")),
                     "d435_link", G1_HOME, camera_distance=0.6),
    "baxter": TreePreset((("left", "left_hand_link"), ("right", "right_hand_link")), None,
                         BAXTER_HOME),
    "cell8": TreePreset((("plate", "plate_flange"),), "flange", {"a2": 0.3, "a3": 0.9, "a5": 0.4},
                        random_range_deg=10.0, spans_deg={"p1": 30.0, "p2": 90.0}),
}


@dataclass(frozen=True)
class RobotSpec:
    """A known arm: its URDF and the frames calibration uses."""

    name: str
    urdf: Path
    tool_frame: str
    """The flange: the last frame that moves with the last joint and carries no tool."""
    dh_base_frame: str | None = None
    """Frame whose x the published D-H table's frame 0 takes (None: the root)."""
    tree: TreePreset | None = None
    """A tree's simulated rig (None: one chain)."""


def example_robot_data_dir() -> Path:
    """The robots/ folder of the installed example-robot-data."""
    rel = Path("cmeel.prefix/share/example-robot-data/robots")
    try:
        cand = Path(metadata.distribution("example-robot-data").locate_file(rel))
        if cand.is_dir():
            return cand
    except metadata.PackageNotFoundError:
        pass
    for base in [*site.getsitepackages(), site.getusersitepackages(), *sys.path]:
        cand = Path(base) / rel
        if cand.is_dir():
            return cand
    raise InputError("example-robot-data is not installed (pip install example-robot-data)",
                     culprit="example-robot-data")


def robot(name: str) -> RobotSpec:
    """One of :data:`KNOWN`."""
    if name == "offset7":
        return RobotSpec("offset7", PACKAGE_ROBOTS / "offset7.urdf", "flange")
    if name in FAMILY:
        return RobotSpec(name, PACKAGE_ROBOTS / f"{name}.urdf", "flange")
    if name == "ic_positioner":
        return RobotSpec("ic_positioner", PACKAGE_ROBOTS / "ic_positioner.urdf", "target_mount")
    if name == "panda":
        return RobotSpec("panda", example_robot_data_dir() / "panda_description/urdf/panda.urdf",
                         "panda_link8")
    if name == "ur5":
        return RobotSpec("ur5", example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf",
                         "tool0", dh_base_frame="base")
    if name == "g1":
        return RobotSpec("g1", example_robot_data_dir()
                         / "g1_description/urdf/g1_29dof_rev_1_0.urdf", "left_wrist_yaw_link",
                         tree=TREE_PRESETS["g1"])
    if name == "baxter":
        return RobotSpec("baxter", example_robot_data_dir() / "baxter_description/urdf/baxter.urdf",
                         "left_hand_link", tree=TREE_PRESETS["baxter"])
    if name == "cell8":
        return RobotSpec("cell8", PACKAGE_ROBOTS / "cell8.urdf", "flange",
                         tree=TREE_PRESETS["cell8"])
    raise InputError(f"unknown robot '{name}'; known: {', '.join(KNOWN)}", culprit=name)


def tree_preset(arg: str | Path) -> TreePreset | None:
    """The simulated rig of a known tree given by name or by its file, else None."""
    for name in TREES:
        try:
            spec = robot(name)
        except InputError:  # example-robot-data missing
            continue
        if str(arg) == name or (Path(arg).is_file() and Path(arg).resolve() == spec.urdf.resolve()):
            return spec.tree
    return None


def urdf_path(arg: str | Path) -> Path:
    """A URDF file given on the command line: a path, or the name of a known robot (offset7,
    ic_positioner, panda, ur5) when no such file exists (a folder of that name, e.g. an earlier
    fit's output, does not hide the robot)."""
    p = Path(arg)
    if p.is_file():
        return p
    if str(arg) in KNOWN:
        return robot(str(arg)).urdf
    if p.is_dir():
        raise InputError(f"{p}: a folder, not a URDF file (nor the name of a robot pincal "
                         f"knows: {', '.join(KNOWN)})", culprit=str(p))
    raise InputError(f"{p}: no such file (nor the name of a robot pincal knows: "
                     f"{', '.join(KNOWN)})",
                     culprit=str(p))
