"""Board corners seen by the camera: predicted pixels and their analytic Jacobian.

For image ``i`` with chain joint values ``q_i`` and board corner ``p_b`` (board frame [m])::

    camera_T_board(i) = camera_T_base . root_T_tool(q_i) . tool_T_board          (paper Eq. 6)
    p_c = camera_T_board(i) p_b,      (u, v) = project(p_c, intrinsics)         (paper Eq. 11)

and the residual is (u, v) predicted minus (u, v) detected, in pixels (Eq. 12 sums its norm; pincal
squares it). The Jacobian is assembled per image from camera-frame twists: a left perturbation
``xi = (v, w)`` of camera_T_board moves each corner by ``dp_c = v + w x p_c``, so

    d(u,v)/dx = d(u,v)/dp_c . [I, -[p_c]x] . Xi_i,        Xi_i = d(xi)/dx  (6, P)

with ``Xi_i`` from the parameter blocks:

* chain corrections: ``Ad(camera_T_base) . J_world`` (the regressor of :mod:`pincal.model`);
* camera_T_base: ``Ad(camera_T_base) . Jexp6(x_c)``;
* tool_T_board: ``Ad(camera_T_board) . Jexp6(x_b)``;
* intrinsics: directly from :func:`pincal.camera.project_with_jacobians`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Intrinsics, project_with_jacobians
from .model import KinematicModel, adjoint, adjoints, jexp6
from .parameters import ParameterMap


@dataclass(frozen=True)
class CornerObservations:
    """Detected corners of many images, flattened; corners sorted by image."""

    joint_values: np.ndarray
    """Chain joint values per image [rad or m]. Shape (N, n)."""
    image_index: np.ndarray
    """Image of each corner, non-decreasing. Shape (M,)."""
    board_points: np.ndarray
    """Each corner in the board frame [m]. Shape (M, 3)."""
    pixels: np.ndarray | None = None
    """Each corner as detected [px]. Shape (M, 2)."""

    def __post_init__(self):
        idx = np.asarray(self.image_index)
        if idx.size and np.any(np.diff(idx) < 0):
            raise ValueError("corners must be sorted by image")

    @property
    def n_images(self) -> int:
        return int(np.asarray(self.joint_values).shape[0])

    @classmethod
    def full_board(cls, joint_values: np.ndarray, board_points: np.ndarray,
                   pixels: np.ndarray | None = None) -> CornerObservations:
        """Every corner of ``board_points`` (K, 3) seen in every image; pixels (N, K, 2)."""
        jv = np.atleast_2d(joint_values)
        N, K = jv.shape[0], board_points.shape[0]
        return cls(jv, np.repeat(np.arange(N), K), np.tile(board_points, (N, 1)),
                   None if pixels is None else np.asarray(pixels).reshape(N * K, 2))


class CornerModel:
    """Predicts corner pixels from a parameter vector laid out by a :class:`ParameterMap`."""

    def __init__(self, kinematics: KinematicModel, parameters: ParameterMap,
                 camera_T_base: np.ndarray, tool_T_board: np.ndarray, intrinsics: Intrinsics):
        if tuple(parameters.joint_names) != tuple(kinematics.joint_names):
            raise ValueError("parameter map and kinematic model name different chains")
        self.kinematics = kinematics
        self.parameters = parameters
        # a reparameterisation (the paper's D-H set) maps onto the full one
        self.full_parameters = getattr(parameters, "full", parameters)
        self.camera_T_base_ref = np.asarray(camera_T_base, float)
        self.tool_T_board_ref = np.asarray(tool_T_board, float)
        self.intrinsics_ref = intrinsics
        self._intr_ref = intrinsics.vector()

    # ------------------------------------------------------------ state from the vector
    def full_vector(self, x: np.ndarray) -> np.ndarray:
        """x in the full parameterisation (itself unless the map is a reparameterisation)."""
        pm = self.parameters
        return pm.to_full(x) if pm is not self.full_parameters else np.asarray(x, float)

    def state(self, x: np.ndarray):
        """(kinematics with corrections, camera_T_base, tool_T_board, intrinsics (9,))."""
        return self._state_full(self.full_vector(x))

    def _state_full(self, x: np.ndarray):
        pm = self.full_parameters
        kin = self.kinematics.with_corrections(pm.joint_corrections(x))
        return (kin, pm.transform(x, "camera_T_base", self.camera_T_base_ref),
                pm.transform(x, "tool_T_board", self.tool_T_board_ref),
                pm.intrinsics(x, self._intr_ref))

    def camera_T_board(self, x: np.ndarray, joint_values: np.ndarray) -> np.ndarray:
        """camera_T_board (N, 4, 4) [m] per image."""
        kin, c_T_b, t_T_board, _ = self.state(x)
        return c_T_b @ kin.forward(joint_values) @ t_T_board

    def predict(self, x: np.ndarray, obs: CornerObservations) -> np.ndarray:
        """Predicted pixels (M, 2)."""
        return self.evaluate(x, obs, jacobian=False)[0]

    def residuals(self, x: np.ndarray, obs: CornerObservations) -> np.ndarray:
        """Predicted minus detected pixels, flattened (u0, v0, u1, v1, ...) [px]. Shape (2M,)."""
        return (self.predict(x, obs) - obs.pixels).ravel()

    def _factors(self, x_user: np.ndarray, obs: CornerObservations, jacobian: bool):
        """Pixels (M, 2) and, with the Jacobian, its two factors: B (M, 2, 6) = d(u,v)/d(xi)
        of each corner for a camera-frame twist xi of its image's board, Xi (N, 6, P_full) =
        d(xi)/d(full x) per image, and d(u,v)/d(intrinsics) (M, 2, 9)."""
        pm = self.full_parameters
        x = self.full_vector(x_user)
        kin, c_T_b, t_T_board, intr = self._state_full(x)
        idx = np.asarray(obs.image_index)
        if jacobian:
            b_T_tool, J_world = kin.forward_and_jacobian(obs.joint_values)
        else:
            b_T_tool = kin.forward(obs.joint_values)
        c_T_board = c_T_b @ b_T_tool @ t_T_board  # (N, 4, 4)
        Rm, tv = c_T_board[:, :3, :3], c_T_board[:, :3, 3]
        p_c = np.einsum("mij,mj->mi", Rm[idx], obs.board_points) + tv[idx]
        uv, d_point, d_intr = project_with_jacobians(p_c, intr, jacobians=jacobian)
        if not jacobian:
            return uv, None, None, None
        N, P = c_T_board.shape[0], pm.size
        Xi = np.zeros((N, 6, P))
        ad_cb = adjoint(c_T_b)
        Xi[:, :, pm.joint_slice] = np.matmul(ad_cb, J_world)
        Xi[:, :, pm.slice("camera_T_base")] = ad_cb @ jexp6(pm.twist(x, "camera_T_base"))
        Xi[:, :, pm.slice("tool_T_board")] = np.matmul(
            adjoints(c_T_board), jexp6(pm.twist(x, "tool_T_board")))
        # d(u,v)/d(xi) = D . [I, -[p]x]  (M, 2, 6)
        B = np.empty((p_c.shape[0], 2, 6))
        B[:, :, :3] = d_point
        B[:, :, 3:] = np.cross(p_c[:, None, :], d_point)  # row . (-[p]x) = p x row
        return uv, B, Xi, d_intr

    def _chain(self, x_user: np.ndarray) -> np.ndarray | None:
        """d(full x)/d(x) for a reparameterisation, None for the full map itself."""
        if self.parameters is self.full_parameters:
            return None
        return self.parameters.full_jacobian(x_user)

    def evaluate(self, x: np.ndarray, obs: CornerObservations, jacobian: bool = True):
        """Predicted pixels (M, 2) and, if asked, their Jacobian (2M, P) [px per unit of x]."""
        pm = self.full_parameters
        uv, B, Xi, d_intr = self._factors(x, obs, jacobian)
        if not jacobian:
            return uv, None
        idx = np.asarray(obs.image_index)
        M, N, P = B.shape[0], Xi.shape[0], pm.size
        # one batched product over images, corners padded to the largest count
        counts = np.bincount(idx, minlength=N)
        K = int(counts.max()) if M else 0
        if K * N == M:  # every image shows every corner: no padding
            J = np.matmul(B.reshape(N, 2 * K, 6), Xi).reshape(M, 2, P)
        else:
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
            slot = np.arange(M) - starts[idx]
            Bp = np.zeros((N, K, 2, 6))
            Bp[idx, slot] = B
            J = np.matmul(Bp.reshape(N, 2 * K, 6), Xi).reshape(N, K, 2, P)[idx, slot]
        if pm.has_intrinsics:
            J[:, :, pm.slice("intrinsics")] = d_intr
        J = J.reshape(-1, P)
        G = self._chain(x)
        if G is not None:
            J = J @ G
        return uv, J

    @property
    def compressible(self) -> bool:
        """Every parameter acts through the board twists (no intrinsics refined)."""
        return not self.full_parameters.has_intrinsics

    def compressed(self, x: np.ndarray, obs: CornerObservations, free: np.ndarray,
                   weights: np.ndarray | None = None):
        """An exact compression of the weighted least-squares problem at x, for LM.

        With r the (weighted) residuals and J = blockdiag(B_i) Xi_F their Jacobian over the free
        parameters F, every image i contributes B_i^T B_i = V L V^T (6 x 6) and so a factor
        S_i = L^(1/2) V^T Xi_F with S^T S = J^T J. With S = Q R (6N x F, cheap) the returned
        residual is (R^-T J^T r, |r_perp|) and its Jacobian (R, 0): the same sum of squares and
        the same Gauss-Newton model as (r, J), hence the same Levenberg-Marquardt steps, cost
        values and stopping tests, for F + 1 rows instead of 2M. Returns (r_c, J_c, |r|^2).
        """
        uv, B, Xi, _ = self._factors(x, obs, True)
        r = uv - obs.pixels  # (M, 2)
        if weights is not None:
            sw = np.sqrt(np.asarray(weights, float))
            r = r * sw[:, None]
            B = B * sw[:, None, None]
        G = self._chain(x)
        Xf = Xi @ G[:, free] if G is not None else Xi[:, :, free]
        idx = np.asarray(obs.image_index)
        N, M = Xi.shape[0], B.shape[0]
        counts = np.bincount(idx, minlength=N)
        K = int(counts.max()) if M else 0
        if K * N == M:  # every image shows every corner: one batched product
            Bi = B.reshape(N, 2 * K, 6)
            Bt = np.transpose(Bi, (0, 2, 1))
            BtB = Bt @ Bi
            Btr = (Bt @ r.reshape(N, 2 * K, 1))[:, :, 0]
            Xs = Xf
        else:
            seen = np.flatnonzero(counts)
            starts = np.searchsorted(idx, seen)
            BtB = np.add.reduceat(np.matmul(np.transpose(B, (0, 2, 1)), B), starts, axis=0)
            Btr = np.add.reduceat(np.einsum("mij,mi->mj", B, r), starts, axis=0)
            Xs = Xf[seen]
        g = np.einsum("njf,nj->f", Xs, Btr)
        lam, V = np.linalg.eigh(BtB)
        S = (np.sqrt(np.maximum(lam, 0.0))[:, :, None] * np.transpose(V, (0, 2, 1))) @ Xs
        R = np.linalg.qr(S.reshape(-1, Xf.shape[2]), mode="r")
        rr = float(np.sum(r * r))
        try:
            head = np.linalg.solve(R.T, g)
        except np.linalg.LinAlgError:
            head = np.linalg.lstsq(R.T, g, rcond=None)[0]
        rest = np.sqrt(max(rr - float(head @ head), 0.0))
        r_c = np.concatenate([head, [rest]])
        J_c = np.vstack([R, np.zeros((1, R.shape[1]))])
        return r_c, J_c, rr
