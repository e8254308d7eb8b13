"""OpenCV's closed-form hand-eye solutions, on one form of the problem.

Every measured pose A_i (sensor_T_target: solvePnP's camera_T_board, or a pose sensor's reading)
is the product of the two unknown placements and what the robot reports::

    A_i = X . B_i . Z

with X the sensor block and Z the target block (:class:`pincal.model.placement.Mount`):
eye-to-hand X = camera_T_base, B_i = base_T_tool(q_i), Z = tool_T_board; eye-in-hand
X = camera_T_tool, B_i = base_T_tool(q_i)^-1, Z = base_T_board. All lengths in metres.

* ``calibrateHandEye`` (Tsai, Park, Horaud, Andreff, Daniilidis) solves the relative motions'
  AX = XB: it is given gripper_T_base = B_i^-1 and target's pose A_i, and returns X^-1; Z then
  follows as the chordal mean of B_i^-1 X^-1 A_i (:func:`pincal.model.geometry.chordal_mean`).
* ``calibrateRobotWorldHandEye`` (Shah, Li) solves AX = ZB for both at once: given A_i as
  world-to-camera and B_i as base-to-gripper, it returns gripper-to-camera = X and
  base-to-world = Z^-1.

Both need at least three poses whose relative rotations turn about two different axes; a
degenerate set gives a finite but meaningless answer, which the caller's residual test judges.
"""

from __future__ import annotations

from contextlib import contextmanager

import cv2
import numpy as np

from ..model.geometry import chordal_mean, invert, inverts

HAND_EYE = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
            "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
            "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
ROBOT_WORLD = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
               "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
METHODS = tuple(HAND_EYE) + tuple(ROBOT_WORLD)
"""Every closed form, by the name the report uses."""


def _split(T: np.ndarray) -> tuple[list, list]:
    return [t[:3, :3].copy() for t in T], [t[:3, 3].reshape(3, 1).copy() for t in T]


def _matrix(R, t) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = np.asarray(t, float).ravel()
    return M


MIN_TURN_RAD = 1e-6
"""[rad] The second axis the motions must turn about, at the least, for :func:`solve`."""


def _turns(B: np.ndarray) -> float:
    """The second singular value [rad] of the motions' rotation vectors relative to the first
    (w_i of R_0^T R_i, to first order vee(E - E^T) / 2 scaled to the angle): how far they turn
    about a second axis."""
    E = np.einsum("ji,njk->nik", B[0, :3, :3], B[:, :3, :3])
    v = np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], 1)
    s = np.linalg.norm(v, axis=1) / 2
    angle = np.arctan2(s, (np.trace(E, axis1=1, axis2=2) - 1) / 2)
    w = v * np.where(s > 1e-12, angle / np.maximum(2 * s, 1e-300), 0.5)[:, None]
    sv = np.linalg.svd(w, compute_uv=False) if len(w) >= 2 else np.zeros(2)
    return float(sv[1]) if len(sv) > 1 else 0.0


@contextmanager
def _opencv_quiet():
    """OpenCV's own log held back (its "[ERROR] calibrateHandEyeTsai ... failed" when a set
    does not suit a method): pincal says which closed forms gave nothing, in its own words
    (report.json ``start.candidates``, the summary's start line)."""
    from cv2.utils import logging as cvlog

    level = cvlog.getLogLevel()
    cvlog.setLogLevel(cvlog.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cvlog.setLogLevel(level)


def solve(A: np.ndarray, B: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(X, Z) 4x4 with A_i = X B_i Z, by one of :data:`METHODS`; A, B (N, 4, 4), N >= 3. None
    when OpenCV refuses the set or returns something not finite (a set of one pose repeated,
    say: a capture of the same configurations in several sessions)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    if _turns(B) < MIN_TURN_RAD:  # poses that turn about one axis (or one pose repeated)
        return None
    try:
        if method in HAND_EYE:
            with _opencv_quiet():
                R, t = cv2.calibrateHandEye(*_split(inverts(B)), *_split(A),
                                            method=HAND_EYE[method])
            if np.array_equal(R, np.eye(3)) and not np.any(t):
                return None  # what OpenCV returns when it finds too few informative motions
            X = invert(_matrix(R, t))
            if not np.all(np.isfinite(X)):  # a degenerate set (poses repeated): no solution
                return None
            Z = chordal_mean(inverts(B) @ invert(X) @ A)
        else:
            with _opencv_quiet():
                Rz, tz, Rx, tx = cv2.calibrateRobotWorldHandEye(*_split(A), *_split(B),
                                                                method=ROBOT_WORLD[method])
            X = _matrix(Rx, tx)
            Z = invert(_matrix(Rz, tz))
    except (cv2.error, np.linalg.LinAlgError):
        return None
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
        return None
    return X, Z
