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
KNOWN = ("offset7", "ic_positioner", *FAMILY, "panda", "ur5")


@dataclass(frozen=True)
class RobotSpec:
    """A known arm: its URDF and the frames calibration uses."""

    name: str
    urdf: Path
    tool_frame: str
    """The flange: the last frame that moves with the last joint and carries no tool."""
    dh_base_frame: str | None = None
    """Frame whose x the published D-H table's frame 0 takes (None: the root)."""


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
    raise InputError(f"unknown robot '{name}'; known: {', '.join(KNOWN)}", culprit=name)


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
