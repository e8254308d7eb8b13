"""``plan --task --target-mm``: the next poses for the accuracy at the task poses, as many as
the target needs (an I-optimal design on the task's own Jacobian).

With A = sigma^2 C^-1 the calibration's information over its identifiable set (C its
covariance, sigma its residual std), W the task weight (:func:`pincal.identify.accuracy.
task_weight`: trace(W C) is the mean squared predicted error of the tool point at the task
poses) and a candidate pose's information factor S (d x F; S^T S its corners' J^T J at the
calibration), a pose lowers the mean squared task error sigma^2 trace(W A^-1) by (Woodbury)

    sigma^2 trace((I + S A^-1 S^T)^-1 S A^-1 W A^-1 S^T).

Greedy: the candidate that lowers it most is added, A grows by S^T S, until the task's
expected RMS error (the model's part, ``tool_mm``, and each pose's own, which no pose lowers)
is at or below the target or ``-n`` poses are chosen. When the target
is not met, :func:`limits` says what holds the error: every candidate added at once leaves the
floor this rig can reach (a direction no pose shows, or too few poses within the joint limits,
the work cell and the view), and past it the noise (sigma / sqrt(poses): how many poses like
these would reach it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaskPlan:
    chosen: list
    """Candidate indices, in the order chosen."""
    predicted_mm: list
    """The task's predicted RMS tool_mm after each chosen pose (and those before it)."""
    now_mm: float
    """Before any new pose."""
    floor_mm: float
    """With every candidate added: what poses like these can reach at best."""
    reached: bool


def _rms_mm(A: np.ndarray, W: np.ndarray, sigma2: float, pose_mm2: float = 0.0) -> float:
    """The task's expected RMS error [mm]: the model's part sigma^2 trace(W A^-1) and each
    pose's own (``pose_mm2`` [mm^2], :mod:`pincal.identify.pose_noise`), which no new pose
    lowers."""
    model = max(sigma2 * np.trace(W @ np.linalg.pinv(A, rcond=1e-14)), 0.0) * 1e6
    return float(np.sqrt(model + pose_mm2))


def _ridged(A0: np.ndarray) -> np.ndarray:
    """A0 with a ridge of 1e-9 of its smallest positive diagonal entry (against an exactly
    singular direction; relative to the smallest, not the mean: a parameter bounded only by its
    tolerance has a diagonal 1e9 times below the seen ones', and a ridge of the mean's size had
    moved the predicted error by half a percent)."""
    d = np.diag(A0)
    pos = d[d > 0]
    ridge = 1e-9 * (pos.min() if pos.size else 1e-300)
    return A0 + ridge * np.eye(A0.shape[0])


def greedy_task(A0: np.ndarray, S: np.ndarray, W: np.ndarray, sigma2: float, target_mm: float,
                n_max: int, pose_mm2: float = 0.0) -> TaskPlan:
    """The module docstring's greedy choice over candidates with factors S (M, d, F), to an
    expected RMS error (the model's and each pose's own, ``pose_mm2`` [mm^2]) at the target.

    Each candidate's gain trace((I + D_m)^-1 Q_m Q_m^T), D_m = S_m A^-1 S_m^T (d, d) and
    Q_m = S_m A^-1 L (d, r) with W = L L^T (its eigenvectors of non-zero eigenvalue), is kept
    up to date through the rounds: adding S_c, A^-1 loses v K^-1 v^T (v = A^-1 S_c^T,
    K = I + S_c v, Woodbury), so D_m loses G_m K^-1 G_m^T and Q_m loses G_m K^-1 v^T L with
    G_m = S_m v: M d^2 F a round instead of forming S_m A^-1 anew (M d F^2). The G1's
    ``plan --task -n 30`` (2,000 candidates, two boards, 129 identifiable parameters): 11.9 s
    before, 6.1 s, the same poses chosen."""
    A = _ridged(A0)
    now = _rms_mm(A, W, sigma2, pose_mm2)
    floor = _rms_mm(A + np.einsum("mdf,mdg->fg", S, S), W, sigma2, pose_mm2)
    chosen, after = [], []
    free = np.ones(len(S), bool)
    rms = now
    d = S.shape[1]
    M, F = len(S), S.shape[2]
    flat = S.reshape(M * d, F)  # products with one matrix as one GEMM, not M small ones
    if rms > target_mm and n_max > 0 and M:
        Ainv = np.linalg.inv(A)
        lam, V = np.linalg.eigh((W + W.T) / 2.0)
        keep = lam > 1e-12 * max(float(lam.max()), 1e-300)
        L = V[:, keep] * np.sqrt(lam[keep])
        P = (flat @ Ainv).reshape(M, d, F)
        D = P @ np.transpose(S, (0, 2, 1))  # (M, d, d)
        Q = (P.reshape(M * d, F) @ L).reshape(M, d, -1)  # (M, d, r)
        del P
    while rms > target_mm and len(chosen) < min(n_max, M):
        N = Q @ np.transpose(Q, (0, 2, 1))
        gain = np.trace(np.linalg.solve(np.eye(d) + D, N), axis1=1, axis2=2)
        gain[~free] = -np.inf
        c = int(np.argmax(gain))
        chosen.append(c)
        free[c] = False
        v = Ainv @ S[c].T  # (F, d)
        Kinv = np.linalg.inv(np.eye(d) + S[c] @ v)
        G = (flat @ v).reshape(M, d, d)
        GK = (G.reshape(M * d, d) @ Kinv).reshape(M, d, d)
        D -= GK @ np.transpose(G, (0, 2, 1))
        Q -= (GK.reshape(M * d, d) @ (v.T @ L)).reshape(M, d, -1)
        Ainv -= v @ Kinv @ v.T
        A = A + S[c].T @ S[c]
        rms = _rms_mm(A, W, sigma2, pose_mm2)
        after.append(rms)
    return TaskPlan(chosen, after, now, floor, rms <= target_mm)


def cumulative_mm(A0: np.ndarray, S: np.ndarray, W: np.ndarray, sigma2: float,
                  pose_mm2: float = 0.0) -> list:
    """The expected RMS after each pose of S (K, d, F) in the order given."""
    A = _ridged(A0)
    out = []
    for Si in S:
        A = A + Si.T @ Si
        out.append(_rms_mm(A, W, sigma2, pose_mm2))
    return out


def limits(plan: TaskPlan, target_mm: float, n_max: int, n_candidates: int, W: np.ndarray,
           A0: np.ndarray, S: np.ndarray, sigma2: float, names: list,
           pose_mm2: float = 0.0) -> str:
    """Why the target is not reached, in words (empty when it is)."""
    if plan.reached:
        return ""
    if np.sqrt(pose_mm2) >= target_mm:
        return (f"the target {target_mm:g} mm cannot be reached by more poses: each pose's own "
                f"error at the task point is {np.sqrt(pose_mm2):.4g} mm RMS (the robot's "
                "repeatability and what no model term holds, measured on the fit's rows), and "
                "new poses lower only the model's part")
    if plan.floor_mm > target_mm:
        A = A0 + np.einsum("mdf,mdg->fg", S, S)
        C = sigma2 * np.linalg.pinv(A, rcond=1e-14)
        share = np.diag(W @ C)
        top = [names[i] for i in np.argsort(-share)[:3] if share[i] > 0.1 * share.max()]
        gain = plan.now_mm / max(plan.floor_mm, 1e-300)
        if gain < 1.1:
            why = (f"no pose this rig can take shows what holds it (all {n_candidates} runnable "
                   f"candidates together would take it from {plan.now_mm:.4g} to only "
                   f"{plan.floor_mm:.4g} mm): {', '.join(top)}, as the task poses need them; "
                   "poses outside the work cell, the joint limits or the camera's view would")
        else:
            need = int(np.ceil(n_candidates * (plan.floor_mm / target_mm) ** 2))
            why = (f"the noise (sigma {np.sqrt(sigma2):.3g}): all {n_candidates} runnable "
                   f"candidates together reach {plan.floor_mm:.4g} mm, and poses like them "
                   f"lower it as 1/sqrt(poses): about {need} would reach {target_mm:g} mm; "
                   f"most of what is left is {', '.join(top)}")
        return f"the target {target_mm:g} mm cannot be reached from this rig: {why}"
    return (f"the target {target_mm:g} mm needs more than -n {n_max} poses: the {n_max} planned "
            f"reach {plan.predicted_mm[-1]:.4g} mm" if plan.predicted_mm else
            f"the target {target_mm:g} mm is not reached (-n {n_max})")


def pose_mm2_of(cal) -> float:
    """Each pose's own error of a calibration at its target point [mm^2] (0 for a report
    before it was recorded)."""
    pn = cal.pose_noise()
    return 0.0 if pn is None else float(max(np.trace(pn.point_cov), 0.0) * 1e6)
