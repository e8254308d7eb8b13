"""report.json's predicted accuracy: the tool position's std over the captured range
(``predicted_accuracy``, what the ``--max-std-mm`` gate reads), and a fit's accuracy at given
joint values (``accuracy.captured``, ``accuracy.task``: :func:`accuracy_at`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...model.geometry import without_rigid_motion
from ...model.ranges import outside, row_joints


def tool_position_std(T: np.ndarray, J_world: np.ndarray, cov_joints: np.ndarray) -> np.ndarray:
    """3D std [m] of the tool origin per configuration: sqrt(trace(Jp C Jp^T)) with C the
    covariance of the joint corrections and Jp = J_v - [p]x J_w the tool origin's velocity
    Jacobian (T (N, 4, 4) and J_world (N, 6, 6n) from forward_and_jacobian)."""
    Jp = tool_position_jacobian(T, J_world)
    return np.sqrt(np.maximum(np.einsum("nak,kl,nal->n", Jp, cov_joints, Jp), 0.0))


def tool_position_jacobian(T: np.ndarray, J_world: np.ndarray) -> np.ndarray:
    """Jp = J_v - [p]x J_w = J_v + J_w x p (N, 3, 6n): the tool origin's velocity per unit of
    each joint correction, p its position (T (N, 4, 4), J_world (N, 6, 6n))."""
    p = T[:, :3, 3]
    return J_world[:, :3] - np.cross(p[:, :, None], J_world[:, 3:], axis=1)


def aligned_position_std(P: np.ndarray, Jp: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Position std (N,) [m] of points P (N, 3) after the best rigid alignment of their frame:
    the displacements Jp dx (Jp (3N, k), rows x, y, z per point) less their rigid motion
    (:func:`pincal.model.geometry.without_rigid_motion`), for dx of covariance ``cov`` (k, k)."""
    Ja = without_rigid_motion(P, Jp)
    var = np.einsum("ij,jk,ik->i", Ja, cov, Ja).reshape(len(P), 3).sum(axis=1)
    return np.sqrt(np.maximum(var, 0.0))


def predicted_accuracy(model, fine, joint_values: np.ndarray, n: int = 200,
                       seed: int = 0) -> dict:
    """Predicted std of the tool frame's position [m] over random configurations within the range
    of the captured joint values: the covariance of the identified joint parameters pushed
    through the tool's position Jacobian.

    ``tool_position_std_m`` is the std in the root frame (the base placement taken as nominal):
    what a planner meets that places the URDF in its cell, and what the ``max_std_mm`` gate
    reads (a direction the data barely see, e.g. behind a joint held still, shows here).
    ``tool_position_relative_std_m`` is the relative accuracy: of the displacement field over
    those configurations, the part left after the best rigid alignment of the root frame (the
    base placement is merged into the camera's, which no image can tell apart; an accuracy
    check against a tracker aligns the frames first). Outside the captured range the data say
    nothing, and with parallel axes some combinations are weakly seen: the prediction there
    would be large and honest. With a tolerance prior both are of the data-identifiable
    parameters given the ones bounded by their tolerance alone."""
    pm = model.parameters
    kin, *_ = model.state(fine.x)
    rng = np.random.default_rng(seed)
    lo, hi = joint_values.min(axis=0), joint_values.max(axis=0)
    Q = rng.uniform(lo, hi, (n, kin.n))
    T, J = kin.forward_and_jacobian(Q)
    free = fine.free
    cov_f = fine.covariance
    if fine.prior_widths is not None:
        # the data's own: the parameters estimated within their tolerance alone are left out
        # (bounded_by_tolerance reports them), as when they were held (what the gate guards
        # against is data that do not pin down what they see)
        # given those (the identifiable block of the posterior's information: what the fit
        # would say of them were the others held, the rule before the prior)
        keep = np.isin(free, np.asarray(fine.identifiability.free, int))
        sd = np.sqrt(np.maximum(np.diag(cov_f), 1e-300))
        info = np.linalg.pinv(cov_f / np.outer(sd, sd), rcond=1e-12) / np.outer(sd, sd)
        sub = info[np.ix_(keep, keep)]
        sk = np.sqrt(np.maximum(np.diag(sub), 1e-300))
        cond = np.linalg.pinv(sub / np.outer(sk, sk), rcond=1e-12) / np.outer(sk, sk)
        free, cov_f = free[keep], cond
    fm = model.full_parameters
    G = np.eye(pm.size)[:, free] if pm is fm else pm.full_jacobian(fine.x)[:, free]
    cov = (G @ cov_f @ G.T)[fm.joint_slice, fm.joint_slice]
    root = tool_position_std(T, J, cov)
    p = T[:, :3, 3]
    aligned = aligned_position_std(p, tool_position_jacobian(T, J).reshape(3 * n, -1), cov)

    def stats(v):
        return {"mean": float(v.mean()), "max": float(v.max()), "median": float(np.median(v))}

    return {"tool_position_std_m": stats(root), "tool_position_relative_std_m": stats(aligned),
            "configurations": n, "seed": seed,
            "joint_range": {"lower": lo.tolist(), "upper": hi.tolist()},
            "note": "3D std of the tool frame origin in the root frame, from the covariance of "
                    "the identified joint parameters, over configurations within the range of "
                    "the captured joint values; tool_position_relative_std_m: the same after "
                    "the rigid alignment of the root frame (relative accuracy)"}


def accuracy_at(fo, Q: np.ndarray, point=None, target=None, detection=None):
    """The predicted accuracy (:func:`pincal.identify.accuracy.task_accuracy`) of a fit's
    outcome at joint values Q (N, n) of its chain, for ``point``
    (:class:`pincal.identify.accuracy.PointSpec`; default the tool frame's origin); ``target``
    (N,) a tree's target of each pose; ``detection`` (N,) [px^2] each pose's image's corners'
    mean predicted variance, where the image is at hand."""
    from ...identify.accuracy import PointSpec, task_accuracy

    fine, pm, obs = fo.fine, fo.model.parameters, fo.observations
    board = obs.board
    centre = (None if board is None else
              np.array([b.centre() for b in obs.boards]) if obs.tree is not None
              else board.centre())
    acc = task_accuracy(fo.model, fine.x, fine.free, fine.covariance, Q,
                        point or PointSpec("origin"), fo.observations.kind, centre,
                        fine.identifiability.directions, fine.identifiability.explanations,
                        list(pm.names), target, fine.pose_noise, fine.held_intrinsics,
                        None if board is None else
                        list(obs.boards) if obs.tree is not None else board, detection)
    seen = fo.data.observations.joint_values
    return replace(acc, outside=outside(fo.kin, Q, seen.min(axis=0), seen.max(axis=0),
                                        moves=row_joints(fo.kin, obs.tree, target)))
