"""Residuals of measured observations: a pose sensor's target poses and a tracker's points.

They share :class:`pincal.model.predict.ChainModel`'s structure (each row a sensor_T_target
twisted through the chain's regressor); what differs is the unit of residual and its
derivative by a camera-frame (sensor-frame) twist of the row's transform:

* :class:`PoseModel`: 6 components a row, the position and the rotation's log in units of the
  stated noise (times each row's own scale, :mod:`pincal.identify.row_noise`);
* :class:`PointModel`: 3 a measured point, the marker table a parameter block acting directly.
"""

from __future__ import annotations

import numpy as np

from .chain import jlog3s, log3s
from .chain_model import ChainModel
from .compression import UnitRows
from .observations import PointObservations, PoseObservations


def _point_rows(p: np.ndarray, scale: float) -> np.ndarray:
    """d(p)/d(xi) = [I, -[p]x] of points p (M, 3) under a left twist, times ``scale``."""
    B = np.zeros((p.shape[0], 3, 6))
    B[:, [0, 1, 2], [0, 1, 2]] = scale
    B[:, 0, 4], B[:, 0, 5] = scale * p[:, 2], -scale * p[:, 1]
    B[:, 1, 3], B[:, 1, 5] = -scale * p[:, 2], scale * p[:, 0]
    B[:, 2, 3], B[:, 2, 4] = scale * p[:, 1], -scale * p[:, 0]
    return B


class PoseModel(ChainModel):
    """Residuals of measured target poses, in units of their stated noise:

        r = ( (t_pred - t_meas) / position_std,  log3(R_pred R_meas^T) / orientation_std )

    Under a left twist (v, w) of the predicted pose, dt = v + w x t and, with
    E = R_pred R_meas^T, d log3(E) = Jlog3(E) E^T w (exp(w) E = E exp(E^T w))."""

    def _rows(self, x_full, obs: PoseObservations, jacobian):
        T, Xi = self._twists(x_full, obs.joint_values, jacobian, obs.session, obs.target)
        idx = np.asarray(obs.image_index)
        T, meas = T[idx], obs.poses[idx]
        E = T[:, :3, :3] @ np.transpose(meas[:, :3, :3], (0, 2, 1))
        sp, so = obs.position_std, obs.orientation_std
        r = np.concatenate([(T[:, :3, 3] - meas[:, :3, 3]) / sp, log3s(E) / so], axis=1)
        f = None if obs.row_scale is None else np.asarray(obs.row_scale, float)[idx]
        if f is not None:  # each row in units of its own noise
            r = r * f[:, None]
        if not jacobian:
            return UnitRows(r, None, None, None)
        B = np.zeros((len(idx), 6, 6))
        B[:, :3] = _point_rows(T[:, :3, 3], 1.0 / sp)
        B[:, 3:, 3:] = jlog3s(E) @ np.transpose(E, (0, 2, 1)) / so
        if f is not None:
            B *= f[:, None, None]
        return UnitRows(r, B, Xi, None)


class PointModel(ChainModel):
    """Residuals of measured marker points, in units of their stated noise:
    r = (sensor_T_target . p_marker - p_meas) / position_std, with the marker table p (K, 3) in
    the target frame a parameter block (it acts directly: dr/dp = R / position_std)."""

    def __init__(self, kinematics, parameters, sensor_ref, target_ref, tool_points):
        super().__init__(kinematics, parameters, sensor_ref, target_ref)
        self.tool_points_ref = np.asarray(tool_points, float).reshape(-1, 3)

    def _extra(self, x):
        return self.full_parameters.tool_points(x, self.tool_points_ref)

    def _rows(self, x_full, obs: PointObservations, jacobian):
        T, Xi = self._twists(x_full, obs.joint_values, jacobian, obs.session, obs.target)
        idx = np.asarray(obs.image_index)
        table = self._extra(x_full)
        R, t = T[idx, :3, :3], T[idx, :3, 3]
        p = np.einsum("mij,mj->mi", R, table[obs.marker]) + t
        s = obs.position_std
        r = (p - obs.points) / s
        f = None if obs.unit_scale is None else np.asarray(obs.unit_scale, float)
        if f is not None:  # each point in units of its own noise
            r = r * f[:, None]
        if not jacobian:
            return UnitRows(r, None, None, None)
        B = _point_rows(p, 1.0 / s)
        if f is not None:
            B = B * f[:, None, None]
        pm = self.full_parameters
        direct = None
        if pm.has_tool_points:
            start = pm.block("tool_points").start
            cols = start + 3 * np.asarray(obs.marker)[:, None] + np.arange(3)
            direct = (cols, R / s if f is None else R / s * f[:, None, None])
        return UnitRows(r, B, Xi, direct)
