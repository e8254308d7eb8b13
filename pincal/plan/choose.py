"""What plan's strategies share: the greedy choice on information factors, the travel
order of the poses chosen, and the joints.csv they are written to (:mod:`pincal.plan.poses`
for one chain, :mod:`pincal.plan.tree` for a tree)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

SPREADS_DEG = (10.0, 25.0, 45.0)
"""Candidates are drawn about the seed poses with one of these spreads [deg] each."""


def draw_about(seeds: np.ndarray, lo: np.ndarray, hi: np.ndarray, count: int,
               rng: np.random.Generator) -> np.ndarray:
    """``count`` configurations (count, n): a seed pose each, drawn at random, plus a normal
    draw of one of :data:`SPREADS_DEG` per joint, clipped to the limits lo .. hi."""
    base = seeds[rng.integers(len(seeds), size=count)]
    spread = np.radians(np.array(SPREADS_DEG))[rng.integers(len(SPREADS_DEG), size=count)]
    return np.clip(base + rng.normal(0, 1, base.shape) * spread[:, None], lo, hi)


def travel(Q: np.ndarray, start: np.ndarray) -> float:
    """Joint travel [rad] of visiting Q (M, n) in order from ``start`` (n,): the sum over the
    moves of the largest joint change (what sets a move's duration)."""
    path = np.vstack([start[None], Q])
    return float(np.abs(np.diff(path, axis=0)).max(axis=1).sum()) if len(Q) else 0.0


def order_by_travel(Q: np.ndarray, start: np.ndarray) -> np.ndarray:
    """An order of Q (indices) with short joint travel from ``start``: nearest neighbour (by
    the largest joint change), then 2-opt reversals while they shorten the path."""
    n = len(Q)
    if n < 2:
        return np.arange(n)
    left = list(range(n))
    order, cur = [], start
    while left:
        k = min(left, key=lambda i: float(np.abs(Q[i] - cur).max()))
        order.append(k)
        left.remove(k)
        cur = Q[k]
    order = np.array(order)
    best = travel(Q[order], start)
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                trial = order.copy()
                trial[i:j + 1] = trial[i:j + 1][::-1]
                t = travel(Q[trial], start)
                if t < best - 1e-12:
                    order, best, improved = trial, t, True
    return order


def greedy(S_existing: np.ndarray, S_cand: np.ndarray, n: int, gain,
            A0: np.ndarray | None = None) -> list[int]:
    """Indices of n candidates chosen one by one, each maximising gain(A^-1, S_cand) (M,) for
    the information matrix A of the poses so far (``A0``, else the existing poses' factors; a
    tiny ridge keeps it invertible)."""
    F = S_cand.shape[2]
    A = (np.array(A0, float) if A0 is not None else
         np.einsum("nif,nig->fg", S_existing, S_existing) if len(S_existing)
         else np.zeros((F, F)))
    ridge = 1e-9 * max(np.trace(A), np.einsum("nif,nif->", S_cand, S_cand) / len(S_cand)) / F
    A = A + ridge * np.eye(F)
    chosen: list[int] = []
    free = np.ones(len(S_cand), bool)
    for _ in range(min(n, len(S_cand))):
        g = gain(np.linalg.inv(A), S_cand)
        g[~free] = -np.inf
        c = int(np.argmax(g))
        chosen.append(c)
        free[c] = False
        A = A + S_cand[c].T @ S_cand[c]
    return chosen


def greedy_d_optimal(S_existing: np.ndarray, S_cand: np.ndarray, n: int,
                     A0: np.ndarray | None = None) -> list[int]:
    """n candidates, each maximising log det of the information matrix: by the matrix
    determinant lemma on the candidate's d x F factor (6 rows an image; a tree's pose stacks
    its targets'), log det(I + S A^-1 S^T). ``A0``: the information so far, instead of the
    existing poses' factors."""
    d = S_cand.shape[1]

    def gain(Ainv, S):
        return np.linalg.slogdet(np.eye(d) + S @ Ainv @ np.transpose(S, (0, 2, 1)))[1]

    return greedy(S_existing, S_cand, n, gain, A0)


def write_joints_csv(path: Path, names: list[str], joint_names, Q: np.ndarray,
                     predicted_mm=None, kin=None) -> None:
    """A joints.csv of planned poses (with ``predicted_mm``, the column plan --task adds);
    ``kin``: the chain whose readings are written (a mimic joint has no column)."""
    if kin is not None:
        joint_names, Q = kin.reading_names, kin.readings(Q)
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", *joint_names] + (["predicted_mm"] if predicted_mm is not None
                                              else []))
        for k, (nm, q) in enumerate(zip(names, Q, strict=True)):
            w.writerow([nm, *(repr(float(v)) for v in q)]
                       + ([f"{predicted_mm[k]:.6g}"] if predicted_mm is not None else []))
