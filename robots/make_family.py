"""Write the small robots of pincal/data/: a SCARA, a gantry, a 5-axis arm and a 3-axis
positioner, each a chain of revolute and prismatic joints ending in a flange.

* ``scara4``: a 4-axis SCARA (revolute, revolute, prismatic, revolute). All four axes are
  vertical: the shoulder (j1) at the top of a 0.40 m column, the elbow (j2) at the end of a
  0.35 m arm, the quill (j3, prismatic) 0.30 m further, travelling down (axis -z) from 0 to
  0.20 m, and the wrist (j4) turning the quill; the flange at the quill's foot looks down. The
  dimensions and masses are those of a mid-size pick-and-place SCARA (Epson G6 / Yamaha YK600
  class).
* ``gantry4``: a Cartesian gantry with a wrist (prismatic x, y, z, then a revolute about the
  vertical): the bridge 0.80 m up travels 0.6 m along x, the carriage 0.4 m along y, the ram
  0.25 m down; the wrist turns the flange, which looks down.
* ``arm5``: a 5-axis articulated arm (base yaw, shoulder, elbow and wrist pitch, wrist roll:
  the three pitch axes parallel), the size of a small palletizing or education arm (links of
  0.30 and 0.28 m).
* ``positioner3``: a 3-axis part positioner (a turntable about the vertical, a tilt about a
  horizontal axis 0.5 m up, the face plate turning about the tilted axis); its flange is the
  face plate.
* ``cell8``: a tree: a 6-axis arm (flange ``flange``) and, 1.1 m in front of it on the same
  root, a two-axis positioner (tilt about x 0.55 m up, then the face plate; frame
  ``plate_flange``): the camera on the arm's hand looks at a board on the plate.

The inertias are those of the links as aluminium or steel boxes; each link has one box for the
3-D view and collision.

Run: python robots/make_family.py   (rewrites the five URDFs; deterministic)
"""

from __future__ import annotations

import math
from pathlib import Path

# a robot: (description, joints, links, flange origin (xyz, rpy) on the last link)
# joint: name, parent, child, type, xyz, axis, lower, upper, effort, velocity
# link: mass [kg], centre of mass (xyz) [m], principal inertias [kg m^2], a box
#       (size x y z, centre x y z) [m]
ROBOTS = {
    "scara4": (
        "A 4-axis SCARA (RRPR), all axes vertical, the flange looking down.",
        (("j1", "base_link", "arm1", "revolute", (0.0, 0.0, 0.40), (0, 0, 1), -2.5, 2.5, 100,
          3.0),
         ("j2", "arm1", "arm2", "revolute", (0.35, 0.0, 0.0), (0, 0, 1), -2.5, 2.5, 60, 4.0),
         ("j3", "arm2", "quill", "prismatic", (0.30, 0.0, -0.02), (0, 0, -1), 0.0, 0.20, 200,
          1.0),
         ("j4", "quill", "wrist", "revolute", (0.0, 0.0, -0.25), (0, 0, 1), -3.0, 3.0, 10,
          6.0)),
        {"base_link": (12.0, (0.0, 0.0, 0.20), (0.20, 0.20, 0.05),
                       (0.18, 0.18, 0.40, 0.0, 0.0, 0.20)),
         "arm1": (6.0, (0.175, 0.0, 0.0), (0.01, 0.07, 0.07), (0.45, 0.10, 0.08, 0.175, 0.0, 0.0)),
         "arm2": (4.0, (0.15, 0.0, 0.0), (0.008, 0.04, 0.04), (0.40, 0.09, 0.07, 0.15, 0.0, 0.0)),
         "quill": (1.0, (0.0, 0.0, -0.12), (0.005, 0.005, 0.0002),
                   (0.025, 0.025, 0.30, 0.0, 0.0, -0.12)),
         "wrist": (0.3, (0.0, 0.0, -0.01), (0.0002, 0.0002, 0.0002),
                   (0.05, 0.05, 0.02, 0.0, 0.0, -0.01))},
        ((0.0, 0.0, -0.02), (math.pi, 0.0, 0.0))),
    "gantry4": (
        "A Cartesian gantry with a wrist (PPPR): x, y, z (down), then a turn about the "
        "vertical; the flange looking down.",
        (("x", "base_link", "bridge", "prismatic", (0.0, 0.0, 0.80), (1, 0, 0), 0.0, 0.60, 400,
          1.0),
         ("y", "bridge", "carriage", "prismatic", (0.0, 0.0, 0.0), (0, 1, 0), 0.0, 0.40, 300,
          1.0),
         ("z", "carriage", "ram", "prismatic", (0.0, 0.0, -0.05), (0, 0, -1), 0.0, 0.25, 200,
          0.5),
         ("r", "ram", "wrist", "revolute", (0.0, 0.0, -0.30), (0, 0, 1), -3.0, 3.0, 10, 6.0)),
        {"base_link": (40.0, (0.3, 0.2, 0.4), (2.0, 2.0, 1.0),
                       (0.05, 0.05, 0.80, -0.05, -0.05, 0.40)),
         "bridge": (15.0, (0.0, 0.2, 0.0), (0.3, 0.02, 0.3), (0.10, 0.60, 0.08, 0.0, 0.2, 0.0)),
         "carriage": (5.0, (0.0, 0.0, 0.0), (0.02, 0.02, 0.02),
                      (0.15, 0.12, 0.10, 0.0, 0.0, -0.02)),
         "ram": (3.0, (0.0, 0.0, -0.15), (0.02, 0.02, 0.001),
                 (0.06, 0.06, 0.35, 0.0, 0.0, -0.15)),
         "wrist": (0.4, (0.0, 0.0, -0.01), (0.0003, 0.0003, 0.0003),
                   (0.06, 0.06, 0.02, 0.0, 0.0, -0.01))},
        ((0.0, 0.0, -0.02), (math.pi, 0.0, 0.0))),
    "arm5": (
        "A 5-axis arm (RRRRR): base yaw, shoulder, elbow and wrist pitch (parallel), wrist "
        "roll.",
        (("a1", "base_link", "turret", "revolute", (0.0, 0.0, 0.20), (0, 0, 1), -3.0, 3.0, 80,
          2.0),
         ("a2", "turret", "upper_arm", "revolute", (0.0, 0.0, 0.10), (0, 1, 0), -2.0, 2.0, 80,
          2.0),
         ("a3", "upper_arm", "forearm", "revolute", (0.0, 0.0, 0.30), (0, 1, 0), -2.5, 2.5, 40,
          2.5),
         ("a4", "forearm", "wrist", "revolute", (0.28, 0.0, 0.0), (0, 1, 0), -2.0, 2.0, 15,
          3.0),
         ("a5", "wrist", "hand", "revolute", (0.06, 0.0, 0.0), (1, 0, 0), -3.0, 3.0, 10, 4.0)),
        {"base_link": (5.0, (0.0, 0.0, 0.1), (0.03, 0.03, 0.02),
                       (0.16, 0.16, 0.20, 0.0, 0.0, 0.10)),
         "turret": (2.0, (0.0, 0.0, 0.05), (0.004, 0.004, 0.004),
                    (0.12, 0.12, 0.10, 0.0, 0.0, 0.05)),
         "upper_arm": (2.5, (0.0, 0.0, 0.15), (0.02, 0.02, 0.002),
                       (0.07, 0.07, 0.34, 0.0, 0.0, 0.15)),
         "forearm": (1.5, (0.14, 0.0, 0.0), (0.001, 0.01, 0.01),
                     (0.32, 0.06, 0.06, 0.14, 0.0, 0.0)),
         "wrist": (0.5, (0.03, 0.0, 0.0), (0.0003, 0.0003, 0.0003),
                   (0.08, 0.05, 0.05, 0.03, 0.0, 0.0)),
         "hand": (0.2, (0.02, 0.0, 0.0), (0.0001, 0.0001, 0.0001),
                  (0.04, 0.05, 0.05, 0.02, 0.0, 0.0))},
        ((0.04, 0.0, 0.0), (0.0, math.pi / 2, 0.0))),
    "positioner3": (
        "A 3-axis part positioner (RRR): a turntable about the vertical, a tilt about a "
        "horizontal axis, the face plate turning about the tilted axis.",
        (("turn", "base_link", "table", "revolute", (0.0, 0.0, 0.10), (0, 0, 1), -3.0, 3.0,
          500, 1.0),
         ("tilt", "table", "cradle", "revolute", (0.0, 0.0, 0.50), (1, 0, 0), -1.6, 1.6, 800,
          0.8),
         ("face", "cradle", "plate", "revolute", (0.0, 0.0, 0.15), (0, 0, 1), -3.1, 3.1, 300,
          1.5)),
        {"base_link": (60.0, (0.0, 0.0, 0.05), (1.0, 1.0, 1.5),
                       (0.60, 0.60, 0.10, 0.0, 0.0, 0.05)),
         "table": (30.0, (0.0, 0.0, 0.25), (0.8, 0.8, 0.5), (0.40, 0.20, 0.50, 0.0, 0.0, 0.25)),
         "cradle": (20.0, (0.0, 0.0, 0.07), (0.3, 0.3, 0.4), (0.30, 0.30, 0.10, 0.0, 0.0, 0.05)),
         "plate": (10.0, (0.0, 0.0, 0.02), (0.1, 0.1, 0.2), (0.35, 0.35, 0.04, 0.0, 0.0, 0.02))},
        ((0.0, 0.0, 0.04), (0.0, 0.0, 0.0))),
    "cell8": (
        "A welding cell as one tree: a 6-axis arm (yaw, two pitches, a roll, a pitch, a roll) "
        "and, 1.1 m in front of it, a two-axis positioner (a tilt about x, the face plate "
        "turning about the tilted axis); the arm's flange carries the camera, the plate the "
        "part (or a board).",
        (("a1", "base_link", "turret", "revolute", (0.0, 0.0, 0.35), (0, 0, 1), -3.0, 3.0, 150,
          2.0),
         ("a2", "turret", "upper_arm", "revolute", (0.10, 0.0, 0.15), (0, 1, 0), -2.0, 2.0, 150,
          2.0),
         ("a3", "upper_arm", "forearm", "revolute", (0.0, 0.0, 0.45), (0, 1, 0), -2.5, 2.5, 80,
          2.5),
         ("a4", "forearm", "wrist1", "revolute", (0.40, 0.0, 0.05), (1, 0, 0), -3.0, 3.0, 30,
          4.0),
         ("a5", "wrist1", "wrist2", "revolute", (0.05, 0.0, 0.0), (0, 1, 0), -2.0, 2.0, 30,
          4.0),
         ("a6", "wrist2", "hand", "revolute", (0.06, 0.0, 0.0), (1, 0, 0), -3.0, 3.0, 20, 5.0),
         ("p1", "base_link", "cradle", "revolute", (1.1, 0.0, 0.55), (1, 0, 0), -1.6, 1.6, 800,
          0.8),
         ("p2", "cradle", "plate", "revolute", (0.0, 0.0, 0.12), (0, 0, 1), -3.1, 3.1, 300,
          1.5)),
        {"base_link": (80.0, (0.5, 0.0, 0.1), (2.0, 2.0, 3.0),
                       (0.25, 0.25, 0.35, 0.0, 0.0, 0.175)),
         "turret": (8.0, (0.05, 0.0, 0.08), (0.05, 0.05, 0.05),
                    (0.22, 0.18, 0.15, 0.05, 0.0, 0.075)),
         "upper_arm": (10.0, (0.0, 0.0, 0.22), (0.2, 0.2, 0.02),
                       (0.10, 0.12, 0.50, 0.0, 0.0, 0.22)),
         "forearm": (5.0, (0.20, 0.0, 0.04), (0.01, 0.08, 0.08),
                     (0.44, 0.09, 0.09, 0.20, 0.0, 0.04)),
         "wrist1": (1.0, (0.03, 0.0, 0.0), (0.001, 0.001, 0.001),
                    (0.07, 0.07, 0.07, 0.03, 0.0, 0.0)),
         "wrist2": (0.6, (0.03, 0.0, 0.0), (0.0005, 0.0005, 0.0005),
                    (0.06, 0.06, 0.06, 0.03, 0.0, 0.0)),
         "hand": (0.3, (0.015, 0.0, 0.0), (0.0002, 0.0002, 0.0002),
                  (0.03, 0.06, 0.06, 0.015, 0.0, 0.0)),
         "cradle": (40.0, (0.0, 0.0, 0.06), (0.5, 0.5, 0.6), (0.30, 0.40, 0.12, 0.0, 0.0, 0.06)),
         "plate": (15.0, (0.0, 0.0, 0.015), (0.2, 0.2, 0.4),
                   (0.40, 0.40, 0.03, 0.0, 0.0, 0.015))},
        ((0.03, 0.0, 0.0), (0.0, math.pi / 2, 0.0)),
        (("plate", "plate_flange", (0.0, 0.0, 0.03), (0.0, 0.0, 0.0)),)),
}
"""A robot: (description, joints, links, the flange's origin on the first chain's last link,
and for a tree its other frames: (link, frame, xyz, rpy) each)."""


def _v(t) -> str:
    return " ".join("0" if float(x) == 0.0 else repr(float(x)) for x in t)


def link_xml(name: str, link) -> str:
    m, c, i, box = link
    size, at = box[:3], box[3:]
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="{_v(c)}" rpy="0 0 0"/>
      <mass value="{m}"/>
      <inertia ixx="{i[0]}" ixy="0" ixz="0" iyy="{i[1]}" iyz="0" izz="{i[2]}"/>
    </inertial>
    <visual>
      <origin xyz="{_v(at)}" rpy="0 0 0"/>
      <geometry><box size="{_v(size)}"/></geometry>
      <material name="grey"><color rgba="0.75 0.75 0.78 1"/></material>
    </visual>
    <collision>
      <origin xyz="{_v(at)}" rpy="0 0 0"/>
      <geometry><box size="{_v(size)}"/></geometry>
    </collision>
  </link>
"""


def build(name: str) -> str:
    what, joints, links, (fxyz, frpy), *more = ROBOTS[name]
    frames = more[0] if more else ()
    out = ['<?xml version="1.0"?>',
           f"<!-- {what} Generated by",
           "     robots/make_family.py: edit that, not this. Units: m, rad, kg. -->",
           f'<robot name="{name}">']
    out += [link_xml(link, spec) for link, spec in links.items()]
    for jname, parent, child, kind, xyz, axis, lo, hi, effort, vel in joints:
        out.append(f"""  <joint name="{jname}" type="{kind}">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="{_v(xyz)}" rpy="0 0 0"/>
    <axis xyz="{_v(axis)}"/>
    <limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{vel}"/>
  </joint>
""")
    # the flange on the last link of the first chain (the last joint whose parent is not a
    # later joint's child: for a tree, the first branch's end)
    children = {j[2] for j in joints}
    first_end = [j for j in joints if j[2] not in {k[1] for k in joints}]
    last = first_end[0][2] if frames else joints[-1][2]
    assert last in children
    ends = [(last, "flange", fxyz, frpy), *frames]
    out.append("\n".join(f"""  <link name="{frame}"/>
  <joint name="{frame}_joint" type="fixed">
    <parent link="{link}"/>
    <child link="{frame}"/>
    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>
  </joint>
""" for link, frame, xyz, rpy in ends) + "</robot>\n")
    return "\n".join(out)


if __name__ == "__main__":
    data = Path(__file__).resolve().parent.parent / "pincal" / "data"
    for robot_name in ROBOTS:
        path = data / f"{robot_name}.urdf"
        path.write_text(build(robot_name))
        print(f"wrote {path}")
