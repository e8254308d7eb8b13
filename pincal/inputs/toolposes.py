"""Tool poses instead of joints: ``tool_poses.csv`` and the robot it makes.

A hand-eye capture has no joint readings and no URDF: the robot is the tool poses its controller
reports, ``image,x,y,z,qw,qx,qy,qz`` per row (the tool frame in the robot's base frame [m, unit
quaternion]). pincal turns them into a chain that reproduces any pose exactly, so every stage
runs unchanged: three prismatic joints along the base's x, y, z, then three revolute joints about
z, y and x (base_T_tool = Trans(x, y, z) . Rz(yaw) . Ry(pitch) . Rx(roll)), and each row into
those six joint values. Its kinematics are held in a hand-eye fit (``--params placements``), so
the chain's own singularity at pitch = +-90 degrees never enters a Jacobian.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .csvfiles import number_cell, read_csv_rows
from .measurements import check_metres

POSE_JOINTS = ("tool_x", "tool_y", "tool_z", "tool_yaw", "tool_pitch", "tool_roll")
"""The chain's joints: prismatic x, y, z [m], revolute yaw, pitch, roll [rad]."""
HEADER = ("image", "x", "y", "z", "qw", "qx", "qy", "qz")
UNIT_TOL = 1e-3
"""A quaternion whose norm is further than this from 1 is refused (not a rotation)."""
TRAVEL_M = 100.0
"""The prismatic joints' limits [m] (the poses are never outside)."""


def read_tool_poses(path: Path, images_dir: Path | None) -> tuple[tuple[str, ...], np.ndarray]:
    """(image names, base_T_tool (N, 4, 4) [m]) of tool_poses.csv; bad input names the file,
    line and column (a missing image, a number that is not one, a quaternion that is not unit
    length)."""
    from scipy.spatial.transform import Rotation

    rows = read_csv_rows(path, "robot image", ",".join(HEADER))
    if not rows or tuple(c.strip() for c in rows[0]) != HEADER:
        raise CaptureError(str(path), f"the header must be {','.join(HEADER)}", line=1)
    names, poses = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or not any(c.strip() for c in row):
            continue
        if len(row) != len(HEADER):
            raise CaptureError(str(path), f"{len(row)} cells, expected {len(HEADER)}",
                               line=lineno)
        name = row[0].strip()
        if images_dir is not None and not (images_dir / name).is_file():
            raise CaptureError(str(path), f"image '{name}' is not under {images_dir}",
                               line=lineno, column="image")
        v = [number_cell(path, c.strip(), lineno, col) for c, col in zip(row[1:], HEADER[1:],
                                                                          strict=True)]
        q = np.array(v[3:])
        if abs(np.linalg.norm(q) - 1.0) > UNIT_TOL:
            raise CaptureError(str(path), f"row '{name}': the quaternion (qw, qx, qy, qz) has "
                               f"norm {np.linalg.norm(q):.6f}, not 1", line=lineno)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(q[[1, 2, 3, 0]] / np.linalg.norm(q)).as_matrix()
        T[:3, 3] = v[:3]
        names.append(name)
        poses.append(T)
    if len(set(names)) != len(names):
        raise CaptureError(str(path), "an image is named twice")
    if not names:
        raise CaptureError(str(path), "no rows")
    check_metres(path, np.array([T[:3, 3] for T in poses]))
    return tuple(names), np.array(poses)


def pose_joints(poses: np.ndarray) -> np.ndarray:
    """(N, 6) joint values of the chain (:data:`POSE_JOINTS`) that reproduce base_T_tool."""
    from scipy.spatial.transform import Rotation

    P = np.asarray(poses, float)
    zyx = Rotation.from_matrix(P[:, :3, :3]).as_euler("ZYX")  # yaw, pitch, roll
    return np.c_[P[:, :3, 3], zyx]


def pose_robot_urdf(tool_frame: str) -> str:
    """The URDF of the chain, its last link named ``tool_frame``."""
    links = ["base", "tool_x_link", "tool_y_link", "tool_z_link", "tool_yaw_link",
             "tool_pitch_link", tool_frame]
    axes = ("1 0 0", "0 1 0", "0 0 1", "0 0 1", "0 1 0", "1 0 0")
    out = ['<?xml version="1.0"?>', '<robot name="tool_poses">']
    out += [f'  <link name="{n}"/>' for n in links]
    for k, (name, axis) in enumerate(zip(POSE_JOINTS, axes, strict=True)):
        prismatic = k < 3
        lim = TRAVEL_M if prismatic else 3.2
        out += [f'  <joint name="{name}" type="{"prismatic" if prismatic else "revolute"}">',
                f'    <parent link="{links[k]}"/>', f'    <child link="{links[k + 1]}"/>',
                '    <origin xyz="0 0 0" rpy="0 0 0"/>', f'    <axis xyz="{axis}"/>',
                f'    <limit lower="{-lim}" upper="{lim}" effort="1" velocity="1"/>',
                '  </joint>']
    out.append("</robot>")
    return "\n".join(out) + "\n"
