"""Which parameters the data can identify: a rank reveal of the scaled Jacobian.

Columns of the pixel Jacobian J (at the data, at the rough model) are scaled to unit norm; its
SVD gives the rank and the null space (the combinations of parameters that move no corner).
As many parameters as there are such combinations are fixed at their current value, chosen in a
preferred order so that the merges read the way a user expects: camera_T_base and tool_T_board
are kept first, then the joints from the root out, so that "joint 1 merges into camera_T_base"
and the last joint's slide along its axis merges into the board's offset. For each fixed
parameter the combination is solved for and its largest terms are named. (A plain Gram-Schmidt
in that order loses the exact dependencies down a long chain to rounding: the residuals of
joint 5 of offset7 reach 1e-6; the SVD has a gap of 12 orders of magnitude.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular

from ..model.parameters import ParameterMap

TOL = 1e-9
"""Singular values of the unit-column Jacobian below TOL x the largest count as zero."""


@dataclass(frozen=True)
class Identifiability:
    free: np.ndarray
    """Indices of the identifiable parameters (kept), in vector order."""
    fixed: np.ndarray
    """Indices of the fixed parameters."""
    explanations: dict
    """{fixed parameter name: sentence}."""
    singular_values: np.ndarray
    """Of the scaled Jacobian, all columns, largest first."""
    condition_free: float
    """Condition number of the scaled Jacobian restricted to the kept columns."""
    noise: float | None = None
    """The residual noise the weak directions were judged at (None: by rank alone)."""
    merges: dict = field(default_factory=dict)
    """{fixed parameter name: [kept parameter names it merges into, largest first]}."""
    weak: tuple = ()
    """Names of the fixed parameters seen too weakly at ``noise`` (not merges)."""
    directions: dict = field(default_factory=dict)
    """{fixed parameter name: {kept parameter name: c}}: the direction e_fixed + sum c e_kept
    moves no observation (a merge) or least (a weak one): what the data cannot see of it."""
    weak_std: dict = field(default_factory=dict)
    """{weak parameter name: {"std", "worth", "unit"}}: its predicted std freed beside the kept
    ones, and the std below which it would be worth estimating, in ``unit`` (mm, mrad, the
    intrinsics' own, or mrad of the joint angle a term moves)."""


TERM_BLOCKS = ("compliance", "lateral", "harmonic")
"""The non-geometric terms' blocks: their precision is the joint angle they move."""


def describe(pm: ParameterMap, i: int, axes: dict | None = None) -> str:
    """A parameter in words: 'slide of joint2 along its axis', 'camera_T_base z', ..."""
    block, label = pm.describe(i)
    if block.kind == "session_joint":  # the joint's own words, in that session
        joint, session = pm.session_joint_of(block.name)
        return (describe(pm, pm.index(f"{joint}.{label}"), axes)
                + f" in session {session} (its change from the last session's)")
    if block.kind == "dh":
        return f"D-H {label} of {block.name}'s row"
    if block.kind != "joint":
        if block.kind == "intrinsics":
            return f"intrinsic {label}"
        if block.kind == "tool_points":
            marker, c = label.rsplit("_", 1)
            return f"marker '{marker}' {c}"
        if block.kind == "compliance":
            joint, _, weight = label.partition("@")
            return (f"compliance of {joint}" + (f" under a weight at {weight}" if weight
                                                else " under gravity"))
        if block.kind == "harmonic":
            joint, h = label.rsplit(".", 1)
            return f"{h[:3]} {h[3]}q harmonic of {joint}'s angle"
        if block.kind == "lateral":
            head, _, weight = label.partition("@")
            joint, d = head.rsplit(".", 1)
            return (f"lateral compliance of {joint} about its b{d[-1]}" + (
                f" under a weight at {weight}" if weight else " under gravity"))
        comp = {"tx": "x", "ty": "y", "tz": "z", "rx": "rotation about x",
                "ry": "rotation about y", "rz": "rotation about z"}[label]
        return f"{block.name} {comp}"
    axis = None if axes is None else axes.get(block.name)
    k = "xyz".index(label[1])
    if axis is not None and abs(abs(axis[k]) - 1.0) < 1e-9:
        return (f"slide of {block.name} along its axis (its D-H d)" if label[0] == "t"
                else f"turn of {block.name} about its axis (its zero offset, D-H theta)")
    return (f"shift of {block.name} along its frame's {label[1]}" if label[0] == "t"
            else f"tilt of {block.name} about its frame's {label[1]}")


def preferred_order(pm: ParameterMap) -> list[int]:
    order = []
    extra = ("tool_points",) if getattr(pm, "has_tool_points", False) else ()
    frames = tuple(getattr(pm, "sensors", (pm.sensor,))) + tuple(getattr(pm, "targets",
                                                                        (pm.target,)))
    for name in frames + extra:
        order += list(range(pm.block(name).start, pm.block(name).start + pm.block(name).size))
    for nm in pm.joint_names:
        b = pm.block(nm)
        order += list(range(b.start, b.start + b.size))
    if pm.has_intrinsics:
        b = pm.block("intrinsics")
        order += list(range(b.start, b.start + b.size))
    if getattr(pm, "terms", None) is not None:  # a term the geometry also explains goes first
        order += list(range(pm.term_slice.start, pm.term_slice.stop))
    for *_, name in getattr(pm, "session_blocks", ()):  # a session's own change goes first
        order += list(range(pm.block(name).start, pm.block(name).start + pm.block(name).size))
    return order


ANGLES = ("rx", "ry", "rz", "theta", "alpha", "beta")


def useful_precision(pm: ParameterMap, max_std_mm: float, max_std_mrad: float) -> np.ndarray:
    """Per parameter, the largest std [its own unit] at which it is still worth estimating:
    ``max_std_mm`` for lengths, ``max_std_mrad`` for angles, 1 px for focal lengths and the
    principal point, 1e-3 for distortion coefficients."""
    thr = np.empty(pm.size)
    for i in range(pm.size):
        block, label = pm.describe(i)
        if block.kind == "intrinsics":
            thr[i] = 1.0 if label in ("fx", "fy", "cx", "cy") else 1e-3
        elif block.kind in TERM_BLOCKS:  # the joint angle it moves, at most
            thr[i] = max_std_mrad * 1e-3 / pm.terms.scales[i - pm.term_slice.start]
        elif label in ANGLES:
            thr[i] = max_std_mrad * 1e-3
        else:
            thr[i] = max_std_mm * 1e-3
    return thr


def _svd(M: np.ndarray):
    """The thin SVD (U, s, Vt) of M: LAPACK's divide and conquer (gesdd), or where that does
    not converge (it may not on a finite, badly scaled matrix: a tree with its torso's 50
    weakly seen directions did it) the slower QR iteration (gesvd), which does."""
    try:
        return np.linalg.svd(M, full_matrices=False)
    except np.linalg.LinAlgError:
        from scipy.linalg import svd

        return svd(M, full_matrices=False, lapack_driver="gesvd")


def analyse(J: np.ndarray, pm: ParameterMap, candidates: np.ndarray | None = None,
            tol: float = TOL, axes: dict | None = None, data: str = "the images",
            thresholds: tuple = (0.3, 0.1, 1e-2, 1e-3, 1e-5), noise: float | None = None,
            precision: np.ndarray | None = None, unit: str = "px",
            extra=()) -> Identifiability:
    """Identifiable set of the parameters ``candidates`` (default: all) from the Jacobian J;
    ``extra``: parameters outside the candidates (held: a joint that barely moves) whose
    unseen directions are wanted too (:attr:`Identifiability.directions`).

    The rank r comes from the SVD of the unit-column Jacobian (singular values above ``tol``
    times the largest); its null space N (one column per dependency) says which sets can be
    fixed: a set F can be fixed, the rest then being independent, when the rows N[F] have full
    rank. Columns are offered for fixing from the least preferred (the end of
    :func:`preferred_order`) to the most, and taken while they add to the rank of N[F].
    With ``noise`` (the residuals' std, in ``unit``) and ``precision``, the directions the
    data would see with a std above the precision join N, and N's rows are compared in units of
    each parameter's precision.
    """
    cand = sorted(set(range(pm.size)) if candidates is None else {int(c) for c in candidates})
    norms = np.linalg.norm(J[:, cand], axis=0)
    Js = J[:, cand] / np.where(norms > 0, norms, 1.0)
    _, sv, Vt = _svd(Js)
    rank = int(np.sum(sv > tol * sv[0])) if sv.size and sv[0] > 0 else 0
    N = Vt[rank:].T  # (len(cand), nullity)
    judged = False
    if noise is not None and precision is not None:
        # singular directions of J / noise with parameters in units of their precision: std of
        # a direction is 1 / its singular value in those units
        thr = precision[cand]
        _, s_p, Vt_p = _svd(J[:, cand] * thr / noise)
        # back into the unit-column scaling: x = thr * v, v_unit = norms * x
        weak = (thr[:, None] * Vt_p[s_p < 1.0].T) * np.where(norms > 0, norms, 1.0)[:, None]
        if weak.shape[1]:
            U, sw, _ = _svd(np.hstack([N, weak]))
            N = U[:, sw > 1e-9 * max(sw[0], 1e-300)]
        judged = True
    if judged and N.shape[1]:
        # the rows are compared in units of each parameter's useful precision, not of its
        # column norm: a weak direction of the intrinsics (k2 and k3 together, seen at 0.6 of
        # their precision) has small unit-column rows beside the kinematics' (px per metre is
        # large), so a joint offset had been fixed for it (one that mattered: eye-in-hand
        # with --refine-intrinsics, 8 good images then rejected and the arm 1.1 mm off)
        Np = N / (np.where(norms > 0, norms, 1.0) * thr)[:, None]
        U, sw, _ = _svd(Np)
        N = U[:, sw > 1e-12 * max(sw[0], 1e-300)]
    pos = {c: k for k, c in enumerate(cand)}
    order = [i for i in preferred_order(pm) if i in pos]
    fixed = [cand[k] for k in _greedy_rows(N, [pos[i] for i in reversed(order)], thresholds)]
    kept_sorted = np.array(sorted(set(cand) - set(fixed)), dtype=int)
    explanations = {}
    merges = {}
    weak = []
    directions = {}
    weak_std = {}
    col_norms = np.linalg.norm(J, axis=0)
    Jall = J / np.where(col_norms > 0, col_norms, 1.0)
    svk = np.array([1.0])
    if len(kept_sorted):
        Jk = Jall[:, kept_sorted]
        fixed_sorted = sorted(fixed)
        Jf = Jall[:, fixed_sorted]
        # every fixed column against the kept ones, in one solve: by a QR of the kept columns
        # (independent: the identifiable set), whose R also gives their condition number
        Qk, Rk = np.linalg.qr(Jk)
        dk = np.abs(np.diag(Rk))
        if not fixed_sorted:
            coef = np.zeros((len(kept_sorted), 0))
        elif dk.min() > 1e-12 * dk.max():
            coef = solve_triangular(Rk, Qk.T @ Jf)
        else:  # nearly dependent after all: the minimum-norm fit
            coef = np.linalg.lstsq(Jk, Jf, rcond=None)[0]
        lefts = np.linalg.norm(Jk @ coef - Jf, axis=0)
        svk = np.linalg.svd(Rk, compute_uv=False)
        # each fixed column's largest merge terms: the (at most) three largest |coef|, those
        # above 5% of the largest
        mags = np.abs(coef)
        tops = np.argsort(-mags, axis=0)[:3]
        held = [int(i) for i in extra if int(i) not in set(cand)]
        if held:  # the held ones' directions: e_i less what the kept columns take of it
            Jh = Jall[:, held]
            ch = (solve_triangular(Rk, Qk.T @ Jh) if dk.min() > 1e-12 * dk.max()
                  else np.linalg.lstsq(Jk, Jh, rcond=None)[0])
            for f, i in enumerate(held):
                w = -ch[:, f] * col_norms[i] / np.where(col_norms[kept_sorted] > 0,
                                                        col_norms[kept_sorted], 1.0)
                directions[pm.names[i]] = {pm.names[int(kept_sorted[t])]: float(w[t])
                                           for t in np.flatnonzero(np.abs(w) > 1e-9)}
        for f, i in enumerate(fixed_sorted):
            name = pm.names[i]
            # the direction the data cannot see: e_i less what the kept columns take of it
            w = -coef[:, f] * col_norms[i] / np.where(col_norms[kept_sorted] > 0,
                                                      col_norms[kept_sorted], 1.0)
            directions[name] = {pm.names[int(kept_sorted[t])]: float(w[t])
                                for t in np.flatnonzero(np.abs(w) > 1e-9)}
            if col_norms[i] == 0:
                explanations[name] = f"{describe(pm, i, axes)} does not change {data} at all"
                continue
            left = lefts[f]
            if judged and left > 1e-6:  # not a merge: seen, but too weakly
                # its std, freed beside the identifiable set: with unit columns U = [U_K, u]
                # of J / noise, [(U^T U)^-1]_uu = 1 / |u - P_K u|^2 = 1 / left^2, so the std
                # is noise / (left |J_i|)
                std = float(noise / (left * col_norms[i]))
                thr_i = precision[i]
                block_i, label_i = pm.describe(i)
                unit_i, k = ("mrad", 1e3) if label_i in ANGLES else ("mm", 1e3)
                if block_i.kind == "intrinsics":
                    unit_i, k = "", 1.0
                elif block_i.kind in TERM_BLOCKS:  # the joint angle it moves, at most
                    unit_i, k = "mrad of joint angle", 1e3 * pm.terms.scales[
                        i - pm.term_slice.start]
                said = (f"its predicted std would be {std * k:.3g} {unit_i} at a residual "
                        f"noise of {noise:.2g} {unit}, more than the {thr_i * k:.3g} {unit_i} "
                        "worth estimating" if std > thr_i else
                        f"alone its predicted std would be {std * k:.3g} {unit_i} at a "
                        f"residual noise of {noise:.2g} {unit}, within the {thr_i * k:.3g} "
                        f"{unit_i} worth estimating, but with the parameters it is nearly "
                        "confused with it makes a direction seen more weakly than that")
                explanations[name] = (f"{describe(pm, i, axes)} is seen too weakly by {data}: "
                                      f"{said}; kept at its start value")
                weak.append(name)
                weak_std[name] = {"std": std * k, "worth": thr_i * k, "unit": unit_i}
                continue
            a = mags[:, f]
            big = 0.05 * a.max()
            top = [int(t) for t in tops[:, f] if a[t] > big]
            terms = [f"{pm.names[kept_sorted[t]]} ({describe(pm, kept_sorted[t], axes)})"
                     for t in top]
            merges[name] = [pm.names[kept_sorted[t]] for t in top]
            explanations[name] = (f"{describe(pm, i, axes)} merges into " + " and ".join(terms)
                                  + f": {data} cannot tell them apart")
    return Identifiability(kept_sorted, np.array(sorted(fixed), dtype=int), explanations, sv,
                           float(svk[0] / svk[-1]) if svk[-1] > 0 else float("inf"),
                           noise if judged else None, merges, tuple(weak), directions,
                           weak_std)


def _greedy_rows(N: np.ndarray, order: list[int], thresholds) -> list[int]:
    """Rows of N (c x m, orthonormal columns) to fix, taken in ``order``: a row is taken when
    the taken rows with it keep their smallest singular value above the threshold (N is
    orthonormal, so a good choice keeps N[F]'s singular values near 1: a barely independent pick
    would leave the kept columns nearly dependent); ``thresholds`` relax, in turn, until m rows
    are taken.

    The test needs no SVD per candidate: with the taken rows T (k x m, k < m) and a candidate v,
    sigma_min([T; v]) > t  <=>  [T; v][T; v]^T - t^2 I > 0  <=>  (T T^T - t^2 I > 0, true of
    rows taken at t or above) and its Schur complement |v|^2 - t^2 - |L^-1 T v|^2 > 0, with
    L L^T = T T^T - t^2 I: every remaining candidate is tested at once, the first to pass is
    taken, and L, L^-1 T V^T and the complements grow by one row per row taken."""
    m, c = N.shape[1], len(order)
    V = N[np.asarray(order, dtype=int)] if c else np.zeros((0, m))
    G = V @ V.T  # the candidates' Gram matrix, in order
    taken: list[int] = []  # positions in order
    for t in thresholds:
        if len(taken) == m or not c:
            break
        # W = L^-1 T V^T and the Schur complements s of every candidate at this threshold
        W = np.zeros((m, c))  # its first len(taken) rows
        k = len(taken)
        if taken:
            L = np.linalg.cholesky(G[np.ix_(taken, taken)] - t * t * np.eye(k))
            W[:k] = np.linalg.solve(L, G[taken])
        s = np.diag(G) - t * t - np.einsum("kj,kj->j", W[:k], W[:k])
        free = np.ones(c, bool)
        free[taken] = False
        start = 0
        while k < m and start < c:
            ok = free[start:] & (s[start:] > 0)
            j = int(ok.argmax())
            if not ok[j]:
                break
            p = start + j
            # T grows by row p: L gains the row (w_p, sqrt(s_p)), W the row below, s shrinks
            row = (G[p] - W[:k, p] @ W[:k]) / np.sqrt(s[p])
            W[k] = row
            k += 1
            s = s - row * row
            taken.append(p)
            free[p] = False
            start = p + 1
    return [order[p] for p in taken]


def observability_indices(singular_values: np.ndarray, n_rows: int) -> dict:
    """Sun and Hollerbach's observability indices of a (scaled) identification Jacobian with
    singular values s_1 >= ... >= s_L over ``n_rows`` residuals:

    O1 = (s_1 ... s_L)^(1/L) / sqrt(n_rows)   (Borm and Menq)
    O2 = s_L / s_1                            (inverse condition number, Driels and Pathre)
    O3 = s_L                                  (minimum singular value, Nahvi)
    O4 = s_L^2 / s_1                          (noise amplification index, Nahvi and Hollerbach)
    O5 = 1 / (1/s_1 + ... + 1/s_L)            (Sun and Hollerbach)
    """
    s = np.asarray(singular_values, float)
    s = s[s > 0]
    return {"O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(n_rows)),
            "O2": float(s[-1] / s[0]), "O3": float(s[-1]), "O4": float(s[-1] ** 2 / s[0]),
            "O5": float(1.0 / np.sum(1.0 / s))}


def correlations(covariance: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance matrix."""
    sd = np.sqrt(np.maximum(np.diag(covariance), 1e-300))
    return covariance / np.outer(sd, sd)
