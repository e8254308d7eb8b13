"""``predict``: how accurate the calibrated robot is at the poses it will work at.

task.csv is a joints.csv without images: ``id,<joint name>,...`` (or ``image,...``), the first
column naming the row, one row per task pose [rad or m]. Per pose, predicted.csv holds its id
(a tree's: a row per pose and target, with a ``target`` column after the id) and joints,
then ``tool_mm`` and ``tool_p95_mm`` (the tool point's 1-sigma radial error and the radius
holding 95%, relative to the robot's base once the root placement no camera sees is
aligned away over the task poses), ``rot_deg``, ``target_px`` (what one image at that pose
would show of the model's error), with each pose's own error known ``expected_mm``,
``expected_p95_mm``, ``expected_px`` and ``expected_p95_px`` (the error a new pose will show),
``unseen`` (what the captures cannot see that moves the point there), and ``outside_joint``,
``outside_by`` (the joint whose reading lies farthest outside the range the captures covered,
and by how much [rad or m]; empty and 0 inside:
:mod:`pincal.model.ranges`): :mod:`pincal.identify.accuracy`, on the fit's own model rebuilt
from report.json (:meth:`pincal.model.calibration.Calibration.fit_model`).
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..identify.accuracy import PointSpec, TaskAccuracy, per_unit, task_accuracy
from ..inputs.task import read_task
from ..model.calibration import Calibration
from ..model.ranges import captured_range, outside, row_joints


def unseen_text(cal_or_report: dict) -> dict:
    """{fixed parameter: why} (report.json ``identifiability.fixed``)."""
    return dict((cal_or_report.get("identifiability") or {}).get("fixed") or {})


def predict(urdf: str | Path, task: str | Path, calibration, point: str | None = None,
            notes: list | None = None):
    """(row ids, the chain's readings (N, n less its mimic joints), :class:`TaskAccuracy`,
    their joint names) of a task.csv (or a measured poses.csv or points.csv: ``notes`` gets a
    sentence saying so) for a calibration (report.json's path, its dict or a
    :class:`Calibration`)."""
    cal = Calibration.of(calibration)
    spec = PointSpec.parse(point)
    chain = cal.chain(urdf)
    ids, Q = read_task(task, chain.kin, notes)
    fm = cal.fit_model(chain)
    target = None
    if cal.tree is not None:  # a tree: every task pose for each target, ids ID@TARGET
        names = [t.name for t in cal.tree.targets]
        T = len(names)
        ids = [f"{i}@{nm}" for i in ids for nm in names]
        Q = np.repeat(Q, T, axis=0)
        target = np.tile(np.arange(T), len(Q) // T)
    acc = accuracy_of(cal, chain, Q, spec, target, fm)
    span = captured_range(cal.report, chain.kin.n)
    if span is not None:
        acc = replace(acc, outside=outside(chain.kin, Q, *span,
                                           moves=row_joints(chain.kin, cal.tree, target)))
    return ids, chain.kin.readings(Q), acc, list(chain.kin.reading_names)


def accuracy_of(cal: Calibration, chain, Q: np.ndarray, spec: PointSpec, target=None,
                fm=None, detection=None) -> TaskAccuracy:
    """:class:`TaskAccuracy` of a calibration at its chain's joint values Q (N, n) (a tree's
    ``target`` per pose), on the fit's own model rebuilt from report.json (``fm``, when
    already made); ``detection`` (N,) [px^2] each pose's image's corners' mean predicted
    variance where the image is at hand (``evaluate``)."""
    fm = fm or cal.fit_model(chain)
    return task_accuracy(fm.model, fm.x, fm.free, fm.covariance, Q, spec, cal.kind,
                         cal.board_centre, cal.unseen_directions(), unseen_text(cal.report),
                         fm.names, target, cal.pose_noise(), fm.held_intrinsics, cal.boards,
                         detection)


def write_predicted(path: str | Path, ids, joint_names, Q: np.ndarray,
                    acc: TaskAccuracy) -> Path:
    """predicted.csv (the module docstring): lengths in mm, angles in degrees, pixels."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        tree = any("@" in str(i) for i in ids)
        expected = acc.expected_mm is not None
        out = acc.outside
        w.writerow(["id", *(["target"] if tree else []), *joint_names, "tool_mm",
                    "tool_p95_mm", "rot_deg", "target_px",
                    *(["expected_mm", "expected_p95_mm", "expected_px", "expected_p95_px"]
                      if expected else []),
                    "unseen", *(["outside_joint", "outside_by"] if out is not None else [])])
        for k, (name, q) in enumerate(zip(ids, Q, strict=True)):
            unseen = "; ".join(f"{p} ({v:.3g} {per_unit(p)})" for p, v in acc.unseen[k])
            first = list(str(name).rsplit("@", 1)) if tree else [name]
            w.writerow([*first, *(repr(float(v)) for v in q), f"{acc.tool_mm[k]:.6g}",
                        f"{acc.tool_p95_mm[k]:.6g}", f"{acc.rot_deg[k]:.6g}",
                        "" if acc.target_px is None else f"{acc.target_px[k]:.6g}",
                        *([f"{acc.expected_mm[k]:.6g}", f"{acc.expected_p95_mm[k]:.6g}",
                           "" if acc.expected_px is None else f"{acc.expected_px[k]:.6g}",
                           "" if acc.expected_p95_px is None
                           else f"{acc.expected_p95_px[k]:.6g}"]
                          if expected else []), unseen,
                        *([out.joint[k], f"{out.by[k]:.6g}"] if out is not None else [])])
    return path
