"""What the sensor sees, predicted through the model, and the analytic Jacobian.

Three kinds of observation share one structure (:class:`ChainModel`): corners seen by a camera
(pixels, :class:`CornerModel`), target poses from a pose sensor and marker points from a tracker
(:mod:`pincal.model.measured`: ``PoseModel``, ``PointModel``). Each image (or pose row) has a
sensor_T_target transform; every residual unit of k components (2 per corner, 6 per pose, 3 per
point) is differentiated through a camera-frame twist of its image's transform, as below for
corners.

For image ``i`` with chain joint values ``q_i`` and board corner ``p_b`` (board frame [m])::

    camera_T_board(i) = camera_T_base . root_T_tool(q_i) . tool_T_board          (paper Eq. 6)
    (eye-in-hand:       camera_T_tool . root_T_tool(q_i)^-1 . base_T_board)
    p_c = camera_T_board(i) p_b,      (u, v) = project(p_c, intrinsics)         (paper Eq. 11)

and the residual is (u, v) predicted minus (u, v) detected, in pixels (Eq. 12 sums its norm; pincal
squares it). The Jacobian is assembled per image from camera-frame twists: a left perturbation
``xi = (v, w)`` of camera_T_board moves each corner by ``dp_c = v + w x p_c``, so

    d(u,v)/dx = d(u,v)/dp_c . [I, -[p_c]x] . Xi_i,        Xi_i = d(xi)/dx  (6, P)

with ``Xi_i`` from the parameter blocks:

* chain corrections: ``Ad(camera_T_base) . J_world`` (the regressor of :mod:`pincal.model.chain`);
  eye-in-hand: ``-Ad(camera_T_tool . root_T_tool^-1) . J_world`` (a left twist of root_T_tool is a
  right twist, negated, of its inverse);
* camera_T_base: ``Ad(camera_T_base) . Jexp6(x_c)``;
* tool_T_board: ``Ad(camera_T_board) . Jexp6(x_b)``;
* intrinsics: directly from :func:`pincal.model.camera.project_with_jacobians`.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from .camera import project_with_jacobians
from .chain import KinematicModel
from .chain_model import ChainModel
from .compression import UnitRows, free_normals, image_normals
from .measured import PointModel, PoseModel
from .observations import CornerObservations
from .parameters import ParameterMap


class CornerModel(ChainModel):
    """Predicts corner pixels (residuals in px)."""

    def __init__(self, kinematics: KinematicModel, parameters: ParameterMap,
                 sensor_ref: np.ndarray, target_ref: np.ndarray, intrinsics):
        super().__init__(kinematics, parameters, sensor_ref, target_ref)
        cams = list(intrinsics) if isinstance(intrinsics, list | tuple) else [intrinsics]
        self.intrinsics_ref = cams[0]
        self._intr_ref = cams[0].vector()
        self._camera_refs = np.array([c.vector() for c in cams])
        """Several cameras (sessions of different cameras): each one's intrinsics, held."""
        self.camera_of_session = np.zeros(self.n_sessions, int)
        """Each session's camera (index into the intrinsics given)."""
        if len(cams) > 1 and self.full_parameters.has_intrinsics:
            raise ModelError("several cameras' intrinsics are held, not refined")

    def _extra(self, x):
        return self.full_parameters.intrinsics(x, self._intr_ref)

    def predict(self, x: np.ndarray, obs: CornerObservations) -> np.ndarray:
        """Predicted pixels (M, 2)."""
        return self.evaluate(x, obs, jacobian=False)[0]

    def _factors(self, x_user: np.ndarray, obs: CornerObservations, jacobian: bool):
        """Pixels (M, 2) and, with the Jacobian, its two factors: B (M, 2, 6) = d(u,v)/d(xi)
        of each corner for a camera-frame twist xi of its image's board, Xi (N, 6, P_full) =
        d(xi)/d(full x) per image, and d(u,v)/d(intrinsics) (M, 2, 9)."""
        return self._factors_full(self.full_vector(x_user), obs, jacobian)

    def _factors_full(self, x: np.ndarray, obs: CornerObservations, jacobian: bool,
                      with_intrinsics: bool | None = None):
        intr = self.full_parameters.intrinsics(x, self._intr_ref)
        if with_intrinsics is None:
            with_intrinsics = self.full_parameters.has_intrinsics
        idx = np.asarray(obs.image_index)
        c_T_board, Xi = self._twists(x, obs.joint_values, jacobian, obs.session, obs.target)
        T12 = c_T_board[:, :3, :].reshape(-1, 12)[idx]  # each corner's image's [R | t]
        bp = obs.board_points
        p_c = np.empty((len(idx), 3))
        for a in range(3):
            p_c[:, a] = (T12[:, 4 * a] * bp[:, 0] + T12[:, 4 * a + 1] * bp[:, 1]
                         + T12[:, 4 * a + 2] * bp[:, 2] + T12[:, 4 * a + 3])
        if len(self._camera_refs) > 1:  # each image through its session's camera
            uv, d_point, d_intr = self._project_cameras(p_c, obs, idx, jacobian)
        else:
            uv, d_point, d_intr = project_with_jacobians(p_c, intr, jacobians=jacobian,
                                                         with_intrinsics=with_intrinsics)
        if not jacobian:
            return uv, None, None, None
        # d(u,v)/d(xi) = D . [I, -[p]x]  (M, 2, 6)
        B = np.empty((p_c.shape[0], 2, 6))
        B[:, :, :3] = d_point
        # row . (-[p]x) = p x row
        px, py, pz = p_c[:, None, 0], p_c[:, None, 1], p_c[:, None, 2]
        dx, dy, dz = d_point[:, :, 0], d_point[:, :, 1], d_point[:, :, 2]
        B[:, :, 3] = py * dz - pz * dy
        B[:, :, 4] = pz * dx - px * dz
        B[:, :, 5] = px * dy - py * dx
        return uv, B, Xi, d_intr

    def _project_cameras(self, p_c: np.ndarray, obs, idx: np.ndarray, jacobian: bool):
        """Pixels (M, 2) and d(u,v)/d(p_c) (M, 2, 3) of corners seen by several held cameras:
        corner m through the camera of its image's session."""
        cam = self.camera_of_session[np.asarray(obs.session, int)][idx]
        uv = np.empty((len(p_c), 2))
        d_point = np.empty((len(p_c), 2, 3)) if jacobian else None
        for c in np.unique(cam):
            m = cam == c
            u, d, _ = project_with_jacobians(p_c[m], self._camera_refs[c], jacobians=jacobian,
                                             with_intrinsics=False)
            uv[m] = u
            if jacobian:
                d_point[m] = d
        return uv, d_point, None

    def _rows(self, x_full, obs, jacobian, predicted_only=False):
        uv, B, Xi, d_intr = self._factors_full(x_full, obs, jacobian)
        r = uv if predicted_only else uv - obs.pixels
        direct = None
        pm = self.full_parameters
        if jacobian and pm.has_intrinsics:
            sl = pm.slice("intrinsics")
            direct = (np.arange(sl.start, sl.stop), d_intr)  # the same columns for every unit
        return UnitRows(r, B, Xi, direct)

    def evaluate(self, x: np.ndarray, obs: CornerObservations, jacobian: bool = True):
        """Predicted pixels (M, 2) and, if asked, their Jacobian (2M, P) [px per unit of x]."""
        if not jacobian:
            return self._factors(x, obs, False)[0], None
        uv, B, Xi, direct = self._rows(self.full_vector(x), obs, True, predicted_only=True)
        return uv, self._assemble(x, obs, B, Xi, direct)


    def intrinsics_information(self, x: np.ndarray, obs: CornerObservations,
                               free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J_F^T J_F, J_F^T J_k) at x: J_F the corner Jacobian over the free parameters, J_k
        over the intrinsics (fx, fy, cx, cy, k1, k2, p1, p2, k3), held or not, summed image by
        image from the factors (each image: Xf_i^T B_i^T B_i Xf_i and Xf_i^T sum_m B_m^T D_m,
        D_m = d(u,v)/d(intrinsics) of corner m) instead of the 2M-row matrices."""
        _, B, Xi, D = self._factors_full(self.full_vector(x), obs, True, with_intrinsics=True)
        G = self._chain(x)
        Xf = Xi @ G[:, free] if G is not None else Xi[:, :, free]
        BtB, _, seen, BtD = image_normals(B, None, obs, D)
        H, _, C = free_normals(Xf, seen, BtB, None, BtD)
        return H, C


def chain_model(kinematics: KinematicModel, parameters, sensor_ref: np.ndarray,
                target_ref: np.ndarray, intrinsics=None,
                tool_points: np.ndarray | None = None, camera_of_session=None) -> ChainModel:
    """The chain model of one kind of observation: corners (a camera's ``intrinsics`` given;
    several cameras: a list of them and ``camera_of_session``), marker points (``tool_points``
    (K, 3) [m] given) or target poses (neither)."""
    if intrinsics is not None:
        model = CornerModel(kinematics, parameters, sensor_ref, target_ref, intrinsics)
        if camera_of_session is not None:
            model.camera_of_session = np.asarray(camera_of_session, int)
        return model
    if tool_points is not None:
        return PointModel(kinematics, parameters, sensor_ref, target_ref, tool_points)
    return PoseModel(kinematics, parameters, sensor_ref, target_ref)
