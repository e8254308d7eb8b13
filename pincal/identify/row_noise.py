"""Rows that carry their own standard deviation: a tracker's per-reading figures as weights.

poses.csv may give each row's own standard deviation per axis (``std_x, std_y, std_z`` [m],
``std_rx, std_ry, std_rz`` [rad]: a laser tracker's figures for that reading, docs/spec.md 1b),
and points.csv each point's (``std_x, std_y, std_z``; a point is then a row below).
What a row shows is its measurement's noise and its pose's own error (the robot's repeatability,
what no model term holds: :mod:`pincal.identify.pose_noise`), independent of each other; the
variance of its position residual per axis is

    v_i = s_i^2 + tau^2,

s_i^2 the mean of the row's three position variances (capture.yaml's ``position_std`` squared
where the row gives none), tau^2 the pose error's, estimated from a first fit that weighs every
row alike:

    tau^2 = max(c mean_i(|e_i|^2 / 3 - s_i^2), 0),   c = m / (m - p)

(e_i the row's position residual [m] on the inliers, m the residual components, p the
parameters' effective number, the sum of their data shares). The fit then takes each row's
residual in units of its own noise: times f_i = sigma / sqrt(v_i) (sigma capture.yaml's
position_std; :attr:`pincal.model.observations.PoseObservations.row_scale`), its position and
orientation components alike, so that the robust stages, the rejections and the covariance all
judge each row by its own noise (its weight f_i^2). A tracker's figures far below what its
rows show (the UR10 of ipa-ur10-tmac: a median of 0.010 mm a reading against 0.49 mm of
residual) leave the weights alike: they count beside each pose's own error, not in its place;
where the readings' noise dominates (a tracker far off for some rows), the noisy rows weigh
less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RowNoise:
    """What the rows' own standard deviations did to the fit."""

    std_m: np.ndarray
    """(N,) each used row's (or measured point's) position std per axis [m] (its own, or the
    stated noise)."""
    tau_m: float
    """The pose's own error per axis [m] (module docstring)."""
    scale: np.ndarray
    """(N,) each used row's factor on its residual (its weight the square)."""
    given: int
    """Rows with their own figures."""

    def to_report(self) -> dict:
        """report.json ``noise.rows`` [mm]."""
        return {"rows_with_std": self.given,
                "std_mm": {"median": float(np.median(self.std_m)) * 1e3,
                           "max": float(np.max(self.std_m)) * 1e3},
                "pose_error_mm": self.tau_m * 1e3,
                "weights": {"min": float(self.scale.min() ** 2),
                            "median": float(np.median(self.scale) ** 2),
                            "max": float(self.scale.max() ** 2)},
                "note": "each row's residual in units of its own noise: weight = position_std^2 "
                        "/ (its own position variance per axis (poses.csv std_x, std_y, std_z) "
                        "+ the pose's own error's (pose_error_mm, per axis, from a first fit "
                        "weighing all alike))"}


def row_scales(model, first, observations, stds: np.ndarray,
               stated: float) -> RowNoise:
    """:class:`RowNoise` (each used row's factor on its residual, module docstring) of pose
    observations (``stds`` (N, 6) per used row [m, rad; NaN: not given]) or point observations
    (``stds`` (M, 3) per measured point [m]) from ``first`` (a fit weighing every row alike,
    :class:`pincal.identify.fine.FineResult`); ``stated``: capture.yaml's position_std [m]."""
    o = observations
    s = np.asarray(stds, float)[:, :3]
    given = ~np.all(np.isnan(s), axis=1)
    s2 = np.where(given, np.nanmean(np.where(given[:, None], s, 1.0) ** 2, axis=1),
                  stated ** 2)
    e = o.physical(model.residuals(first.x, o))
    keep = np.asarray(first.inliers, bool)
    per_row = o.group == 6  # poses: a unit a row; points: a unit a point
    s2_units = s2[np.asarray(o.image_index)] if per_row else s2
    e2 = np.sum(e[:, :3] ** 2, axis=1)
    m = o.group * int(keep.sum())
    p = float(np.sum(first.data_share()))
    c = m / max(m - p, 1.0)
    tau2 = (max(c * float(np.mean(e2[keep] / 3.0 - s2_units[keep])), 0.0) if keep.any()
            else 0.0)
    scale = stated / np.sqrt(s2 + tau2)
    return RowNoise(np.sqrt(s2), float(np.sqrt(tau2)), scale, int(given.sum()))
