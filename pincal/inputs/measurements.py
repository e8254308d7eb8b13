"""Observations that are not images (docs/spec.md section 1b): poses.csv and points.csv, read,
validated and written.

``poses.csv``: ``id,x,y,z,qw,qx,qy,qz,<joint>,...``: per row the measured pose of the target
frame in the sensor frame [m, unit quaternion (w, x, y, z)] and the joint readings [rad or m];
a tree's has ``target`` after ``id`` (the target whose pose the row is).

``points.csv``: ``id,point,x,y,z,<joint>,...``: per row one measured marker position [m] in the
tracker frame; rows with the same ``id`` are one robot pose and must carry the same joint readings.

Every problem raises :class:`pincal.errors.CaptureError` naming the file, line and column.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .csvfiles import data_rows, joint_columns, number_cell, read_csv_rows

POSE_COLUMNS = ("id", "x", "y", "z", "qw", "qx", "qy", "qz")
POINT_COLUMNS = ("id", "point", "x", "y", "z")
QUATERNION_TOL = 1e-3
"""A quaternion whose norm is off 1 by more than this is refused (a wrong column, not rounding)."""


@dataclass(frozen=True)
class PoseTable:
    """poses.csv: one measured sensor_T_target per robot pose."""

    ids: tuple[str, ...]
    poses: np.ndarray
    """(N, 4, 4) [m]."""
    joint_header: tuple[str, ...]
    joint_table: np.ndarray
    """(N, J) readings in header order."""
    stds: np.ndarray | None = None
    """(N, 6) each row's own standard deviation of its x, y, z [m] and rotation-vector
    components [rad] (poses.csv ``std_x, std_y, std_z[, std_rx, std_ry, std_rz]``: a tracker's
    per-reading figures; NaN: not given, the stated noise); None without such columns."""


STD_COLUMNS = ("std_x", "std_y", "std_z", "std_rx", "std_ry", "std_rz")
"""poses.csv's and points.csv's columns of a row's own standard deviation (docs/spec.md 1b):
position [m] and, for poses, optionally rotation [rad]; not joints."""


def split_stds(path: Path, header: list[str], joints: tuple[str, ...]):
    """(the joint columns without STD_COLUMNS, their indices in ``header``, {std column: its
    index in ``header``}); the position's three together or none, the rotation's three
    together or none. ``joints``: the header's last columns (a joint may be named like a
    fixed column: a gantry's ``x``, ``y``, ``z``)."""
    first = len(header) - len(joints)
    have = {c: first + joints.index(c) for c in STD_COLUMNS if c in joints}
    for group in (STD_COLUMNS[:3], STD_COLUMNS[3:]):
        given = [c for c in group if c in have]
        if given and len(given) < 3:
            missing = [c for c in group if c not in have]
            raise CaptureError(str(path), f"column {given[0]} needs {', '.join(missing)} beside "
                               "it: a row's own standard deviation is given per axis",
                               line=1, column=given[0])
    if any(c in have for c in STD_COLUMNS[3:]) and not any(c in have for c in STD_COLUMNS[:3]):
        raise CaptureError(str(path), "std_rx, std_ry, std_rz need std_x, std_y, std_z",
                           line=1, column="std_rx")
    cols = [first + k for k, j in enumerate(joints) if j not in have]
    return tuple(header[c] for c in cols), cols, have


def row_stds(path: Path, row: list[str], lineno: int, have: dict) -> list[float]:
    """A row's six standard deviations (NaN where not given), each a positive number or an
    empty cell (not given)."""
    out = []
    for c in STD_COLUMNS:
        if c not in have:
            out.append(math.nan)
            continue
        v = number_cell(path, row[have[c]], lineno, c, "a finite standard deviation",
                        empty=math.nan)
        if not (math.isnan(v) or v > 0):
            raise CaptureError(str(path), f"{row[have[c]]} is not a positive standard "
                               "deviation", line=lineno, column=c)
        out.append(v)
    return out


@dataclass(frozen=True)
class PointTable:
    """points.csv: measured marker positions, grouped into robot poses."""

    ids: tuple[str, ...]
    """Robot pose ids in order of first appearance."""
    joint_header: tuple[str, ...]
    joint_table: np.ndarray
    """(N, J) readings per robot pose, header order."""
    markers: tuple[str, ...]
    """Marker names in order of first appearance."""
    pose_index: np.ndarray
    """(M,) robot pose of each measured point, sorted."""
    marker_index: np.ndarray
    """(M,) marker of each measured point."""
    points: np.ndarray
    """(M, 3) [m] in the tracker frame."""
    stds: np.ndarray | None = None
    """(M, 3) each point's own standard deviation of x, y, z [m] (points.csv ``std_x, std_y,
    std_z``; NaN: not given, the stated noise); None without such columns."""


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
    q = np.array([w, x, y, z])
    return q if q[0] >= 0 else -q


def _rows(path: Path, fixed: tuple[str, ...], what: str):
    rows = read_csv_rows(path, what, f"{','.join(fixed)},<joint name>,...")
    header = [h.strip() for h in rows[0]]
    for c, name in enumerate(fixed):
        if len(header) <= c or header[c] != name:
            got = header[c] if len(header) > c else "nothing"
            raise CaptureError(str(path), f"column {c + 1} of the header must be '{name}', not "
                               f"'{got}'", line=1, column=c + 1)
    joints = joint_columns(path, header, len(fixed))
    body = [(lineno, [cell.strip() for cell in row])
            for lineno, row in data_rows(path, rows, len(header))]
    if not body:
        raise CaptureError(str(path), f"no rows: expected one row per {what}", line=2)
    return header, tuple(joints), body


def _check_quaternion(path: Path, v: list, lineno: int) -> None:
    """Refuse a row whose quaternion (qw, qx, qy, qz cells; ``v`` from x on) has a norm off 1,
    naming the line."""
    nq = float(np.linalg.norm(v[3:7]))
    if abs(nq - 1.0) > QUATERNION_TOL:
        raise CaptureError(str(path), f"the quaternion (qw, qx, qy, qz) has norm {nq:.6f}, "
                           "not 1", line=lineno, column="qw")


def _poses(values: list) -> np.ndarray:
    """The 4x4s (N, 4, 4) of rows' x, y, z, qw, qx, qy, qz cells (each ``v`` from x on), the
    quaternions normalised; one SciPy call for every row."""
    from scipy.spatial.transform import Rotation

    v = np.array([row[:7] for row in values], float).reshape(-1, 7)
    T = np.broadcast_to(np.eye(4), (len(v), 4, 4)).copy()
    if len(v):
        T[:, :3, :3] = Rotation.from_quat(v[:, [4, 5, 6, 3]]).as_matrix()
        T[:, :3, 3] = v[:, :3]
    return T


MM_LIKE_M = 100.0
"""[m] A measured position farther than this from the sensor's origin, for the median row,
is taken for millimetres (a laser tracker measures to some 80 m at most, and a robot's
workspace lies within a few metres of where it stands; in millimetres the same rows sit at
hundreds to thousands)."""


def check_metres(path: Path, positions: np.ndarray, column: str = "x") -> None:
    """Bad input naming the file when the measured positions (M, 3) look like millimetres:
    their median distance from the sensor's origin above :data:`MM_LIKE_M` metres."""
    P = np.asarray(positions, float).reshape(-1, 3)
    if not len(P):
        return
    d = float(np.median(np.linalg.norm(P, axis=1)))
    if d > MM_LIKE_M:
        raise CaptureError(str(path), f"the measured positions lie a median {d:.4g} from the "
                           f"sensor's origin: read as metres, that is farther than any tracker "
                           f"measures; these look like millimetres (read as millimetres, "
                           f"{d / 1000:.3g} m): positions are in metres, divide x, y, z by 1000",
                           column=column)


def read_poses_csv(path: Path) -> PoseTable:
    header, joints, body = _rows(path, POSE_COLUMNS, "measured pose")
    joints, cols, have = split_stds(path, header, joints)
    ids, poses, table, stds, used = [], [], [], [], set()
    for lineno, row in body:
        rid = row[0]
        if not rid or rid in used:
            raise CaptureError(str(path), f"id '{rid}' is empty or repeated", line=lineno,
                               column="id")
        used.add(rid)
        v = [number_cell(path, row[c], lineno, header[c]) for c in range(1, 8)]
        _check_quaternion(path, v, lineno)
        ids.append(rid)
        poses.append(v)
        table.append([number_cell(path, row[c], lineno, header[c]) for c in cols])
        if have:
            stds.append(row_stds(path, row, lineno, have))
    check_metres(path, np.array([v[:3] for v in poses], float))
    return PoseTable(tuple(ids), _poses(poses), joints, np.array(table).reshape(len(ids), -1),
                     np.array(stds, float) if have else None)


def read_tree_poses_csv(path: Path, tree) -> tuple[PoseTable, np.ndarray]:
    """A pose sensor's poses.csv of a tree (docs/spec.md 1f): ``id,target,x,y,z,qw,qx,qy,qz,
    <joint>,...``, each row one target's measured pose; (the table, its rows named
    ``ID@TARGET``; each row's target index). A target that is none of ``tree``'s, or an (id,
    target) twice, is refused naming its line."""
    header, joints, body = _rows(path, ("id", "target", *POSE_COLUMNS[1:]), "measured pose")
    joints, cols, have = split_stds(path, header, joints)
    names = [t.name for t in tree.targets]
    ids, poses, table, target, stds, used = [], [], [], [], [], set()
    for lineno, row in body:
        rid, tname = row[0], row[1]
        if tname not in names:
            raise CaptureError(str(path), f"target '{tname}' is none of capture.yaml's "
                               f"targets ({', '.join(names)})", line=lineno, column="target")
        if not rid or (rid, tname) in used:
            raise CaptureError(str(path), f"id '{rid}' of target '{tname}' is empty or "
                               "repeated", line=lineno, column="id")
        used.add((rid, tname))
        v = [number_cell(path, row[c], lineno, header[c]) for c in range(2, 9)]
        _check_quaternion(path, v, lineno)
        ids.append(f"{rid}@{tname}")
        poses.append(v)
        # a joint's cell may be empty: not recorded (off the row's target's path, checked
        # with the URDF: pincal.inputs.offpath)
        table.append([number_cell(path, row[c], lineno, header[c], empty=math.nan)
                      for c in cols])
        if have:
            stds.append(row_stds(path, row, lineno, have))
        target.append(names.index(tname))
    check_metres(path, np.array([v[:3] for v in poses], float))
    return (PoseTable(tuple(ids), _poses(poses), joints, np.array(table).reshape(len(ids), -1),
                      np.array(stds, float) if have else None), np.array(target, int))


def read_points_csv(path: Path, empty_joints: bool = False) -> PointTable:
    """points.csv (docs/spec.md 1b); ``empty_joints``: a joint's empty cell is NaN, not
    recorded (a tree's, off the row's target's path: :mod:`pincal.inputs.offpath`)."""
    header, joints, body = _rows(path, POINT_COLUMNS, "measured point")
    joints, cols, have = split_stds(path, header, joints)
    if any(c in have for c in STD_COLUMNS[3:]):
        raise CaptureError(str(path), "a measured point has no orientation: std_x, std_y, std_z "
                           "only", line=1, column="std_rx")
    ids, table, markers = [], [], []
    first_line: dict = {}
    index_of: dict = {}
    pose_of, marker_of, pts, stds, seen = [], [], [], [], set()
    for lineno, row in body:
        rid, marker = row[0], row[1]
        if not rid:
            raise CaptureError(str(path), "empty id", line=lineno, column="id")
        if not marker:
            raise CaptureError(str(path), "empty marker name", line=lineno, column="point")
        if (rid, marker) in seen:
            raise CaptureError(str(path), f"marker '{marker}' is listed twice for id '{rid}'",
                               line=lineno, column="point")
        seen.add((rid, marker))
        xyz = [number_cell(path, row[c], lineno, header[c]) for c in (2, 3, 4)]
        q = [number_cell(path, row[c], lineno, header[c],
                         empty=math.nan if empty_joints else None) for c in cols]
        if have:
            stds.append(row_stds(path, row, lineno, have)[:3])
        if rid not in first_line:
            first_line[rid] = lineno
            index_of[rid] = len(ids)
            ids.append(rid)
            table.append(q)
        elif not np.allclose(table[index_of[rid]], q, rtol=0, atol=1e-12, equal_nan=True):
            raise CaptureError(str(path), f"id '{rid}' has other joint readings than on line "
                               f"{first_line[rid]}: rows of one id are one robot pose",
                               line=lineno)
        if marker not in markers:
            markers.append(marker)
        pose_of.append(index_of[rid])
        marker_of.append(markers.index(marker))
        pts.append(xyz)
    check_metres(path, np.array(pts, float))
    pose_of = np.array(pose_of)
    order = np.argsort(pose_of, kind="stable")
    return PointTable(tuple(ids), joints, np.array(table).reshape(len(ids), -1), tuple(markers),
                      pose_of[order], np.array(marker_of)[order], np.array(pts)[order],
                      np.array(stds, float)[order] if have else None)


def write_poses_csv(path: Path, ids, poses: np.ndarray, joint_names, joint_values) -> None:
    """poses.csv from sensor_T_target (N, 4, 4) [m] and joint values (N, n)."""
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*POSE_COLUMNS, *joint_names])
        for rid, T, q in zip(ids, poses, joint_values, strict=True):
            quat = quaternion_from_rotation(T[:3, :3])
            w.writerow([rid, *(repr(float(v)) for v in T[:3, 3]),
                        *(repr(float(v)) for v in quat), *(repr(float(v)) for v in q)])


def write_points_csv(path: Path, ids, markers, pose_index, marker_index, points, joint_names,
                     joint_values) -> None:
    """points.csv: one row per measured point."""
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*POINT_COLUMNS, *joint_names])
        for i, m, p in zip(pose_index, marker_index, points, strict=True):
            w.writerow([ids[i], markers[m], *(repr(float(v)) for v in p),
                        *(repr(float(v)) for v in joint_values[i])])
