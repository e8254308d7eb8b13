"""Rows whose target was measured as the same body moved: a marker body re-identified.

A motion-capture system fits its rigid body to the markers it sees. When it labels them anew
(a marker set with a near symmetry, markers hidden and found again) the body it reports is the
same body moved by one rigid motion P of its own frame, for every row of that episode: the pose
measured is M_i = M_true,i . P (its axes permuted about a point of the body, its origin moving
with them). The fit's rows of the episode then disagree with the others by 90 or 180 degrees;
a robust fit rejects them as outliers and tells nothing of why.

With a fit's prediction M^_i of each row (sensor_T_target, the row's target for a tree), the
row's own motion of the target is P_i = M^_i^-1 M_i [m]: near the identity on the rows that
fit, the same P far from it on the rows of one episode. A *cluster* is
:data:`MIN_ROWS` or more rows of one target whose P_i turn the target :data:`TURN_DEG` or more
and agree with one another within :data:`AGREE_DEG` and :data:`AGREE_M`, among a target's rows
most of which fit (:data:`FIT_DEG`); its motion P is their chordal mean. :func:`clusters`
finds them; :func:`corrected` takes each cluster's rows back to the body's first
identification (M_i P^-1), so that the fit holds them as rows of the target:
the fit is repeated from there and P found again on its prediction (:data:`ROUNDS`), which
fits P with the rest as one least squares would (alternating between P and the others). The
covariance does not count P's own uncertainty (6 numbers from a cluster's rows); the report
names every cluster (report.json ``reidentified``).

P is reported as a screw: the turn (degrees) about an axis (a unit vector in the target's
frame) through a point of that frame [m], and a slide along it [m].
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..model.geometry import chordal_mean, invert, inverts, rotation_angle

TURN_DEG = 20.0
"""A row whose target turned this much or more from the fit's prediction may be re-identified
(a re-labelled marker set turns its body by a symmetry of the set: 90, 120 or 180 degrees; a
fit's own errors are tenths of a degree)."""
AGREE_DEG = 5.0
AGREE_M = 0.02
"""Rows of one cluster agree on P within this turn [deg] and this shift [m] (the fit's errors
at rows it has not held, a few mm and tenths of a degree, well inside)."""
MIN_ROWS = 3
"""A cluster has at least this many rows (fewer: single outliers, a wrong joint reading)."""
ROUNDS = 2
"""Fits after the first: each finds P on the last one's prediction."""
FIT_DEG = 1.0
"""Clusters are looked for only where most of a target's rows fit: more than half of them
turned less than :data:`TURN_DEG` from the prediction, their median under this [deg] (a wrong
mount declared or a failed start turns every row, and consecutive poses agree on their turn:
taking those back would hide the fault)."""


@dataclass(frozen=True)
class Cluster:
    """Rows measured with their target re-identified by one rigid motion ``P`` of its frame."""

    target: int
    """The rows' target (index into a tree's targets; 0 for one target)."""
    rows: tuple[int, ...]
    """The rows (index into the observations record's rows)."""
    P: np.ndarray
    """(4, 4) the body's motion in its own frame [m]: measured = true . P."""

    def screw(self) -> dict:
        """{turn_deg, axis, point_m, slide_m}: P as a turn about an axis through
        a point of the target frame and a slide along it."""
        from ..model.chain import log6  # Pinocchio: not loaded where the summary's lines are

        R, t = self.P[:3, :3], self.P[:3, 3]
        w = log6(self.P)[3:]
        angle = float(np.linalg.norm(w))
        axis = w / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
        slide = float(axis @ t)
        point = np.linalg.lstsq(np.eye(3) - R, t - slide * axis, rcond=1e-9)[0]
        point = point - (axis @ point) * axis  # the axis' point nearest the frame's origin
        return {"turn_deg": float(np.degrees(angle)), "axis": axis.tolist(),
                "point_m": point.tolist(), "slide_m": slide}


def row_motions(model, x, observations) -> np.ndarray:
    """P_i = M^_i^-1 M_i (N, 4, 4) [m] of each row of pose observations (module docstring)."""
    o = observations
    pred = model.sensor_T_target(x, o.joint_values, o.session, o.target)
    return inverts(pred) @ np.asarray(o.poses, float)


def _apart(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(turn [deg], shift [m]) of A^-1 B."""
    D = invert(A) @ B
    return float(np.degrees(rotation_angle(D[:3, :3]))), float(np.linalg.norm(D[:3, 3]))


def clusters(model, x, observations, rows) -> list[Cluster]:
    """The clusters (module docstring) among pose observations fitted at ``x``; ``rows`` (N,)
    each observation row's index in the observations record."""
    o = observations
    P = row_motions(model, x, o)
    tgt = np.zeros(len(P), int) if o.target is None else np.asarray(o.target, int)
    turn = np.array([np.degrees(rotation_angle(p[:3, :3])) for p in P])
    out = []
    for k in np.unique(tgt):
        mine = tgt == k
        rest = mine & (turn < TURN_DEG)
        if rest.sum() <= 0.5 * mine.sum() or np.median(turn[rest]) > FIT_DEG:
            continue  # no majority that fits: a wrong mount, not a body re-identified
        left = [i for i in np.flatnonzero(mine & (turn >= TURN_DEG))]
        while left:
            seed = left[0]
            members = [i for i in left if all(v <= lim for v, lim in
                                               zip(_apart(P[seed], P[i]), (AGREE_DEG, AGREE_M),
                                                   strict=True))]
            mean = chordal_mean(P[members])
            members = [i for i in left if all(v <= lim for v, lim in
                                               zip(_apart(mean, P[i]), (AGREE_DEG, AGREE_M),
                                                   strict=True))] or [seed]
            left = [i for i in left if i not in members and i != seed]
            if len(members) >= MIN_ROWS:
                out.append(Cluster(int(k), tuple(int(rows[i]) for i in members),
                                   chordal_mean(P[members])))
    return out


def refreshed(found: list[Cluster], model, x, observations, rows, measured) -> list[Cluster]:
    """Each cluster's P found again at a later fit ``x`` (its rows' P_i on ``measured``: the
    poses as measured, (N_record, 4, 4))."""
    pos = {int(r): i for i, r in enumerate(rows)}
    out = []
    o = observations
    for c in found:
        idx = [pos[r] for r in c.rows if r in pos]
        sub = replace(o, joint_values=o.joint_values[idx],
                      poses=np.asarray(measured, float)[list(c.rows)],
                      session=None if o.session is None else np.asarray(o.session)[idx],
                      target=None if o.target is None else np.asarray(o.target)[idx],
                      image_index=np.arange(len(idx)), row_scale=None)
        out.append(replace(c, P=chordal_mean(row_motions(model, x, sub))))
    return out


def corrected(table, found: list[Cluster]):
    """A pose table (:class:`pincal.inputs.measurements.PoseTable`) with each cluster's rows
    taken back to the body's first identification: M_i P^-1."""
    poses = np.array(table.poses, float)
    for c in found:
        idx = list(c.rows)
        poses[idx] = poses[idx] @ invert(c.P)
    return replace(table, poses=poses)


def entries(found: list[Cluster], names, target_names=None) -> list[dict]:
    """report.json ``reidentified``: per cluster {target, rows (their names), turn_deg, axis,
    point_m, slide_m, P} [m, deg]."""
    return [{"target": None if target_names is None else target_names[c.target],
             "rows": [names[r] for r in c.rows], **c.screw(), "P": c.P.tolist()}
            for c in found]


def lines(entries_: list[dict], fitted: bool = True) -> list[str]:
    """The summary's line for each cluster (``fitted``: fit's, which took the rows back;
    else evaluate's, which scores them as measured)."""
    out = []
    for e in entries_:
        rows = e["rows"]
        which = ", ".join(rows[:4]) + (", ..." if len(rows) > 4 else "")
        of = f"target '{e['target']}'" if e.get("target") else "the target"
        p = np.round(np.asarray(e["point_m"]) * 1e3, 1) + 0.0  # no "-0.0"
        out.append(f"{len(rows)} rows ({which}) measured {of} as the same body turned "
                   f"{e['turn_deg']:.1f} deg about an axis through ({p[0]:.1f}, {p[1]:.1f}, "
                   f"{p[2]:.1f}) mm of its frame: its markers re-identified (the body's axes "
                   "permuted); "
                   + ("fitted as the body moved by that for those rows (report.json "
                      "reidentified)" if fitted else
                      "scored as measured, the totals include them (fit takes such rows back)")
                   + "; check the tracker's rigid-body definition")
    return out
