"""Each pose's own error as a fit found it (:class:`PoseNoise`): what report.json ``noise``
holds and what ``predict`` adds to the model's error (how it is estimated:
:mod:`pincal.identify.pose_noise`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PoseNoise:
    """A fit's per-pose error (module docstring)."""

    point_cov: np.ndarray
    """(3, 3) [m^2]: the target point's own error at a pose, in the root frame (or the sensor's:
    ``frame``)."""
    frame: str
    """'root' or 'sensor'."""
    twist_cov: np.ndarray | None
    """(6, 6) [m, rad] the rigid error's covariance (images), None for poses and points."""
    unit_sigma: float
    """The independent noise of one residual unit: px (images), else 0 (counted in
    ``point_cov``)."""
    pose_px: float
    """Images: the RMS over the corners of one image the pose's error moves them by [px]
    (mean over the rows); 0 otherwise."""
    dof_factor: float
    """c = m / (m - p) (module docstring)."""
    unit_spread: float = 0.0
    """Images: the relative std of one image's corner-noise variance about unit_sigma^2 (the
    images' noise levels differ with their view: distance, tilt, blur), what the images' own
    variances show beyond a chi-square's spread; 0 otherwise."""
    detection_var: float = 0.0
    """Images: D [px^2], the fit's images' mean of detection's predicted corner variance (the
    square of each corner's ``pixel_std``, its model fit's std, averaged per image, the images
    weighed by their degrees of freedom); 0 when detection gave none. An image whose own mean
    is d has the noise level rho = d / D relative to the fit's images."""
    detection_sigma: float = 0.0
    """Images: the corner noise [px per corner axis] of an image at rho = 1, estimated with each
    fit image's noise taken as rho_i times it (:func:`pincal.identify.pose_noise.estimate`)."""

    def to_report(self) -> dict:
        """report.json ``noise``' ``per_observation`` and ``per_pose`` entries."""
        tr = float(np.sqrt(max(np.trace(self.point_cov), 0.0)) * 1e3)
        out = {"per_pose": {"translation_mm": tr,
                            "point_cov_m2": np.asarray(self.point_cov).tolist(),
                            "frame": self.frame, "dof_factor": self.dof_factor}}
        if self.twist_cov is not None:
            S = np.asarray(self.twist_cov)
            out["per_pose"]["rotation_mrad"] = float(np.sqrt(max(np.trace(S[3:, 3:]), 0.0))
                                                     * 1e3)
            out["per_pose"]["twist_cov"] = S.tolist()
            out["per_pose"]["pose_px"] = self.pose_px
            out["per_observation"] = {"value": self.unit_sigma, "unit": "px per corner axis",
                                      "image_spread": self.unit_spread}
            if self.detection_var > 0:
                out["per_observation"]["by_detection"] = {
                    "detection_var_px2": self.detection_var, "value": self.detection_sigma,
                    "unit": "px per corner axis",
                    "note": "an image whose corners detection gives the mean predicted variance "
                            "d [px^2] has the noise value * sqrt(d / detection_var_px2) (its "
                            "variance spread by image_spread): what evaluate expects of an "
                            "image it holds"}
        else:
            out["per_observation"] = {"value": 0.0, "unit": "mm (within per_pose: the "
                                      "sensor's noise and the pose's error are one residual)"}
        out["note"] = ("per_pose: each row's own error at the target point (1-sigma radius "
                       "translation_mm, covariance point_cov_m2 [m^2]), estimated from the "
                       "residuals beside the per-corner noise and scaled by dof_factor for the "
                       "degrees of freedom the fit took; what a new pose shows beside the "
                       "model's error")
        return out

    @classmethod
    def from_report(cls, d: dict | None) -> PoseNoise | None:
        if not d or "per_pose" not in d or "point_cov_m2" not in d["per_pose"]:
            return None
        p = d["per_pose"]
        tw = p.get("twist_cov")
        per = (d.get("per_observation") or {}) if tw is not None else {}
        det = per.get("by_detection") or {}
        return cls(np.asarray(p["point_cov_m2"], float), str(p.get("frame", "root")),
                   None if tw is None else np.asarray(tw, float), float(per.get("value") or 0.0),
                   float(p.get("pose_px", 0.0)), float(p.get("dof_factor", 1.0)),
                   float(per.get("image_spread") or 0.0),
                   float(det.get("detection_var_px2") or 0.0), float(det.get("value") or 0.0))
