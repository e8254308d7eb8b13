"""task.csv: the poses the robot will work at, a joints.csv without images.

``id,<joint name>,...`` (or ``image,...``): the first column names the row, one row per task
pose [rad or m], every movable joint of the chain a column (others ignored). A measured
poses.csv or points.csv (``id,x,y,z,qw,qx,qy,qz,...``, ``id,point,x,y,z,...``, a tree's with
``target``) is taken as one too: its joint columns, one pose per id (the first row of each: a
points.csv has a row per marker), the measured columns left out and said so. Read as
spreadsheets write it (:mod:`pincal.inputs.csvfiles`); bad input names the file, line and
column."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .csvfiles import data_rows, joint_columns, number_cell, read_csv_rows
from .limits import check_joint_limits

MEASURED = {"poses.csv": ("x", "y", "z", "qw", "qx", "qy", "qz"),
            "points.csv": ("point", "x", "y", "z"),
            "a tree's poses.csv": ("target", "x", "y", "z", "qw", "qx", "qy", "qz")}
"""The measured columns after ``id`` of the measurement files a task may be read from."""


def read_task(path: str | Path, kin, notes: list | None = None) -> tuple[list[str], np.ndarray]:
    """(row ids, chain joint values (N, n)) of a task.csv for the chain ``kin``; bad input names
    the file, line and column (a joint not on the URDF, a chain joint without a column, a
    number that is not one or not finite, a value outside the joint's limits). ``notes``: a
    list that gets a sentence when the file is a measurement file (module docstring)."""
    path = Path(path)
    rows = read_csv_rows(path, "task pose", "id,<joint name>,...")
    header = [h.strip() for h in rows[0]]
    if header[0] not in ("id", "image"):
        raise CaptureError(str(path), f"the header must start with 'id' (or 'image'), the "
                           f"column that names each task pose, not '{header[0]}'", line=1,
                           column=1)
    kind, skip = next(((k, len(cols)) for k, cols in MEASURED.items()
                       if tuple(header[1:1 + len(cols)]) == cols), (None, 0))
    names = joint_columns(path, header, 1 + skip)
    idx = kin.column_indices(list(names), f"{path} header")
    ids, values, seen = [], [], set()
    for lineno, row in data_rows(path, rows, len(header)):
        rid = row[0].strip() or f"line {lineno}"
        if kind is not None and rid in seen:  # a marker's or a target's row of a pose given
            continue
        seen.add(rid)
        ids.append(rid)
        values.append([number_cell(path, c.strip(), lineno, header[k + 1 + skip],
                                   "a finite joint value")
                       for k, c in enumerate(row[1 + skip:])])
    if kind is not None and notes is not None:
        notes.append(f"{path} is a {kind}: its joint columns taken as the task, one pose per "
                     f"id ({len(ids)}), its measured columns ({', '.join(MEASURED[kind])}) "
                     "ignored")
    if not ids:
        raise CaptureError(str(path), "no task poses: expected one row per pose", line=2)
    Q = np.array(values, float)[:, idx]
    check_joint_limits(kin, Q, ids, str(path))
    return ids, Q
