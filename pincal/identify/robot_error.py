"""The robot's own error its tolerances predict: what a fit holding the kinematics may leave.

A fit whose kinematics are held (``--params placements``, ``--hand-eye``) leaves the robot's own
kinematic error in its residual: a robot whose joints sit as their tolerances allow
(capture.yaml ``tolerances``, :mod:`pincal.identify.tolerances`: a joint origin's translation
and rotation, a joint's zero) shows it at every pose, and the hand-eye gate must not call that
the wrong mount. With the tolerances as independent widths W (m, rad) of the chain's
corrections, the target frame's origin at pose i moves by Jp_i dx (Jp its velocity Jacobian,
:meth:`pincal.model.chain.KinematicModel.forward_and_jacobian`) and turns by Jw_i dx. The
sensor's placement takes up the root frame's rigid motion, so the position figure is the 3-D std
of Jp dx less its best rigid motion over the rows
(:func:`pincal.model.geometry.without_rigid_motion`); the orientation figure the std of |Jw dx|
less its mean over the rows (a turn common to every row) [rad]. :func:`tolerance_error` gives
their medians over the rows [mm, deg]. A sensor carried by the tree adds its own path's error,
which is not counted here (the figure is then low).
"""

from __future__ import annotations

import numpy as np

from ..model.geometry import without_rigid_motion
from ..model.parameters import ParameterMap
from .tolerances import Tolerances, prior_widths


def tolerance_error(kin, joint_values: np.ndarray, tolerances: dict | None, opts,
                    frames=None) -> dict:
    """{position_mm, orientation_deg, note}: the medians over the rows (joint values (N, n))
    of the error the tolerances predict at each row's target frame (``frames`` (N,) its frame,
    None: the tool frame); ``tolerances`` capture.yaml's, with the command line's
    (``opts.tolerance_mm``, ``opts.tolerance_mrad``)."""
    tol = Tolerances.parse(tolerances, "capture.yaml").with_command_line(
        opts.tolerance_mm, opts.tolerance_mrad)
    pm = ParameterMap(kin.joint_names)
    w = prior_widths(pm, kin, tol)[pm.joint_slice]
    w = np.where(np.isfinite(w), w, 0.0)
    Q = np.asarray(joint_values, float)
    frames = [None] * len(Q) if frames is None else list(frames)
    P = np.zeros((len(Q), 3))
    Jp = np.zeros((len(Q), 3, len(w)))
    Jw = np.zeros((len(Q), 3, len(w)))
    for f in dict.fromkeys(frames):
        rows = [i for i, g in enumerate(frames) if g == f]
        T, J = kin.forward_and_jacobian(Q[rows], f)
        p = T[:, :3, 3]
        P[rows] = p
        Jp[rows] = J[:, :3] - np.cross(p[:, :, None], J[:, 3:], axis=1)
        Jw[rows] = J[:, 3:]
    Ja = without_rigid_motion(P, Jp.reshape(-1, len(w)) * w[None, :])
    pos = np.sqrt(np.sum(Ja ** 2, axis=1).reshape(len(Q), 3).sum(axis=1))
    Jw = Jw - Jw.mean(axis=0)  # a turn common to every row is the sensor's placement's
    rot = np.sqrt(np.sum((Jw * w[None, None, :]) ** 2, axis=(1, 2)))
    return {"position_mm": float(np.median(pos)) * 1e3,
            "orientation_deg": float(np.degrees(np.median(rot))),
            "note": "median over the rows of the target frame's error the tolerances predict "
                    "(1 sigma, 3-D; the position with the root frame's rigid motion taken out, "
                    "as the sensor's placement takes it up): the robot's own error a fit "
                    "holding its kinematics leaves"}
