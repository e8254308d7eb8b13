"""Camera intrinsics from board views: cv2.calibrateCameraExtended, with per-intrinsic std."""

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


def calibrate(object_points: list[np.ndarray], pixels: list[np.ndarray],
              image_size: tuple[int, int]) -> IntrinsicsResult:
    """Intrinsics from views: object points (M_i, 3) [m] and pixels (M_i, 2) per view."""
    obj = [np.ascontiguousarray(o, dtype=np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [np.ascontiguousarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in pixels]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        out = cv2.calibrateCameraExtended(obj, img, tuple(int(s) for s in image_size), None,
                                          None, flags=0, criteria=crit)
    except cv2.error as exc:
        raise CalibrationFailed(f"cv2.calibrateCamera failed on {len(obj)} views: "
                                f"{str(exc).strip().splitlines()[-1]}") from None
    rms, K, dist, _, _, std_intr = out[:6]
    std = np.asarray(std_intr, float).ravel()
    # OpenCV's order: fx fy cx cy k1 k2 p1 p2 k3 ...
    return IntrinsicsResult(np.asarray(K, float), np.asarray(dist, float).ravel()[:5],
                            float(rms), dict(zip(INTRINSIC_NAMES, std[:9].tolist(), strict=True)),
                            len(obj))
