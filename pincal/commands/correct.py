"""``correct``: the commands that put the real arm where the URDF puts it.

targets.csv holds joint values for the URDF (what a planner that reads the nominal URDF sends);
each row's chain joints are replaced by the commands at which the calibrated arm reaches the
same tool pose (:func:`pincal.outputs.compensation.compensate`), the other columns kept as they
were, into commanded.csv. A mimic joint has no column of its own: its leader's is corrected.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..inputs.csvfiles import data_rows, joint_columns, number_cell, read_csv_rows
from ..model.calibration import Calibration
from ..model.chain import KinematicModel
from ..outputs.compensation import compensate


def correct(urdf, targets, calibration, out) -> str:
    """Write OUT (commanded.csv) from TARGETS with the calibration (a report.json); returns
    the line that says what was written: the rows, the largest command change per kind of
    joint [deg, mm] and how close the tool comes to where the URDF puts it."""
    targets, out = Path(targets), Path(out)
    if out.resolve() == targets.resolve():
        raise InputError(f"{out}: the output is the targets file; give another", culprit=str(out))
    cal = Calibration.load(calibration)
    rep = cal.report
    rows = read_csv_rows(targets, "target", "[image|id,]<joint>,...")
    header = rows[0]
    first = 1 if header and header[0] in ("image", "id") else 0
    names = joint_columns(targets, header, first)
    kin = KinematicModel.from_urdf(urdf, rep["tool_frame"])
    idx = kin.column_indices(list(names), f"{targets} header")
    cells, Q = [], []
    for lineno, row in data_rows(targets, rows, len(header)):
        vals = [number_cell(targets, c, lineno, header[k + first])
                for k, c in enumerate(row[first:])]
        cells.append(row)
        Q.append(vals)
    if not Q:
        raise InputError(f"{targets}: no target rows", culprit=str(targets))
    Q = np.array(Q, float)
    cmd, residual = compensate(cal, Q[:, idx], urdf=urdf)
    Q_out = Q.copy()
    read = np.array([c.follows is None for c in kin.chain])  # a mimic's column is its leader's
    Q_out[:, idx[read]] = cmd[:, read]
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row, q in zip(cells, Q_out, strict=True):
            w.writerow(row[:first] + [repr(float(v)) for v in q])
    change = np.abs(Q_out[:, idx] - Q[:, idx]).max(axis=0)  # per chain joint
    slides = np.array([c.kind == "prismatic" for c in kin.chain])
    parts = ([f"{np.degrees(change[~slides].max()):.4f} deg"] if (~slides).any() else []) + (
        [f"{change[slides].max() * 1e3:.3f} mm"] if slides.any() else [])
    m = rep.get("model") or {"kind": "geometric", "terms": []}
    return (f"wrote {out}: {len(Q)} rows, commands up to {' and '.join(parts)} from the "
            f"targets, the tool where {Path(urdf).name} puts "
            f"it to {residual:.1e} (the calibration's {m['kind']} model, {len(m['terms'])} "
            "non-geometric terms)")
