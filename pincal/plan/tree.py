"""``plan`` on a tree (docs/spec.md 1f): the next poses of a humanoid, a dual arm or a cell.

As for one chain (:mod:`pincal.plan.poses`), from a first calibration of the tree and its
capture.yaml (targets, boards, sensor frame, camera):

1. **Candidates**: random configurations of every joint of the tree within its limits, drawn
   about the captured rows (else the zero pose) with spreads of 10, 25 and 45 degrees, kept
   when the calibrated model says at least one target's board is seen well (in view
   ``margin_px`` inside the image, in front, turned at most ``max_tilt_deg`` from the line of
   sight, its squares at least ``min_square_px``).
2. **Information**: a candidate's factor S (d T x F) stacks, for each target in view, the d x F
   factor of its board's corners at the calibration (:meth:`pincal.model.predict.ChainModel.
   image_factors`; zeros for a target out of view), so S^T S is the whole pose's J^T J over
   the fit's identifiable parameters.
3. **Choice**: D-optimal (log det of the information, by the determinant lemma on S), random,
   or with ``--task`` the task's I-optimal criterion to ``--target-mm``
   (:func:`pincal.plan.task.greedy_task`: every task pose for each target, the point on its
   frame, relative to the sensor's frame where the tree carries it), in an order of short
   joint travel.

Collisions are not checked on a tree (its links' pairs are not built here): the summary says
so, and every pose is the user's to check.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..inputs.captures import TOP_KEYS, check_keys, parse_tree, read_yaml
from ..model.calibration import Calibration
from ..model.observations import CornerObservations
from ..options import PlanOptions
from .choose import draw_about
from .visibility import square_px, visible

TREE_REJECTS = ("no board in view", "boards too small")


def tree_rig(capture_yaml: Path, cal: Calibration):
    """(tree, boards) of capture.yaml, which must be the calibration's tree (images)."""
    data = read_yaml(capture_yaml)
    check_keys(data, TOP_KEYS, capture_yaml)
    if data.get("observations", "images") != "images":
        raise InputError(f"{capture_yaml}: plan chooses poses for images of boards "
                         "(observations: images)", culprit=str(capture_yaml))
    if "targets" not in data:
        raise InputError(f"{capture_yaml}: the calibration is of a tree (targets "
                         f"{', '.join(t.name for t in cal.tree.targets)}); give its capture.yaml",
                         culprit=str(capture_yaml))
    tree, boards = parse_tree(data, capture_yaml)
    if tree != cal.tree:
        raise InputError(f"{capture_yaml}: its targets and sensor_frame differ from the "
                         "calibration's", culprit=str(capture_yaml))
    return tree, boards


def _rows(Q: np.ndarray, seen: np.ndarray, boards) -> CornerObservations:
    """Every board's corners of every (pose, target in view): the rows' observations."""
    idx, pts, tgt, jv = [], [], [], []
    for i, q in enumerate(Q):
        for k in np.flatnonzero(seen[i]):
            p = boards[k].object_points()
            idx.append(np.full(len(p), len(jv)))
            pts.append(p)
            tgt.append(k)
            jv.append(q)
    n = len(jv)
    return CornerObservations(np.array(jv).reshape(n, -1), np.concatenate(idx or [[]]).astype(
        int), np.vstack(pts or [np.zeros((0, 3))]), None, None, np.array(tgt, int))


def pose_factors(fm, Q: np.ndarray, seen: np.ndarray, boards) -> np.ndarray:
    """S (M, d T, F): each pose's factor, its targets' in view stacked, d the rows of one
    view's (6, and the intrinsics' with them when the fit refined them; module docstring)."""
    T = seen.shape[1]
    F = len(fm.free)
    if not seen.any():
        return np.zeros((len(Q), 6 * T, F))
    obs = _rows(Q, seen, boards)
    obs = CornerObservations(obs.joint_values, obs.image_index, obs.board_points,
                             np.zeros((len(obs.board_points), 2)), None, obs.target)
    S, _ = fm.model.image_factors(fm.x, obs, fm.free)
    d = S.shape[1]
    out = np.zeros((len(Q), d * T, F))
    r = 0
    for i in range(len(Q)):
        for k in np.flatnonzero(seen[i]):
            out[i, d * k:d * k + d] = S[r]
            r += 1
    return out


def candidates(fm, intr, boards, seeds: np.ndarray, opts: PlanOptions,
               rng: np.random.Generator, max_tries: int = 60):
    """(Q (M, n), seen (M, T) bool, {reason: count}) of candidate poses (module docstring)."""
    kin = fm.model.kinematics
    lo, hi = kin.limits()
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    iv, size = intr.vector(), intr.image_size
    T = len(boards)
    keep_q, keep_s = [], []
    rejected = dict.fromkeys(TREE_REJECTS, 0)
    batch = max(opts.candidates, 200)
    for _ in range(max_tries):
        Q = draw_about(seeds, lo, hi, batch, rng)
        P = fm.model.sensor_T_target(fm.x, np.repeat(Q, T, axis=0), None,
                                     np.tile(np.arange(T), len(Q))).reshape(len(Q), T, 4, 4)
        for q, Ps in zip(Q, P, strict=True):
            inview = [visible(Ps[k], boards[k], iv, size, opts.max_tilt_deg, opts.margin_px)
                      for k in range(T)]
            if not any(inview):
                rejected["no board in view"] += 1
                continue
            seen = [v and square_px(Ps[k], boards[k], iv) >= opts.min_square_px
                    for k, v in enumerate(inview)]
            if not any(seen):
                rejected["boards too small"] += 1
                continue
            keep_q.append(q)
            keep_s.append(seen)
            if len(keep_q) >= opts.candidates:
                break
        if len(keep_q) >= opts.candidates:
            break
    n = kin.n
    return (np.array(keep_q).reshape(-1, n), np.array(keep_s, bool).reshape(-1, T), rejected)


def plan_tree(urdf: Path, capture_yaml: Path, cal: Calibration, out_csv: Path,
              opts: PlanOptions, strategy: str, existing: Path, task=None,
              point=None) -> dict:
    """plan's summary for a tree (:func:`pincal.plan.poses.plan`'s keys; ``targets_seen``: how
    many poses show each target)."""
    from ..identify.accuracy import PointSpec, task_weight
    from ..inputs.csvfiles import read_joints_csv
    from ..inputs.task import read_task
    from .choose import greedy_d_optimal, order_by_travel, travel, write_joints_csv
    from .task import cumulative_mm, greedy_task, limits, pose_mm2_of

    if strategy == "workspace":
        raise InputError("--strategy workspace is one chain's (the tool's range): on a tree "
                         "give d-optimal, random or --task", culprit="--strategy")
    tree, boards = tree_rig(capture_yaml, cal)
    chain = cal.chain(urdf)
    kin = chain.kin
    fm = cal.fit_model(chain)
    intr = cal.intrinsics
    if intr is None:
        raise InputError(f"{cal.where}: no intrinsics", culprit=str(cal.where))
    Q0 = np.zeros((0, kin.n))
    if existing is not None and Path(existing).is_file():
        header, _, table = read_joints_csv(Path(existing), None)
        Q0 = table[:, kin.column_indices(list(header), f"{existing} header")]
    seeds = Q0 if len(Q0) else np.zeros((1, kin.n))
    rng = np.random.default_rng(opts.seed)
    cand, seen, rejected = candidates(fm, intr, boards, seeds, opts, rng)
    if len(cand) < opts.n and strategy != "task":
        why = ", ".join(f"{v} {k}" for k, v in rejected.items() if v)
        raise InputError(f"only {len(cand)} poses found where a board is seen well (of "
                         f"{opts.n} asked; turned down: {why or 'none'}); check the calibration "
                         "and capture.yaml, or ask fewer", culprit="-n")
    S = pose_factors(fm, cand, seen, boards)
    sigma2 = float(cal.sigma or 0.1) ** 2
    A0 = sigma2 * np.linalg.pinv(fm.covariance, rcond=1e-14, hermitian=True)
    summary = {"candidates": len(cand), "urdf": chain.urdf, "existing": len(Q0),
               "n_free": int(len(fm.free)), "strategy": strategy, "rejected": rejected,
               "safety": None, "safety_note": "collisions are not checked on a tree: check "
                                               "every pose by hand"}
    start = Q0[-1] if len(Q0) else seeds[0]
    if strategy == "task":
        ids, Q_task = read_task(task, kin)
        T = len(tree.targets)
        Qt, tgt = np.repeat(Q_task, T, axis=0), np.tile(np.arange(T), len(Q_task))
        spec = PointSpec.parse(point)
        W = task_weight(fm.model, fm.x, fm.free, Qt, spec, cal.kind, cal.board_centre, tgt)
        pose_mm2 = pose_mm2_of(cal)
        tp = greedy_task(A0, S, W, sigma2, opts.target_mm, opts.n, pose_mm2)
        chosen = list(tp.chosen)
    elif strategy == "random":
        chosen = [int(i) for i in rng.choice(len(cand), size=opts.n, replace=False)]
    else:
        chosen = greedy_d_optimal(np.zeros((0,) + S.shape[1:]), S, opts.n, A0=A0)
    Q = cand[chosen]
    order = order_by_travel(Q, start)
    Q, S_in, seen_in = Q[order], S[np.array(chosen, int)[order]], seen[chosen][order]
    names = [f"plan_{k:03d}.png" for k in range(len(Q))]
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    predicted = (cumulative_mm(A0, S_in, W, sigma2, pose_mm2) if strategy == "task"
                 else None)
    write_joints_csv(out_csv, names, kin.joint_names, Q, predicted, kin)
    summary.update(out=str(out_csv), n=len(Q), travel_rad=travel(Q, start),
                   travel_unordered_rad=travel(cand[chosen], start) if chosen else 0.0,
                   targets_seen={t.name: int(seen_in[:, k].sum())
                                 for k, t in enumerate(tree.targets)})
    if strategy == "task":
        summary["task"] = {"poses": len(ids), "point": spec.describe("tree", cal.kind),
                           "target_mm": opts.target_mm, "now_mm": tp.now_mm,
                           "predicted_mm": predicted, "floor_mm": tp.floor_mm,
                           "reached": tp.reached,
                           "why_not": limits(tp, opts.target_mm, opts.n, len(cand), W, A0, S,
                                             sigma2, [fm.names[i] for i in fm.free],
                                             pose_mm2)}
    else:  # the information gained: log det, per identifiable parameter
        A1 = A0 + np.einsum("mdf,mdg->fg", S_in, S_in)
        gain = (np.linalg.slogdet(A1)[1] - np.linalg.slogdet(A0)[1]) / max(len(fm.free), 1)
        summary["log_det_gain_per_parameter"] = float(gain)
    return summary
