"""capture.yaml ``held_joints``: joints a capture did not record, each held at one value.

A joint locked during the capture, or an arm not in this run of a tree, has no column in
joints.csv, poses.csv or points.csv; capture.yaml gives its value [rad or m], and the capture's
joint table (and its measured table) get a column of that value in every row, so that every
later reader sees a table as if it had been recorded.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .csvfiles import number_value


def with_held(cap, held, ypath: Path):
    """capture.yaml ``held_joints: {NAME: value}`` [rad or m]: joints the capture did not record
    (the other arm, a joint locked), each a column of its one value in every row of the joint
    table (and of the measured table). A joint that also has a column, a value that is not a
    finite number, or anything but a mapping is refused naming the key."""
    if held is None:
        return cap
    if not isinstance(held, dict) or not held:
        raise CaptureError(str(ypath), "must map joint names to their values [rad or m]",
                           key="held_joints")
    names, values = [], []
    for name, v in held.items():
        name = str(name)
        if name in cap.joint_header:
            raise CaptureError(str(ypath), f"joint '{name}' has a column of its own in "
                               f"{cap.csv_path.name}: give it one or the other",
                               key=f"held_joints.{name}")
        names.append(name)
        values.append(number_value(v, ypath, f"held_joints.{name}"))
    return replace(with_columns(cap, names, values), held_joints=tuple(names))


def with_columns(cap, names, values):
    """``cap`` with a column per joint of ``names``, its one value of ``values`` [rad or m] in
    every row of the joint table (and of the measured table)."""
    names = tuple(names)
    N = len(cap.joint_table)
    table = np.hstack([np.asarray(cap.joint_table, float).reshape(N, -1),
                       np.tile(np.array(values, float), (N, 1))])
    header = tuple(cap.joint_header) + tuple(names)
    measured = cap.measured
    if measured is not None and hasattr(measured, "joint_table"):
        M = len(measured.joint_table)
        measured = replace(measured, joint_header=header, joint_table=np.hstack(
            [np.asarray(measured.joint_table, float).reshape(M, -1),
             np.tile(np.array(values, float), (M, 1))]))
    return replace(cap, joint_header=header, joint_table=table, measured=measured)
