"""task.csv: the poses the robot will work at, a joints.csv without images.

``id,<joint name>,...`` (or ``image,...``): the first column names the row, one row per task
pose [rad or m], every movable joint of the chain a column (others ignored). Read as
spreadsheets write it (:mod:`pincal.inputs.csvfiles`); bad input names the file, line and
column."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .csvfiles import data_rows, joint_columns, number_cell, read_csv_rows
from .limits import check_joint_limits


def read_task(path: str | Path, kin) -> tuple[list[str], np.ndarray]:
    """(row ids, chain joint values (N, n)) of a task.csv for the chain ``kin``; bad input names
    the file, line and column (a joint not on the URDF, a chain joint without a column, a
    number that is not one or not finite, a value outside the joint's limits)."""
    path = Path(path)
    rows = read_csv_rows(path, "task pose", "id,<joint name>,...")
    header = [h.strip() for h in rows[0]]
    if header[0] not in ("id", "image"):
        raise CaptureError(str(path), f"the header must start with 'id' (or 'image'), the "
                           f"column that names each task pose, not '{header[0]}'", line=1,
                           column=1)
    names = joint_columns(path, header, 1)
    idx = kin.column_indices(list(names), f"{path} header")
    ids, values = [], []
    for lineno, row in data_rows(path, rows, len(header)):
        ids.append(row[0].strip() or f"line {lineno}")
        values.append([number_cell(path, c.strip(), lineno, header[k + 1],
                                   "a finite joint value") for k, c in enumerate(row[1:])])
    if not ids:
        raise CaptureError(str(path), "no task poses: expected one row per pose", line=2)
    Q = np.array(values, float)[:, idx]
    check_joint_limits(kin, Q, ids, str(path))
    return ids, Q
