"""Each session's own noise: variance components, and a session whose kinematics disagree.

Sessions of one fit (capture folders: :mod:`pincal.observe.sessions`) need not be equally
precise: a tracker placed close to a small grid of poses sees them to 0.07 mm, the same tracker
across a wide workspace to 2 mm. One noise level for both weighs the precise session as little
as the coarse one. With r_k the residuals of session k's units at the fit, J_k their Jacobian
over the free parameters and N_k = J_k^T W_k J_k its share of the normal matrix
N = sum_k N_k, the variance component of session k (Förstner's estimate) is

    s_k^2 = |r_k|^2 / (m_k - tr(N^-1 N_k))

(m_k its residual components, the trace its share of the parameters: its redundancy). The fit
is then solved again with session k's residuals in units of s_k (times a common reference s_0,
the first fit's sigma, so the pixel and noise floors keep their meaning), which re-runs the
robust stages and the rejections on the normalised residuals, until the s_k settle
(:data:`TOL`, at most :data:`MAX_ROUNDS` rounds).

A session whose kinematics disagree with the others' (a joint changed between them, or a
session of another robot state) leaves residuals that its own fit would remove: at the fit,
the Gauss-Newton decrease d_k = |P_k r_k|^2 (P_k the projector on J_k's columns: session k
alone, linearised) is compared with its own noise by

    F_k = (d_k / p_k) / ((|r_k|^2 - d_k) / (m_k - p_k)),   p_k = rank(J_k),

against F(p_k, m_k - p_k) at :data:`DISAGREE_P`; a session is named when the test rejects and
its own fit would cut its residual by at least :data:`DISAGREE_CUT`.

Which joints differ: per joint j of the chain, the same test with session k's own values of
that joint's parameters alone (its columns J_kj among the free ones, beside the columns that
are not the chain's: the placements, the tool points, the intrinsics, the terms),

    F_kj = ((|P_Bj r_k|^2 - |P_B r_k|^2) / p_j) / ((|r_k|^2 - |P_Bj r_k|^2) / (m_k - p_Bj)),

(B the columns that are not the chain's, Bj those and j's), p_j the rank j's columns add to
B's, against F(p_j, m_k - p_Bj) at :data:`DISAGREE_P`: the joints whose freeing per session
the data ask for, strongest first (:attr:`SessionNoise.differing`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOL = 0.02
"""The rounds stop when no session's noise changes by more than this share."""
MAX_ROUNDS = 6
DISAGREE_P = 1e-3
"""The F test's level for a session whose kinematics disagree."""
DISAGREE_CUT = 0.2
"""... and the least share of its sum of squares its own fit would remove."""
SELECT_P = 1e-2
"""The per-joint test's level for ``--per-session auto``'s forward selection (the joints it
may free per session, :attr:`SessionNoise.selectable`), looser than :data:`DISAGREE_P`, which
names a joint in the report: a joint freed per session that did not differ costs only the
precision its sessions give it alone, one kept shared that did differ pulls every session's
kinematics (what this was measured to do on two real tracker sessions: docs/method.md)."""

@dataclass(frozen=True)
class SessionNoise:
    """Per session (K,): its noise and what the fit says of it, in the residuals' units (px,
    or the stated noise's)."""

    sigma: np.ndarray
    """Its own noise s_k (in the units of the model without scaling)."""
    redundancy: np.ndarray
    """m_k - tr(N^-1 N_k): its residual components less its share of the parameters."""
    units: np.ndarray
    """Its residual units (corners, points, poses) among the inliers."""
    rounds: int
    """Fits solved (the first one included)."""
    scale: np.ndarray
    """The factor on each session's residuals in the last fit (:attr:`ChainModel.session_scale`):
    s_0 / s_k, s_0 the first fit's sigma."""
    alone_sigma: np.ndarray
    """Its noise were it fitted alone (linearised at the fit: sqrt((|r_k|^2 - d_k) /
    (m_k - p_k)))."""
    f_stat: np.ndarray
    """F_k of the module docstring."""
    p_value: np.ndarray
    disagrees: np.ndarray
    """bool: its kinematics disagree with the others' beyond its noise."""
    differing: tuple = ()
    """Per session, [(joint, F_kj, p-value, share of |r_k|^2 it would remove)] of the joints
    whose own values for that session the test asks for (module docstring), largest F first."""
    selectable: tuple = ()
    """The same at :data:`SELECT_P`: what ``--per-session auto`` may free."""


def _session_normals(model, obs, x, free, keep, weights):
    """Per session: (N_k (F, F), |r_k|^2, m_k components, units, J_k factor) at x on the
    units kept, in the model's current units."""
    ses = np.asarray(obs.session, int)[np.asarray(obs.image_index)]
    out = []
    for k in range(int(np.asarray(obs.session).max()) + 1):
        mask = keep & (ses == k)
        if not mask.any():
            out.append((np.zeros((len(free), len(free))), 0.0, 0, 0, np.zeros((0, len(free)))))
            continue
        sub = obs.subset(mask)
        w = None if weights is None else np.asarray(weights, float)[mask]
        r, J = model.residual_jacobian(x, sub)
        Jf = J[:, free]
        if w is not None:
            sw = np.repeat(np.sqrt(w), sub.group)
            r, Jf = r * sw, Jf * sw[:, None]
        out.append((Jf.T @ Jf, float(r @ r), len(r), int(mask.sum()), (r, Jf)))
    return out


def session_noise(model, obs, x, free, keep, weights=None) -> tuple:
    """(s_k (K,), redundancy (K,), units (K,), per-session (r_k, J_k)) at the fit x (module
    docstring), in the model's current units."""
    parts = _session_normals(model, obs, x, free, keep, weights)
    N = sum(p[0] for p in parts)
    cn = np.sqrt(np.maximum(np.diag(N), 0.0))
    cn[cn == 0] = 1.0
    Ninv = np.linalg.pinv(N / np.outer(cn, cn), rcond=1e-12) / np.outer(cn, cn)
    sig, red, units = [], [], []
    for Nk, rr, m, u, _ in parts:
        red_k = max(m - float(np.trace(Ninv @ Nk)), 1.0)
        sig.append(np.sqrt(rr / red_k) if m else np.nan)
        red.append(red_k)
        units.append(u)
    return np.array(sig), np.array(red), np.array(units), [p[4] for p in parts]


def disagreement(parts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per session (alone sigma, F_k, p-value, disagrees) from its (r_k, J_k) at the fit."""
    from scipy.stats import f as f_dist

    alone, F, P, bad = [], [], [], []
    for r, J in parts:
        m = len(r)
        if m == 0:
            alone.append(np.nan), F.append(np.nan), P.append(1.0), bad.append(False)
            continue
        p, d = _rank_and_fit(J, r)
        rr = float(r @ r)
        dof = m - p
        rest = max(rr - d, 1e-300)
        if p == 0 or dof <= 0:
            alone.append(np.nan), F.append(np.nan), P.append(1.0), bad.append(False)
            continue
        stat = (d / p) / (rest / dof)
        pv = float(f_dist.sf(stat, p, dof))
        alone.append(np.sqrt(rest / dof))
        F.append(stat)
        P.append(pv)
        bad.append(pv < DISAGREE_P and d >= DISAGREE_CUT * rr)
    return np.array(alone), np.array(F), np.array(P), np.array(bad)


def _rank_and_fit(A: np.ndarray, r: np.ndarray) -> tuple[int, float]:
    """(rank of A's columns, |P_A r|^2), columns scaled to unit norm first."""
    if A.shape[1] == 0:
        return 0, 0.0
    cn = np.linalg.norm(A, axis=0)
    A = A[:, cn > 0] / cn[cn > 0]
    if A.shape[1] == 0:
        return 0, 0.0
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    p = int((s > 1e-8 * s.max()).sum())
    return p, float(np.sum((U[:, :p].T @ r) ** 2))


def differing_joints(parts, joint_of: list, level: float = DISAGREE_P) -> list:
    """Per session, [(joint, F_kj, p-value, share)] (module docstring) from its (r_k, J_k) at
    the fit, the tests that reject at ``level``; ``joint_of``: per free column, the chain
    joint whose parameter it is, or None."""
    from scipy.stats import f as f_dist

    joint_of = list(joint_of)
    base = [c for c, j in enumerate(joint_of) if j is None]
    joints = list(dict.fromkeys(j for j in joint_of if j is not None))
    out = []
    for r, J in parts:
        found = []
        m = len(r)
        rr = float(r @ r)
        if m and rr > 0:
            pb, db = _rank_and_fit(J[:, base], r)
            for j in joints:
                cols = base + [c for c, jj in enumerate(joint_of) if jj == j]
                pa, da = _rank_and_fit(J[:, cols], r)
                pj, dof = pa - pb, m - pa
                if pj <= 0 or dof <= 0:
                    continue
                stat = ((da - db) / pj) / (max(rr - da, 1e-300) / dof)
                pv = float(f_dist.sf(stat, pj, dof))
                if pv < level:
                    found.append((j, float(stat), pv, float((da - db) / rr)))
        out.append(sorted(found, key=lambda t: -t[1]))
    return out


def fit_by_session(fit, model, obs) -> tuple:
    """(FineResult, SessionNoise or None): ``fit(x0)`` (a fine stage from x0, None: its own
    start) solved with each session weighed by its own noise (module docstring); None for
    one session. The model's ``session_scale`` is left unset."""
    fine = fit(None)
    if obs.session is None or len(np.unique(np.asarray(obs.session))) < 2:
        return fine, None
    K = int(np.asarray(obs.session).max()) + 1
    scale = np.ones(K)
    ref = max(float(fine.sigma_px), 1e-12)
    rounds = 1
    try:
        while True:
            s, red, units, parts = session_noise(model, obs, fine.x, fine.free, fine.inliers)
            raw = s / scale  # each session's noise, unscaled
            raw = np.where(np.isfinite(raw) & (raw > 0), raw, np.nanmedian(raw))
            new = ref / raw
            done = np.max(np.abs(new / scale - 1.0)) < TOL
            if done or rounds >= MAX_ROUNDS:
                break
            scale = new
            model.session_scale = scale
            fine = fit(fine.x)
            rounds += 1
        alone, F, P, bad = disagreement(parts)
        pm = model.parameters
        joint_of = [b.name if b.kind == "joint" else None
                    for b, _ in (pm.describe(int(i)) for i in fine.free)]
        selectable = tuple(differing_joints(parts, joint_of, SELECT_P))
        differ = tuple([d for d in per if d[2] < DISAGREE_P] for per in selectable)
    finally:
        model.session_scale = None
    return fine, SessionNoise(raw, red, units, rounds, scale, alone / scale, F, P, bad,
                              differ, selectable)
