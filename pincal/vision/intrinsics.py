"""Camera intrinsics from board views: cv2.calibrateCamera, with the intrinsics' covariance and
per-intrinsic std."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import INTRINSIC_NAMES
from ..errors import InputError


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


def calibrate(object_points: list[np.ndarray], pixels: list[np.ndarray],
              image_size: tuple[int, int]) -> IntrinsicsResult:
    """Intrinsics from views: object points (M_i, 3) [m] and pixels (M_i, 2) per view."""
    obj = [np.ascontiguousarray(o, dtype=np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in pixels]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        out = cv2.calibrateCamera(obj, img, tuple(int(s) for s in image_size), None, None,
                                  flags=0, criteria=crit)
    except cv2.error as exc:
        raise CalibrationFailed(f"cv2.calibrateCamera failed on {len(obj)} views: "
                                f"{str(exc).strip().splitlines()[-1]}") from None
    rms, K, dist, rvecs, tvecs = out[:5]
    dist5 = np.asarray(dist, float).ravel()[:5]
    cov = _covariance(obj, img, np.asarray(K, float), dist5, rvecs, tvecs)
    # calibrateCameraExtended's std are these (to 1e-5 of themselves), and took 0.2 s more
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3 ...
    return IntrinsicsResult(np.asarray(K, float), dist5, float(rms),
                            dict(zip(INTRINSIC_NAMES, std[:9].tolist(), strict=True)), len(obj),
                            cov)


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
