"""Camera intrinsics from board views: cv2.calibrateCamera, with the intrinsics' covariance and
per-intrinsic std."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError
from ..model.camera import INTRINSIC_NAMES


class CalibrationFailed(InputError):
    """OpenCV could not calibrate the camera from the views given."""


@dataclass(frozen=True)
class IntrinsicsResult:
    K: np.ndarray
    """Camera matrix [px]."""
    dist: np.ndarray
    """(k1, k2, p1, p2, k3)."""
    rms_px: float
    """RMS reprojection error over all views [px]."""
    std: dict
    """Standard deviation of each of fx, fy, cx, cy, k1, k2, p1, p2, k3."""
    n_views: int
    covariance: np.ndarray | None = None
    """Covariance (9, 9) of (fx, fy, cx, cy, k1, k2, p1, p2, k3): sigma^2 (J^T J)^-1 of the
    calibration problem (the intrinsics and every view's pose), its block of the intrinsics;
    the std are the square roots of its diagonal (what calibrateCameraExtended reports), the
    correlations are kept."""
    left_out: tuple = ()
    """Indices of the views given that were left out as outliers (:data:`VIEW_K`)."""
    corners_left_out: int = 0
    """Corners left out of the views kept (:data:`CORNER_K`)."""


VIEW_K = 3.0
"""A view whose reprojection RMS is above VIEW_K x the median view's (and above
:data:`VIEW_FLOOR_PX`) is left out and the camera calibrated again without it: one board
misread by a few pixels (glare, a cable along an edge) moved fx by 3 px and cx by 2 px on a
realistic render, and every length of the fit with them."""
VIEW_FLOOR_PX = 0.15
"""[px] Views this good are always kept."""
CORNER_K = 6.0
"""A corner farther than CORNER_K x the median corner's reprojection error (and than
:data:`CORNER_FLOOR_PX`) from where the calibration puts it is left out of the next round (a
cable across the board pulls the corners it covers by a pixel or more)."""
CORNER_FLOOR_PX = 0.3
"""[px] Corners this close are always kept."""
ROUNDS = 3
MIN_VIEW_CORNERS = 8


def _errors(obj, img, K, dist, rvecs, tvecs) -> list[np.ndarray]:
    """Reprojection error [px] of each corner of each view."""
    return [np.linalg.norm((cv2.projectPoints(o, r, t, K, dist)[0] - p).reshape(-1, 2), axis=1)
            for o, p, r, t in zip(obj, img, rvecs, tvecs, strict=True)]


def calibrate(object_points: list[np.ndarray], pixels: list[np.ndarray],
              image_size: tuple[int, int]) -> IntrinsicsResult:
    """Intrinsics from views: object points (M_i, 3) [m] and pixels (M_i, 2) per view.

    Robust to a few bad corners and views: after each calibration, corners far off their
    reprojection (:data:`CORNER_K`) and views far worse than the others (:data:`VIEW_K`, or
    left with fewer than 8 corners) are left out and the camera calibrated again from the last
    estimate, until nothing changes (at most :data:`ROUNDS` rounds); never below 3 views or
    half of them."""
    obj_all = [np.ascontiguousarray(o, dtype=np.float32).reshape(-1, 1, 3)
               for o in object_points]
    img_all = [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in pixels]
    size = tuple(int(s) for s in image_size)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    keep = np.arange(len(obj_all))
    masks = [np.ones(len(o), bool) for o in obj_all]
    K0 = dist0 = None
    for round_ in range(ROUNDS + 1):
        obj = [obj_all[k][masks[k]] for k in keep]
        img = [img_all[k][masks[k]] for k in keep]
        flags = cv2.CALIB_USE_INTRINSIC_GUESS if K0 is not None else 0
        try:
            out = cv2.calibrateCamera(obj, img, size, K0, dist0, flags=flags, criteria=crit)
        except cv2.error as exc:
            raise CalibrationFailed(f"cv2.calibrateCamera failed on {len(obj)} views: "
                                    f"{str(exc).strip().splitlines()[-1]}") from None
        rms, K, dist, rvecs, tvecs = out[:5]
        if round_ == ROUNDS:
            break
        # every view given, its corners against this estimate (a view left out gets its pose
        # from solvePnP: it may come back)
        errs = _errors(obj, img, K, dist, rvecs, tvecs)
        thr_c = max(CORNER_K * float(np.median(np.concatenate(errs))), CORNER_FLOOR_PX)
        new_masks = [m.copy() for m in masks]
        for k, e in zip(keep, errs, strict=True):
            idx = np.flatnonzero(masks[k])
            new_masks[k][idx[e > thr_c]] = False
        view_rms = np.array([np.sqrt(np.mean(e[e <= thr_c] ** 2)) if np.any(e <= thr_c)
                             else np.inf for e in errs])
        thr_v = max(VIEW_K * float(np.median(view_rms)), VIEW_FLOOR_PX)
        good = (view_rms <= thr_v) & np.array([new_masks[k].sum() >= MIN_VIEW_CORNERS
                                               for k in keep])
        if good.sum() < max(3, len(keep) // 2):
            break
        changed = (not good.all()) or any(not np.array_equal(new_masks[k], masks[k])
                                          for k in keep)
        if not changed:
            break
        keep, masks = keep[good], new_masks
        K0, dist0 = K.copy(), dist.copy()
    dist5 = np.asarray(dist, float).ravel()[:5]
    cov = _covariance(obj, img, np.asarray(K, float), dist5, rvecs, tvecs)
    # calibrateCameraExtended's std are these (to 1e-5 of themselves), and took 0.2 s more
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3 ...
    left = tuple(int(k) for k in np.setdiff1d(np.arange(len(obj_all)), keep))
    n_corners = int(sum(len(o) - masks[k].sum() for k, o in enumerate(obj_all) if k in keep))
    return IntrinsicsResult(np.asarray(K, float), dist5, float(rms),
                            dict(zip(INTRINSIC_NAMES, std[:9].tolist(), strict=True)), len(obj),
                            cov, left, n_corners)


def _covariance(obj, img, K, dist, rvecs, tvecs) -> np.ndarray:
    """The intrinsics' block of sigma^2 (J^T J)^-1 over (intrinsics, 6 per view), J from
    cv2.projectPoints' derivatives, sigma^2 = SSR / (2M - P): the same problem calibrateCamera
    solved, with the correlations its std drop."""
    n = len(obj)
    A = np.zeros((9, 9))  # J_k^T J_k
    Bs, Cs, g_res = [], [], 0.0
    m = 0
    for o, p, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        uv, jac = cv2.projectPoints(o, r, t, K, dist)
        res = uv.reshape(-1, 2) - p.reshape(-1, 2)
        g_res += float((res ** 2).sum())
        m += res.size
        # jac columns: rvec (3), tvec (3), f (2), c (2), dist (5)
        Jv = jac[:, :6]
        Jk = np.hstack([jac[:, 6:8], jac[:, 8:10], jac[:, 10:15]])
        A += Jk.T @ Jk
        Bs.append(Jk.T @ Jv)
        Cs.append(Jv.T @ Jv)
    # Schur complement of the view blocks: information on the intrinsics alone
    S = A - sum(B @ np.linalg.solve(C, B.T) for B, C in zip(Bs, Cs, strict=True))
    sigma2 = g_res / max(m - 9 - 6 * n, 1)
    return sigma2 * np.linalg.pinv(S, rcond=1e-15)
