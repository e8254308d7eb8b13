"""The joint ranges a calibration's captures covered, and how far other poses lie outside them.

A fit sees the robot only where its captures took it: each chain joint j between the least and
the largest reading of the fit's rows, [lo_j, hi_j] (report.json
``predicted_accuracy.joint_range``, chain order, rad or m). A pose with a reading beyond that
is an extrapolation: what the captures could not tell apart inside the range (a harmonic from
the joint's zero, a compliance from an axis tilt) may part there, and a day's other session in
another region of the joint space shows it (a UR10 fitted with its shoulder pan in -5.4 .. -3.1
rad and scored at -3.1 .. -0.8). For each pose the excess e = max_j max(lo_j - q_j, q_j - hi_j,
0) (in that joint's unit) and the joint it is largest at; ``predict`` and ``evaluate`` name
them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INSIDE = 1e-9
"""[rad or m] An excess up to this is inside (the range's own ends, rounding)."""


@dataclass(frozen=True)
class Outside:
    """How far each pose lies outside the captured ranges."""

    by: np.ndarray
    """(N,) the largest excess of each pose [its joint's unit: rad or m], 0 inside."""
    joint: list
    """(N,) the joint it is largest at, '' inside."""
    prismatic: dict
    """{joint name: True for a prismatic joint (its unit m)}."""

    @property
    def count(self) -> int:
        return int(np.sum(self.by > INSIDE))

    def summary(self) -> dict:
        """eval.json's / predict's ``outside_captured``: {rows, of, joints: {name: {rows,
        max}}} with max in the joint's unit (rad or m)."""
        joints: dict = {}
        for b, j in zip(self.by, self.joint, strict=True):
            if b > INSIDE:
                e = joints.setdefault(j, {"rows": 0, "max": 0.0,
                                          "unit": "m" if self.prismatic.get(j) else "rad"})
                e["rows"] += 1
                e["max"] = max(e["max"], float(b))
        return {"rows": self.count, "of": len(self.by), "joints": joints}


def captured_range(report: dict, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo, hi) (n,) of report.json ``predicted_accuracy.joint_range``, None when a report has
    none (or one of another chain's length)."""
    r = (report.get("predicted_accuracy") or {}).get("joint_range") or {}
    lo, hi = r.get("lower"), r.get("upper")
    if lo is None or hi is None or len(lo) != n or len(hi) != n:
        return None
    return np.asarray(lo, float), np.asarray(hi, float)


def outside(kin, Q: np.ndarray, lo: np.ndarray, hi: np.ndarray, moves=None) -> Outside:
    """:class:`Outside` of the poses Q (N, n, chain order) for the range [lo, hi]; ``moves``
    (N, n) bool: the joints that move each row's measurement (a tree's, :func:`row_joints`),
    the others not judged (the other arm's reading moves nothing a row of this hand sees)."""
    Q = np.asarray(Q, float).reshape(-1, len(lo))
    ex = np.maximum(np.maximum(lo[None, :] - Q, Q - hi[None, :]), 0.0)
    if moves is not None:
        ex = np.where(np.asarray(moves, bool).reshape(ex.shape), ex, 0.0)
    k = np.argmax(ex, axis=1) if ex.size else np.zeros(len(Q), int)
    by = ex[np.arange(len(Q)), k] if ex.size else np.zeros(len(Q))
    names = list(kin.joint_names)
    return Outside(by, [names[j] if b > INSIDE else "" for j, b in zip(k, by, strict=True)],
                   {c.name: c.kind == "prismatic" for c in kin.chain})


def row_joints(kin, tree, target) -> np.ndarray | None:
    """(N, n) bool: the chain joints that move each row's target or the sensor carrying the
    camera (``tree`` a :class:`pincal.model.placement.Tree`, ``target`` each row's index into
    its targets); None for a chain (every joint moves every row)."""
    if tree is None or target is None:
        return None
    sensor = kin.supports(tree.sensor_frame) if tree.carried else np.zeros(kin.n, bool)
    per = np.array([kin.supports(t.frame) | sensor for t in tree.targets])
    return per[np.asarray(target, int)]


def outside_lines(summary: dict | None, where: str) -> list[str]:
    """The summary's line naming the poses beyond the captured ranges (none when inside)."""
    if not summary or not summary.get("rows"):
        return []
    parts = [f"{j} by up to {e['max'] * 1e3:.1f} mm" if e["unit"] == "m" else
             f"{j} by up to {np.degrees(e['max']):.1f} deg" for j, e in
             sorted(summary["joints"].items(), key=lambda kv: -kv[1]["rows"])]
    return [f"{summary['rows']} of {summary['of']} {where} lie outside the joint ranges the "
            f"captures covered ({', '.join(parts)}): there the calibration extrapolates, and "
            "what the captures could not tell apart may show; capture poses there to know"]
