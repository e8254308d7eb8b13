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
        pm = self.full_parameters
        x = self.full_vector(x)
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

    def evaluate(self, x: np.ndarray, obs: CornerObservations, jacobian: bool = True):
        """Predicted pixels (M, 2) and, if asked, their Jacobian (2M, P) [px per unit of x]."""
        x_user = x
        pm = self.full_parameters
        x = self.full_vector(x)
        kin, c_T_b, t_T_board, intr = self.state(x_user)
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
            return uv, None
        N, P = c_T_board.shape[0], pm.size
        # camera-frame twist Jacobian per image, Xi (N, 6, P)
        Xi = np.zeros((N, 6, P))
        ad_cb = adjoint(c_T_b)
        Xi[:, :, pm.joint_slice] = np.matmul(ad_cb, J_world)
        Xi[:, :, pm.slice("camera_T_base")] = ad_cb @ jexp6(pm.twist(x, "camera_T_base"))
        Xi[:, :, pm.slice("tool_T_board")] = np.matmul(
            adjoints(c_T_board), jexp6(pm.twist(x, "tool_T_board")))
        # d(u,v)/d(xi) = D . [I, -[p]x]  (M, 2, 6)
        M = p_c.shape[0]
        B = np.empty((M, 2, 6))
        B[:, :, :3] = d_point
        B[:, :, 3:] = np.cross(p_c[:, None, :], d_point)  # row . (-[p]x) = p x row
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
        if self.parameters is not pm:
            J = J @ self.parameters.full_jacobian(x_user)
        return uv, J
