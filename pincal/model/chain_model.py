"""The chain model every kind of observation shares: state, twists, Jacobian, compression.

:class:`ChainModel` holds the kinematics, the parameter map and the sensor and target
references; it gives each row's sensor_T_target and the camera-frame twists Xi_i of its
transform per parameter (:mod:`pincal.model.predict`'s docstring has the maths), assembles the
residual Jacobian from each unit's rows B_i (which the subclasses give: corners in
:mod:`pincal.model.predict`, measured poses and points in :mod:`pincal.model.measured`), and
compresses the least-squares problem per image (:mod:`pincal.model.compression`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from .chain import KinematicModel, adjoint, adjoints, inverts, jexp6
from .compression import (
    RANK_PIVOT,
    UnitRows,
    cholesky_factor,
    direct_columns,
    direct_values,
    fold_direct,
    free_normals,
    image_normals,
    image_qr,
    merge_direct_rows,
    padded,
    scaled_units,
    selector,
    sqrt_psd,
    unit_rows,
)
from .parameters import ParameterMap
from .placement import Mount
from .terms import LATERAL


class ChainModel:
    """sensor_T_target per image from a parameter vector laid out by a :class:`ParameterMap`,
    and the residuals of one kind of observation (subclasses) with their Jacobian."""

    def __init__(self, kinematics: KinematicModel, parameters: ParameterMap,
                 sensor_ref: np.ndarray, target_ref: np.ndarray):
        if tuple(parameters.joint_names) != tuple(kinematics.joint_names):
            raise ModelError("parameter map and kinematic model name different chains")
        self.kinematics = kinematics
        self.parameters = parameters
        # a reparameterisation (the paper's D-H set) maps onto the full one
        self.full_parameters = getattr(parameters, "full", parameters)
        self.tree = getattr(self.full_parameters, "tree", None)
        """The rig's tree (several targets, :class:`pincal.model.placement.Tree`), or None."""
        self.mount = Mount(self.full_parameters.mount if self.tree is None else
                           ("eye-in-hand" if self.tree.carried else "eye-to-hand"))
        # references of the sensor block (camera_T_base, or camera_T_tool eye-in-hand) and of
        # the target block (tool_T_board, or base_T_board)
        self.sensor_ref = np.asarray(sensor_ref, float)
        self.target_ref = np.asarray(target_ref, float)
        self.chain_held = False
        """True for a model whose chain corrections are never free (the classic model: its
        placements alone are fitted): the Jacobian's chain columns are then left at zero, and
        the kinematic regressor is not computed."""
        self._session_scale = None

    @property
    def session_scale(self) -> np.ndarray | None:
        """Per session, a factor on its residual units and their Jacobian (K,), or None: each
        session's residuals in units of its own noise (times a common reference), as the
        variance components weigh them (:mod:`pincal.identify.variance`)."""
        return self._session_scale

    @session_scale.setter
    def session_scale(self, scale) -> None:
        self._session_scale = None if scale is None else np.asarray(scale, float).copy()
        self.__dict__.pop("_units_memos", None)  # what was kept is in the old units

    # ------------------------------------------------------------ state from the vector
    def full_vector(self, x: np.ndarray) -> np.ndarray:
        """x in the full parameterisation (itself unless the map is a reparameterisation)."""
        pm = self.parameters
        return pm.to_full(x) if pm is not self.full_parameters else np.asarray(x, float)

    def state(self, x: np.ndarray, session: int = -1):
        """(kinematics with corrections, sensor transform, target transform, extra): the sensor
        and target blocks of ``session`` (default the last: the rig as it stands now) as 4x4
        [m]; extra is the observation kind's own state (intrinsics)."""
        return self._state_full(self.full_vector(x), session)

    def _extra(self, x: np.ndarray):
        return None

    def corrected(self, corrections: np.ndarray) -> KinematicModel:
        """The kinematics with joint corrections (n, 6), the last few kept: the accuracy at a
        task's poses asks for the state at one x for every pose and parameter (a chain model
        of Pinocchio takes a millisecond to build; 17,000 were built per minute of watch)."""
        c = np.ascontiguousarray(corrections, float)
        memo = self.__dict__.setdefault("_corrected_memo", {})
        key = c.tobytes()
        kin = memo.get(key)
        if kin is None:
            kin = self.kinematics.with_corrections(c)
            if len(memo) >= 4:
                memo.pop(next(iter(memo)))
            memo[key] = kin
        return kin

    def _state_full(self, x: np.ndarray, session: int = -1):
        pm = self.full_parameters
        kin = self.corrected(pm.joint_corrections(x, session) if getattr(
            pm, "session_blocks", ()) else pm.joint_corrections(x))
        S, G = self.placements(x)
        if self.tree is not None:  # a session's targets, (T, 4, 4)
            T = len(self.tree.targets)
            k = range(len(S))[session]
            return kin, S[k], G[k * T:(k + 1) * T], self._extra(x)
        return kin, S[session], G[session], self._extra(x)

    @property
    def n_sessions(self) -> int:
        return getattr(self.full_parameters, "n_sessions", 1)

    def _refs(self) -> tuple[np.ndarray, np.ndarray]:
        """The sensor and target references, (K, 4, 4) for K sessions."""
        K = self.n_sessions
        S = np.asarray(self.sensor_ref, float).reshape(-1, 4, 4)
        G = np.asarray(self.target_ref, float).reshape(-1, 4, 4)
        return (np.broadcast_to(S, (K, 4, 4)) if len(S) == 1 else S,
                np.broadcast_to(G, (K, 4, 4)) if len(G) == 1 else G)

    def placements(self, x_full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sensor and the target block of each session (K, 4, 4) [m] at a full vector."""
        pm = self.full_parameters
        S_ref, G_ref = self._refs()
        sensors = getattr(pm, "sensors", (pm.sensor,))
        targets = getattr(pm, "targets", (pm.target,))
        S = np.array([pm.transform(x_full, nm, r) for nm, r in zip(sensors, S_ref, strict=True)])
        G = np.array([pm.transform(x_full, nm, r) for nm, r in zip(targets, G_ref, strict=True)])
        return S, G

    def sensor_T_target(self, x: np.ndarray, joint_values: np.ndarray,
                        session: np.ndarray | None = None,
                        target: np.ndarray | None = None) -> np.ndarray:
        """sensor_T_target (N, 4, 4) [m] per image (camera_T_board for images); ``session``
        (N,) the session of each image (several sessions), ``target`` (N,) its target (a
        tree)."""
        return self._twists(self.full_vector(x), joint_values, False, session, target)[0]

    def _per_image(self, S: np.ndarray, G: np.ndarray, session, N: int):
        """The blocks per image: (4, 4) each for one session, else (N, 4, 4) by ``session``."""
        if len(S) == 1:
            return S[0], G[0]
        if session is None:
            raise ModelError("observations of several sessions need each image's session")
        s = np.asarray(session, int)
        if s.shape != (N,):
            raise ModelError("one session per image")
        return S[s], G[s]

    def _twists(self, x: np.ndarray, joint_values: np.ndarray, jacobian: bool,
                session: np.ndarray | None = None, target: np.ndarray | None = None):
        """sensor_T_target (N, 4, 4) and, with the Jacobian, Xi (N, 6, P_full) = d(xi)/d(x) of a
        camera-frame left twist xi of each image's transform."""
        pm = self.full_parameters
        if pm.tree is not None:
            return self._tree_twists(x, joint_values, jacobian, session, target)
        S_all, G_all = self.placements(x)
        N = np.asarray(joint_values).shape[0]
        S, G = self._per_image(S_all, G_all, session, N)
        terms = getattr(pm, "terms", None)
        lateral = None
        if terms is not None:  # the joints' actual values: readings plus the terms
            phi = terms.basis(self.kinematics, joint_values)
            lateral = terms.lateral(self.kinematics, joint_values, pm.term_values(x),
                                    self.kinematics.tool_frame)
            joint_values = np.asarray(joint_values, float) + terms.deltas_from(
                phi, pm.term_values(x), self.kinematics.n)
        if not jacobian or self.chain_held:  # the kinematics alone: no regressor
            F = self._forward(x, joint_values, session, False)[0]
            if lateral is not None:
                F = lateral[0] @ F
            if not jacobian:
                return self.mount.compose(S, F, G), None
        else:
            F, J_world = self._forward(x, joint_values, session, True)
            if lateral is not None:  # a world twist of F moves exp(xi) F by Ad(exp(xi)) of it
                F = lateral[0] @ F
                J_world = np.matmul(adjoints(lateral[0]), J_world)
        c_T_t = self.mount.compose(S, F, G)
        P = pm.size
        Xi = np.zeros((N, 6, P))
        if not self.chain_held:
            A, sign = self.mount.chain_side(S, F)
            Ad = adjoint(A) if A.ndim == 2 else adjoints(A)
            Xi[:, :, pm.joint_slice] = (np.matmul(Ad, J_world) if sign > 0
                                        else -np.matmul(Ad, J_world))
            if terms is not None:
                Xi[:, :, pm.term_slice] = self._term_columns(Xi[:, :, pm.joint_slice], x, terms,
                                                             phi)
            if lateral is not None:
                Xi[:, :, pm.term_slice] += sign * np.matmul(Ad, lateral[1])
            ses = None if session is None else np.asarray(session, int)
            for k, j, comps, name in getattr(pm, "session_blocks", ()):
                # x_j + d_jk enters exp(): d_jk's columns are x_j's on session k's rows
                rows = np.flatnonzero(ses == k)
                Xi[rows, :, pm.slice(name)] = Xi[rows][:, :, 6 * j + comps]
        sensors = getattr(pm, "sensors", (pm.sensor,))
        targets = getattr(pm, "targets", (pm.target,))
        for k, (s_nm, t_nm) in enumerate(zip(sensors, targets, strict=True)):
            rows = slice(None) if len(sensors) == 1 else np.flatnonzero(np.asarray(session) == k)
            Xi[rows, :, pm.slice(s_nm)] = adjoint(S_all[k]) @ jexp6(pm.twist(x, s_nm))
            Xi[rows, :, pm.slice(t_nm)] = np.matmul(adjoints(c_T_t[rows]),
                                                    jexp6(pm.twist(x, t_nm)))
        return c_T_t, Xi

    def _forward(self, x: np.ndarray, joint_values: np.ndarray, session, jacobian: bool):
        """root_T_tool (N, 4, 4) and, with ``jacobian``, its world Jacobian (N, 6, 6 n) at the
        readings (with the terms' deltas), each row with its session's joint corrections (the
        per-session blocks, ``--per-session``; one set for all rows without them)."""
        pm = self.full_parameters
        kin = self.kinematics
        if not getattr(pm, "session_blocks", ()):
            if jacobian:
                return kin.forward_and_jacobian_corrected(pm.joint_corrections(x), joint_values)
            return self.chain_forward(pm.joint_corrections(x), joint_values), None
        Q = np.asarray(joint_values, float)
        N = Q.shape[0]
        if session is None:
            raise ModelError("per-session joints need each row's session")
        ses = np.asarray(session, int)
        F = np.empty((N, 4, 4))
        J = np.empty((N, 6, 6 * kin.n)) if jacobian else None
        for k in range(pm.n_sessions):
            rows = np.flatnonzero(ses == k)
            if not rows.size:
                continue
            corr = pm.joint_corrections(x, k)
            if jacobian:
                F[rows], J[rows] = kin.forward_and_jacobian_corrected(corr, Q[rows])
            else:
                F[rows] = kin.forward_corrected(corr, Q[rows])
        return F, J

    def _tree_twists(self, x: np.ndarray, joint_values: np.ndarray, jacobian: bool,
                     session, target):
        """:meth:`_twists` of a tree (:class:`pincal.model.placement.Tree`): per row,
        sensor_T_target = S . root_T_s^-1 . root_T_t . G with s the sensor's frame (the root
        for a fixed sensor), t the row's target's frame; a world twist of root_T_t moves it by
        Ad(S . root_T_s^-1) xi, one of root_T_s by the negated same, so the joints' columns are
        Ad(S root_T_s^-1) (J_t - J_s) (the joints both paths share cancel: the torso, for a
        head camera looking at a hand)."""
        pm = self.full_parameters
        tree, kin = pm.tree, self.kinematics
        Q = np.asarray(joint_values, float)
        N = Q.shape[0]
        if target is None:
            raise ModelError("a tree's observations need each row's target")
        tgt = np.asarray(target, int)
        ses = np.zeros(N, int) if session is None else np.asarray(session, int)
        S_all, G_all = self.placements(x)
        S, G = S_all[ses], G_all[ses * pm.n_targets + tgt]
        terms = getattr(pm, "terms", None)
        readings = Q
        lat = terms is not None and terms.has_lateral
        if terms is not None:  # the joints' actual values: readings plus the terms
            phi = terms.basis(kin, Q)
            Q = Q + terms.deltas_from(phi, pm.term_values(x), kin.n)
        corr = pm.joint_corrections(x)
        jac = jacobian and not self.chain_held
        n6 = 6 * kin.n
        W_rows = np.zeros((N, 6, len(terms))) if lat and jacobian else None

        def at(frame, rows, sign=1.0):
            """root_T_frame at the rows and its world Jacobian, with the lateral terms (their
            world-twist columns added to W_rows, with ``sign``)."""
            if jac:
                F, J = kin.forward_and_jacobian_corrected(corr, Q[rows], frame)
            else:
                F, J = kin.forward_corrected(corr, Q[rows], frame), None
            if lat:
                E, W = terms.lateral(kin, readings[rows], pm.term_values(x), frame)
                F = E @ F
                J = None if J is None else np.matmul(adjoints(E), J)
                if W_rows is not None:
                    W_rows[rows] += sign * W
            return F, J

        if tree.carried:
            Fs, Js = at(tree.sensor_frame, np.arange(N), -1.0)
        else:
            Fs, Js = np.broadcast_to(np.eye(4), (N, 4, 4)), None
        Ft = np.empty((N, 4, 4))
        Jt = np.zeros((N, 6, n6)) if jac else None
        for k, t in enumerate(tree.targets):
            rows = np.flatnonzero(tgt == k)
            if rows.size:
                F, J = at(t.frame, rows)
                Ft[rows] = F
                if jac:
                    Jt[rows] = J
        A = S @ inverts(np.asarray(Fs, float))
        c_T_t = A @ Ft @ G
        if not jacobian:
            return c_T_t, None
        Xi = np.zeros((N, 6, pm.size))
        if jac:
            Jw = Jt if Js is None else Jt - Js
            Xi[:, :, pm.joint_slice] = np.matmul(adjoints(A), Jw)
            if terms is not None:
                Xi[:, :, pm.term_slice] = self._term_columns(Xi[:, :, pm.joint_slice], x, terms,
                                                             phi)
            if W_rows is not None:
                Xi[:, :, pm.term_slice] += np.matmul(adjoints(A), W_rows)
        T = pm.n_targets
        for k, s_nm in enumerate(pm.sensors):
            in_k = ses == k
            Xi[in_k, :, pm.slice(s_nm)] = adjoint(S_all[k]) @ jexp6(pm.twist(x, s_nm))
            for m in range(T):
                rows = np.flatnonzero(in_k & (tgt == m))
                if rows.size:
                    t_nm = pm.targets[k * T + m]
                    Xi[rows, :, pm.slice(t_nm)] = np.matmul(adjoints(c_T_t[rows]),
                                                            jexp6(pm.twist(x, t_nm)))
        return c_T_t, Xi

    def _term_columns(self, Xc: np.ndarray, x: np.ndarray, terms, phi: np.ndarray):
        """Xi's columns (N, 6, K) of the non-geometric terms from the chain's (N, 6, 6 n): a
        change dq of joint j is a right change exp((0, a) dq) of its placement after exp(x_j)
        (:mod:`pincal.model.terms`), i.e. the correction's columns times Jexp6(x_j)^-1 (0, a);
        times phi_k(q) for term k."""
        pm = self.full_parameters
        c = pm.joint_corrections(x)
        out = np.zeros((Xc.shape[0], 6, len(terms)))
        per_joint = {}
        for k, j in enumerate(terms.joints):
            if terms.terms[k].kind in LATERAL:  # no joint value's change (:meth:`_twists`)
                continue
            if j not in per_joint:
                chain = self.kinematics.chain
                col = 0.0
                # the joint itself, and each mimic joint that follows it (times its multiplier)
                for m, mult in [(j, 1.0)] + [(i, cm.follows[1]) for i, cm in enumerate(chain)
                                             if cm.follows is not None and cm.follows[0] == j]:
                    cj = chain[m]
                    e = np.zeros(6)
                    if cj.kind == "prismatic":
                        e[:3] = cj.axis
                    else:
                        e[3:] = cj.axis
                    g = np.linalg.solve(jexp6(c[m]), e)
                    col = col + mult * (Xc[:, :, 6 * m:6 * m + 6] @ g)
                per_joint[j] = col
            out[:, :, k] = per_joint[j] * phi[:, k][:, None]
        return out

    def hold_chain(self) -> ChainModel:
        """This model with its chain held (:attr:`chain_held`); returns it."""
        self.chain_held = True
        return self

    def chain_forward(self, corrections: np.ndarray, joint_values: np.ndarray) -> np.ndarray:
        """root_T_tool (N, 4, 4) at the chain corrections and joint values; a held chain's (its
        corrections never change in a solve: the classic model) is kept for the next question at
        the same ones, the arrays shared."""
        if not self.chain_held:
            return self.kinematics.forward_corrected(corrections, joint_values)
        qv = np.ascontiguousarray(joint_values, dtype=float)
        key = (np.asarray(corrections, float).tobytes(), qv.shape, qv.tobytes())
        memo = getattr(self, "_held_forward", None)
        if memo is None or memo[0] != key:
            memo = self._held_forward = (key, self.kinematics.forward_corrected(corrections, qv))
        return memo[1]

    # ------------------------------------------------------------ the residual units
    def _rows(self, x_full: np.ndarray, obs, jacobian: bool) -> UnitRows:
        """The residual units and, with the Jacobian, their factors (:class:`UnitRows`).
        Subclasses."""
        raise NotImplementedError

    def _chain(self, x_user: np.ndarray) -> np.ndarray | None:
        """d(full x)/d(x) for a reparameterisation, None for the full map itself."""
        if self.parameters is self.full_parameters:
            return None
        return self.parameters.full_jacobian(x_user)

    def _units(self, x_full: np.ndarray, obs, jacobian: bool):
        """:meth:`_rows`, the last answers kept, one with the Jacobian and one without: a
        solver's last evaluation is where the next question (the residuals at the solution, the
        next pass's weights, the covariance) is asked, on the same observations object, and a
        trial point's residuals are tested against the Jacobian of the point before
        (:meth:`chord`). The arrays are shared: read, do not write."""
        key = x_full.tobytes()
        memos = self.__dict__.setdefault("_units_memos", {})
        for kind in ((True,) if jacobian else (False, True)):
            memo = memos.get(kind)
            if memo is None or memo[0] != key:
                continue
            if memo[1] is obs:
                return memo[2]
            whole, keep = getattr(obs, "subset_of", (None, None))
            if whole is memo[1]:  # a subset of the observations evaluated: its rows
                out = unit_rows(memo[2], keep)
                memos[kind] = (key, obs, out)
                return out
        out = self._rows(x_full, obs, jacobian)
        if self._session_scale is not None and obs.session is not None:
            out = scaled_units(out, self._session_scale[np.asarray(obs.session, int)][
                np.asarray(obs.image_index)])
        memos[jacobian] = (key, obs, out)
        return out

    def residuals(self, x: np.ndarray, obs, with_jacobian: bool = False) -> np.ndarray:
        """Residuals, flattened unit by unit. Shape (k M,). ``with_jacobian`` computes (and
        keeps, for the next question at x) the Jacobian's factors too."""
        return self._units(self.full_vector(x), obs, with_jacobian).r.ravel().copy()

    def twist_rows(self, x: np.ndarray, obs) -> tuple[np.ndarray, np.ndarray]:
        """(r (M, k), B (M, k, 6)): the residual units and their derivative by a camera-frame
        twist of their image's sensor_T_target (the rigid error one image can carry)."""
        r, B, _, _ = self._units(self.full_vector(x), obs, True)
        return r, B

    def residual_jacobian(self, x: np.ndarray, obs):
        """Residuals (k M,) and their Jacobian (k M, P) per unit of x."""
        r, B, Xi, direct = self._units(self.full_vector(x), obs, True)
        return r.ravel().copy(), self._assemble(x, obs, B, Xi, direct)

    def _assemble(self, x, obs, B, Xi, direct) -> np.ndarray:
        pm = self.full_parameters
        idx = np.asarray(obs.image_index)
        M, k, N, P = B.shape[0], B.shape[1], Xi.shape[0], pm.size
        # one batched product over images, units padded to the largest count
        counts, K, slot = obs.unit_slots
        if K * N == M:  # every image has every unit: no padding
            J = np.matmul(B.reshape(N, k * K, 6), Xi).reshape(M, k, P)
        else:
            Bp = padded(B, idx, slot, N, K)
            J = np.matmul(Bp.reshape(N, k * K, 6), Xi).reshape(N, K, k, P)[idx, slot]
        if direct is not None:
            cols, vals = direct
            if cols.ndim == 1:  # the same columns for every unit
                J[:, :, cols] += vals
            else:
                rows = np.arange(M)
                for c in range(cols.shape[1]):
                    J[rows, :, cols[:, c]] += vals[:, :, c]
        J = J.reshape(-1, P)
        G = self._chain(x)
        if G is not None:
            J = J @ G
        return J

    def image_factors(self, x: np.ndarray, obs, free: np.ndarray,
                      weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each image's share of the information matrix over the free parameters, as a factor:
        S_i (d, F) with S_i^T S_i = J_i^T J_i (J_i the image's rows of the Jacobian; d = 6 for
        the image's twist, plus the direct parameters: :func:`fold_direct`). Returns
        (S (N_seen, d, F), image indices)."""
        r, B, Xi, direct = self._units(self.full_vector(x), obs, True)
        B, Xi = fold_direct(B, Xi, direct)
        if weights is not None:
            B = B * np.sqrt(np.asarray(weights, float))[:, None, None]
        G = self._chain(x)
        Xf = Xi @ G[:, free] if G is not None else Xi[:, :, free]
        if direct is None:  # B_i^T B_i (6 x 6) is positive definite: its Cholesky factor
            BtB, _, seen, _ = image_normals(B, None, obs)
            return sqrt_psd(BtB) @ Xf[seen], seen
        # with the intrinsics folded in, B_i^T B_i is singular (one view of a plane leaves
        # some directions unseen): the R of each image's QR, not a factor of its normals
        S, seen = image_qr(B, obs)
        return S @ Xf[seen], seen

    def information_factor(self, x: np.ndarray, obs) -> np.ndarray:
        """R (P, P) with R^T R = J^T J, J the Jacobian over every parameter of x at x: what the
        identifiability analysis needs of J (its singular values and vectors, the least-squares
        fits between its columns) at the size of the parameter vector instead of k M rows.
        Built from the image factors when every parameter acts through the image twists, else
        from a QR of J; zero rows pad it to square when there are fewer rows than parameters."""
        P = self.parameters.size
        if self.compressible:
            S, _ = self.image_factors(x, obs, np.arange(P))
            A = merge_direct_rows(S)
        else:
            A = self.residual_jacobian(x, obs)[1]
        R = np.linalg.qr(A, mode="r") if A.shape[0] else np.zeros((0, P))
        if R.shape[0] < P:
            R = np.vstack([R, np.zeros((P - R.shape[0], P))])
        return R

    @property
    def compressible(self) -> bool:
        """Every parameter acts through the image twists, or directly on every unit alike (the
        camera's intrinsics): the per-image compression holds. Tool points act on their own
        markers' units only."""
        return not self.full_parameters.has_tool_points

    def compressed(self, x: np.ndarray, obs, free: np.ndarray,
                   weights: np.ndarray | None = None):
        """An exact compression of the weighted least-squares problem at x, for LM.

        With r the (weighted) residuals and J = blockdiag(B_i) Xi_F their Jacobian over the free
        parameters F, every image i contributes Xi_F,i^T (B_i^T B_i) Xi_F,i to the normal matrix
        H = J^T J and Xi_F,i^T B_i^T r_i to the gradient g = J^T r. Parameters acting directly
        and alike on every unit (the intrinsics, D_m = dr_m/dk, E their selector over F) add
        sum_i Xi_F,i^T B_i^T D_i E and its transpose, E^T (sum_m D_m^T D_m) E to H and
        E^T sum_m D_m^T r_m to g. With H = R^T R (Cholesky on
        unit columns; QR of the image factors if H is not numerically positive definite) the
        returned residual is (R^-T g, |r_perp|) and its Jacobian (R, 0): the same sum of squares,
        gradient and Gauss-Newton model as (r, J), hence the same Levenberg-Marquardt steps, cost
        values and stopping tests, for F + 1 rows instead of k M. Returns (r_c, J_c, |r|^2).
        """
        r, B, Xi, direct = self._units(self.full_vector(x), obs, True)
        D = None if direct is None else direct_values(direct)
        if weights is not None:
            sw = np.sqrt(np.asarray(weights, float))
            r = r * sw[:, None]
            B = B * sw[:, None, None]
            D = None if D is None else D * sw[:, None, None]
        G = self._chain(x)
        Xf = Xi @ G[:, free] if G is not None else Xi[:, :, free]
        BtB, Btr, seen, BtD = image_normals(B, r, obs, D)
        H, g, C = free_normals(Xf, seen, BtB, Btr, BtD)
        F = H.shape[0]
        if D is not None:
            # the direct parameters act alike on every unit: their blocks of H and g are sums
            # over all units (D^T D, D^T r) and over images (Xi_F,i^T B_i^T D_i), no
            # per-image (6 + c)-square normal matrices
            Ef = selector(direct_columns(direct), Xi.shape[2], free, G)  # (c, F)
            Dm = D.reshape(-1, D.shape[2])
            CE = C @ Ef
            H = H + CE + CE.T + Ef.T @ (Dm.T @ Dm) @ Ef
            g = g + Ef.T @ (Dm.T @ r.reshape(-1))
        R = cholesky_factor(H)
        if R is None:  # the image factors of the folded units (rare: H nearly singular)
            R = np.linalg.qr(self.image_factors(x, obs, free, weights)[0].reshape(-1, F),
                             mode="r")
        rr = float(np.sum(r * r))
        # the unit columns' pivots: one small, or fewer rows than columns, is a free set the
        # data cannot all see
        head = None
        if R.shape[0] == R.shape[1]:
            dr = np.abs(np.diag(R)) / np.maximum(np.sqrt(np.diag(H)), 1e-300)
            if dr.min() > RANK_PIVOT * dr.max():
                try:
                    head = np.linalg.solve(R.T, g)
                except np.linalg.LinAlgError:
                    head = None
        if head is None:
            # the least-norm head with R^T head = g: g lies in the range of J^T (= R^T's),
            # where a solve through pivots of 1e-16 had returned R^T head 20x off g (a gantry
            # with every parameter free: its compressed solve stopped at 0.4 px)
            head = np.linalg.lstsq(R.T, g, rcond=RANK_PIVOT)[0]
        rest = np.sqrt(max(rr - float(head @ head), 0.0))
        r_c = np.concatenate([head, [rest]])
        J_c = np.vstack([R, np.zeros((1, R.shape[1]))])
        return r_c, J_c, rr

    def chord(self, x_from: np.ndarray, x: np.ndarray, obs, free: np.ndarray,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """The residuals at x against the Jacobian at x_from: (J_F(x_from)^T r(x) (F,),
        |r(x)|^2), r weighted as in :meth:`compressed`.

        For a solver's stopping test at a trial point x a step away from the last point where it
        had the Jacobian (x_from): the Gauss-Newton decrease left at x is g^T (J^T J)^-1 g with
        g = J(x)^T r(x), and J(x) differs from J(x_from) by the step times the model's
        curvature, a second-order change of the test; the residuals at x alone cost a fraction
        of a Jacobian evaluation (no regressor, no projection Jacobians, no normal matrix).
        x_from's factors are the last Jacobian evaluation's (:meth:`_units`; else evaluated
        again), and x's residuals are kept as the last answer without one."""
        _, B, Xi, direct = self._units(self.full_vector(x_from), obs, True)
        r = self._units(self.full_vector(x), obs, False)[0]
        D = None if direct is None else direct_values(direct)
        if weights is not None:
            w = np.asarray(weights, float)[:, None]
            rr = float(np.sum(w * r * r))
            r = r * w  # (sqrt(w) B)^T (sqrt(w) r) = B^T (w r)
        else:
            rr = float(np.sum(r * r))
        G = self._chain(x_from)
        Xf = Xi @ G[:, free] if G is not None else Xi[:, :, free]
        _, Btr, seen, _ = image_normals(B, r, obs, normals=False)
        g = free_normals(Xf, seen, None, Btr, None)[1]
        if D is not None:
            Ef = selector(direct_columns(direct), Xi.shape[2], free, G)
            g = g + Ef.T @ (D.reshape(-1, D.shape[2]).T @ r.reshape(-1))
        return g, rr
