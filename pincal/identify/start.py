"""The start from any poses: the nominal kinematics and a closed-form hand-eye solution.

Without single-joint sweeps (rough identification) and without capture.yaml's
``initial_guess``, the fine stage starts from the URDF's own kinematics and placements found
from the measured poses themselves:

1. **Consensus.** Each used row gives a measured A_i = sensor_T_target (solvePnP's
   camera_T_board, or a pose sensor's reading) and the nominal B_i (base_T_tool(q_i), inverted
   eye-in-hand), with A_i = X B_i Z for the two placements X, Z
   (:mod:`pincal.vision.handeye`). A few rows can be wrong (a flipped board, a bad joint
   reading): least median of squares finds the rows that agree. :data:`TRIALS` seeded samples of
   :data:`SAMPLE` rows are solved (Park's method), each candidate scored by the median over all
   rows of e_i, the RMS distance [m] between the measured and the predicted positions of the
   target's points (the origin and 0.1 m along its three axes); the best candidate's rows
   within ``max(3 sigma, 1 mm)`` (sigma = 1.4826 x the median, Rousseeuw's scale) are the
   consensus.
2. **Every closed form on the consensus**: OpenCV's five AX = XB solutions (Tsai, Park, Horaud,
   Andreff, Daniilidis) and two AX = ZB ones (Shah, Li). Beyond :data:`CLOSED_FORM_ROWS`
   consensus rows, on that many of them spread over the poses (farthest-point order in the
   tool's pose, :func:`spread_rows`): the pairwise methods take time and memory with the
   square of the rows (7 methods on 400 rows 7.8 s, on 2,773 four minutes and 9 GB), and the
   next step fits the placements on every consensus row anyway.
3. **The placements fitted on pixels from each**: the nominal chain held, X and Z refined by
   least squares on the corner residuals (or the poses' residuals), on the consensus rows
   (``classic_units_per_image`` corners of each). The candidate with the least residual is the
   start; the final word on every row stays with the robust fine fit.

Tracked points (points.csv: markers on the tool in the tracker's frame, p_ij = S F_i m_j) have
no pose per row: the tracker's placement S and the markers' offsets m_j on the tool come from an
alternating rigid fit: S by Kabsch between the nominal F_i m_j and the measured p_ij, then each
m_j by linear least squares given S (starting at m_j = 0, the flange), a few tens of rounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..model.chain import KinematicModel
from ..model.geometry import invert, inverts, rigid_fit
from ..model.parameters import ParameterMap
from ..model.predict import chain_model
from ..vision.handeye import METHODS, solve
from .fine import fit_placements

SAMPLE = 4
"""Rows per consensus sample (AX = XB needs three poses turning about two different axes)."""
TRIALS = 60
"""Consensus samples drawn (seeded): with a share e of wrong rows, all of them miss a clean
sample with probability (1 - (1 - e)^4)^60: 6e-6 at e = 0.35, 1e-18 at e = 0.1."""
AXIS_POINTS = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], float)
"""[m] The target's points whose positions score a candidate (its origin and three axes)."""
MIN_INLIER_M = 1e-3
"""[m] The consensus keeps every row within this, whatever the spread of the best sample."""
CLOSED_FORM_ROWS = 60
"""Consensus rows the closed forms are solved on, at most (7 methods on 60 rows: 0.3 s)."""
SPREAD_M = 0.5
"""[m] The tool's travel weighed like one unit of its rotation matrix in :func:`spread_rows`."""


def spread_rows(B: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` of the poses B (N, 4, 4), spread over them: the first pose, then each
    time the pose farthest from all chosen so far (greedy farthest-point order), the distance
    the Euclidean one between [R_i (9 entries), t_i / :data:`SPREAD_M`]. Deterministic; all
    rows, in order, when N <= k."""
    n = len(B)
    if n <= k:
        return np.arange(n)
    f = np.concatenate([B[:, :3, :3].reshape(n, 9), B[:, :3, 3] / SPREAD_M], axis=1)
    chosen = [0]
    d = np.linalg.norm(f - f[0], axis=1)
    for _ in range(k - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(f - f[j], axis=1))
    return np.sort(np.array(chosen))


@dataclass
class HandEyeStart:
    """The start chosen: placements, the method, the consensus and every candidate's score."""

    sensor: np.ndarray
    """The sensor block (4, 4) [m]: camera_T_base, or camera_T_tool eye-in-hand."""
    target: np.ndarray
    """The target block (4, 4) [m]: tool_T_board, or base_T_board eye-in-hand."""
    method: str
    """The closed form whose placements fit best ('tsai', ..., 'li'; 'rigid' for points)."""
    rms: float
    """RMS residual of the placements fit from it over the consensus rows, in ``unit``."""
    unit: str
    """'px' (corners), 'noise' (poses: in units of their noise) or 'm' (points' rigid fit)."""
    consensus: np.ndarray
    """(N,) bool over the rows given: the rows the start was found from."""
    candidates: list = field(default_factory=list)
    """[(method, RMS residual of its placements fit or None when OpenCV gave nothing)]."""
    tool_points: np.ndarray | None = None
    """Points only: the markers' offsets (M, 3) [m] in the tool frame."""


def pose_errors(X: np.ndarray, Z: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """e_i (N,) [m]: RMS distance between the target's :data:`AXIS_POINTS` placed by the
    measured A_i and by X B_i Z."""
    P = X @ B @ Z
    h = np.c_[AXIS_POINTS, np.ones(len(AXIS_POINTS))].T
    d = (A @ h)[:, :3] - (P @ h)[:, :3]
    return np.sqrt((d ** 2).sum(axis=1).mean(axis=1))


def consensus(A: np.ndarray, B: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N,) bool: the rows that agree with the least-median-of-squares candidate (module
    docstring, step 1). Fewer than ``2 SAMPLE`` rows: all of them."""
    n = len(A)
    if n < 2 * SAMPLE:
        return np.ones(n, bool)
    rng = np.random.default_rng(seed)
    best, best_e = np.inf, None
    for _ in range(TRIALS):
        idx = rng.choice(n, SAMPLE, replace=False)
        sol = solve(A[idx], B[idx], "park")
        if sol is None:
            continue
        e = pose_errors(*sol, A, B)
        med = float(np.median(e))
        if med < best:
            best, best_e = med, e
    if best_e is None:
        return np.ones(n, bool)
    sigma = 1.4826 * (1 + 5 / (n - SAMPLE)) * best
    keep = best_e <= max(3 * sigma, MIN_INLIER_M)
    return keep if keep.sum() >= SAMPLE else np.ones(n, bool)


MIN_TURN_DEG = 1.0
"""[deg] Hand-eye needs the tool's relative rotations to span two axes by at least this."""


def rotation_problem(kin: KinematicModel, joint_values: np.ndarray, mount: str) -> str | None:
    """What the tool's rotations lack for a hand-eye solution, or None: the rotation vectors
    w_i = log(R_0^T R_i) of the tool's orientations relative to the first row, stacked (N, 3);
    their second singular value / sqrt(N) under :data:`MIN_TURN_DEG` means they turn about one
    axis (or none), and AX = XB then leaves the placement's offset along that axis free."""
    from scipy.spatial.transform import Rotation

    R = kin.forward(joint_values)[:, :3, :3]
    if len(R) < 3:
        return f"{len(R)} poses: hand-eye needs at least 3"
    w = Rotation.from_matrix(np.einsum("ji,njk->nik", R[0], R)).as_rotvec()
    sv = np.linalg.svd(w, compute_uv=False) / np.sqrt(len(w))
    turn = np.degrees(sv)
    if turn[0] < MIN_TURN_DEG:
        return (f"the tool's orientation hardly changes over these poses ({turn[0]:.2f} deg): "
                "hand-eye needs rotations about two different axes")
    if turn[1] < MIN_TURN_DEG:
        axis = np.linalg.svd(w)[2][0]
        return ("the tool turns about one axis only (tool frame "
                f"[{axis[0]:.2f}, {axis[1]:.2f}, {axis[2]:.2f}]; about any other axis "
                f"{turn[1]:.2f} deg): hand-eye needs rotations about two different axes; add "
                "poses that tilt the tool about an axis across that one")
    return None


def closed_forms(A: np.ndarray, B: np.ndarray) -> list:
    """[(method, (X, Z) or None)] of every closed form on the rows given (on
    :data:`CLOSED_FORM_ROWS` of them spread over the poses, when more)."""
    pick = spread_rows(B, CLOSED_FORM_ROWS)
    return [(m, solve(A[pick], B[pick], m)) for m in METHODS]


def hand_eye_start(kin: KinematicModel, mount: str, observations, rows: np.ndarray,
                   measured: list, intrinsics, opts) -> HandEyeStart:
    """The start of a fit from any poses (module docstring). ``observations``: the chain
    model's observations of the fit's rows (corners or poses); ``rows``: their row indices
    into ``measured``, the measured sensor_T_target per row; ``intrinsics`` for corners."""
    Q = observations.joint_values
    F = kin.forward(Q)
    B = inverts(F) if mount == "eye-in-hand" else F
    A = np.array([measured[i] for i in rows], float)
    agree = consensus(A, B)
    pm = ParameterMap(kin.joint_names, mount=mount)
    exclude = list(np.flatnonzero(~agree))
    results = []
    for method, sol in closed_forms(A[agree], B[agree]):
        if sol is None:
            results.append((method, None, None))
            continue
        model = chain_model(kin, pm, sol[0], sol[1], intrinsics).hold_chain()
        fit = fit_placements(model, observations, pm.zeros(), pm.frame_indices(), opts,
                             exclude_images=exclude, per_image=opts.classic_units_per_image)
        n_units = _units(observations, exclude, opts.classic_units_per_image)
        rms = float(np.sqrt(2 * fit.cost / max(n_units, 1)))
        _, S, G, _ = model.state(fit.x)
        results.append((method, rms, (S, G)))
    found = [r for r in results if r[1] is not None and np.isfinite(r[1])]
    if not found:
        raise ValueError("no closed-form hand-eye solution on these poses")
    method, rms, (S, G) = min(found, key=lambda r: r[1])
    unit = "px" if intrinsics is not None else "noise"
    return HandEyeStart(S, G, method, rms, unit, agree, [(m, r) for m, r, _ in results])


def _units(obs, exclude: list, per_image: int) -> int:
    """How many residual units the placements fit saw (for its RMS)."""
    from .fine import spread_units

    keep = ~np.isin(obs.image_index, exclude)
    if per_image and per_image > 0:
        keep &= spread_units(obs, per_image)
    return int(keep.sum())


def rigid_start(kin: KinematicModel, joint_values: np.ndarray, pose_index: np.ndarray,
                marker_index: np.ndarray, points: np.ndarray, n_markers: int,
                rounds: int = 50) -> HandEyeStart:
    """Tracked points: (tracker_T_base, marker offsets on the tool) by the alternating rigid
    fit of the module docstring. ``points`` (K, 3) [m] in the tracker frame, each of row
    ``pose_index`` and marker ``marker_index``."""
    return _rigid(kin.forward(joint_values)[pose_index], marker_index, points,
                  np.zeros((n_markers, 3)), len(joint_values), rounds)


def tree_rigid_start(kin: KinematicModel, tree, observations, markers, rounds: int = 50
                     ) -> HandEyeStart:
    """A tracker's tree: (tracker_T_root, every marker in its target's frame) by the same
    alternating rigid fit, each point carried by its row's target's frame (nominal chain),
    from the markers' starts in capture.yaml. ``target`` of the result is each target's
    identity block (T, 4, 4): the markers stand in for it. ``markers`` names the table's
    markers in order."""
    o = observations
    tgt = np.asarray(o.target, int)
    F = np.empty((len(o.joint_values), 4, 4))
    for k, t in enumerate(tree.targets):
        sel = np.flatnonzero(tgt == k)
        if sel.size:
            F[sel] = kin.forward(o.joint_values[sel], t.frame)
    starts = dict(p for t in tree.targets for p in t.points)
    he = _rigid(F[o.image_index], o.marker, o.points,
                np.array([starts[m] for m in markers]), len(o.joint_values), rounds)
    return replace(he, target=np.broadcast_to(np.eye(4), (len(tree.targets), 4, 4)).copy())


def _rigid(F: np.ndarray, marker_index: np.ndarray, points: np.ndarray, m: np.ndarray,
           n_rows: int, rounds: int) -> HandEyeStart:
    """The alternation on points p_k = S . F_k . m_(marker k) from markers ``m`` (K, 3)."""
    R_F, t_F = F[:, :3, :3], F[:, :3, 3]
    m = np.array(m, float)
    n_markers = len(m)
    S = np.eye(4)
    for _ in range(rounds):
        a = np.einsum("kij,kj->ki", R_F, m[marker_index]) + t_F  # nominal, base frame
        S_new = rigid_fit(a, points)
        local = (invert(S_new)[:3, :3] @ points.T).T + invert(S_new)[:3, 3] - t_F
        for j in range(n_markers):
            sel = marker_index == j
            if sel.any():
                m[j] = np.linalg.lstsq(R_F[sel].reshape(-1, 3), local[sel].reshape(-1),
                                       rcond=None)[0]
        done = np.abs(S_new - S).max() < 1e-12
        S = S_new
        if done:
            break
    a = np.einsum("kij,kj->ki", R_F, m[marker_index]) + t_F
    pred = (S[:3, :3] @ a.T).T + S[:3, 3]
    rms = float(np.sqrt(((pred - points) ** 2).sum(axis=1).mean()))
    return HandEyeStart(S, np.eye(4), "rigid", rms, "m", np.ones(n_rows, bool),
                        [("rigid", rms)], tool_points=m)


def tree_start(kin: KinematicModel, tree, observations, rows: np.ndarray, measured: list,
               intrinsics, opts) -> HandEyeStart:
    """The start of a tree's fit (:class:`pincal.model.placement.Tree`): per target, its rows'
    measured A_i and nominal B_i = root_T_s(q_i)^-1 root_T_t(q_i) (s the sensor's frame, the
    root for a fixed sensor; t the target's) in A_i = X B_i Z_t, the consensus and Park's
    closed form; the sensor X from the target with the most agreeing rows, each Z_t then the
    chordal mean of (X B_i)^-1 A_i over its rows; X and every Z_t refined together on the
    corners with the nominal chain held. ``sensor`` is X, ``target`` the Z_t (T, 4, 4)."""
    from ..model.geometry import chordal_mean

    Q = observations.joint_values
    tgt = np.asarray(observations.target, int)
    A_all = np.array([measured[i] for i in rows], float)
    Fs = (kin.forward(Q, tree.sensor_frame) if tree.carried
          else np.broadcast_to(np.eye(4), (len(Q), 4, 4)))
    B_all = np.empty((len(Q), 4, 4))
    for k, t in enumerate(tree.targets):
        sel = np.flatnonzero(tgt == k)
        if sel.size:
            B_all[sel] = inverts(np.asarray(Fs[sel], float)) @ kin.forward(Q[sel], t.frame)
    agree = np.zeros(len(Q), bool)
    best = None
    for k in range(len(tree.targets)):
        sel = np.flatnonzero(tgt == k)
        if sel.size < 3:
            continue
        ok = consensus(A_all[sel], B_all[sel], seed=k)
        agree[sel[ok]] = True
        sols = [s for _, s in closed_forms(A_all[sel[ok]], B_all[sel[ok]]) if s is not None]
        if not sols:
            continue
        score = [float(np.median(pose_errors(*s, A_all[sel[ok]], B_all[sel[ok]])))
                 for s in sols]
        X = sols[int(np.argmin(score))][0]
        if best is None or ok.sum() > best[1]:
            best = (X, int(ok.sum()))
    if best is None:
        raise ValueError("no target is seen in three rows that turn its frame about two axes")
    X = best[0]
    Z = []
    for k, t in enumerate(tree.targets):
        if not np.any(tgt == k):
            # a target this capture never sees (a session of the other arm): no row holds its
            # placement here, which the fit then leaves where it starts, unseen
            Z.append(np.eye(4))
            continue
        sel = np.flatnonzero((tgt == k) & agree)
        if not sel.size:
            raise ValueError(f"target '{t.name}' is seen in no row that agrees with the others")
        Z.append(chordal_mean(inverts(X @ B_all[sel]) @ A_all[sel]))
    Z = np.array(Z)
    pm = ParameterMap(kin.joint_names, tree=tree)
    model = chain_model(kin, pm, X, Z, intrinsics).hold_chain()
    exclude = list(np.flatnonzero(~agree))
    fit = fit_placements(model, observations, pm.zeros(), pm.frame_indices(), opts,
                         exclude_images=exclude, per_image=opts.classic_units_per_image)
    n_units = _units(observations, exclude, opts.classic_units_per_image)
    rms = float(np.sqrt(2 * fit.cost / max(n_units, 1)))
    S, G = model.placements(fit.x)
    return HandEyeStart(S[0], G, "park", rms, "px" if intrinsics is not None else "noise",
                        agree, [("park", rms)])
