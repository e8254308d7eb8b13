"""Board pose from its corners: camera_T_board by solvePnP (IPPE for a plane, then LM)."""

from __future__ import annotations

import cv2
import numpy as np


def board_pose(object_points: np.ndarray, pixels: np.ndarray, K: np.ndarray, dist: np.ndarray):
    """(camera_T_board (4, 4) [m], reprojection RMS [px]) of a planar board, or (None, inf)."""
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if len(obj) < 4:
        return None, np.inf
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            return None, np.inf
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=2))))
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    if not (np.isfinite(T).all() and np.isfinite(rms)):
        return None, np.inf
    return T, rms
