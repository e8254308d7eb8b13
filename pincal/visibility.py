"""Whether a camera sees a board well: in view with a margin, in front, facing it."""

from __future__ import annotations

import numpy as np

from .board import BoardSpec
from .camera import project


def visible(camera_T_board: np.ndarray, board: BoardSpec, intrinsics: np.ndarray,
            image_size: tuple[int, int], max_tilt_deg: float, margin: float = 8.0) -> bool:
    """The whole board (white margin included) in view, ``margin`` [px] inside the image, at
    least 5 cm in front of the camera, and its normal within ``max_tilt_deg`` of the line of
    sight to its centre (z_b points away from the camera)."""
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    pts = board.outline(8) @ R.T + t
    if np.any(pts[:, 2] < 0.05):
        return False
    centre = R @ board.centre() + t
    cos_tilt = float(R[:, 2] @ (centre / np.linalg.norm(centre)))
    if cos_tilt < np.cos(np.radians(max_tilt_deg)):
        return False
    uv = project(pts, intrinsics)
    w, h = image_size
    return bool(np.all((uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin)
                       & (uv[:, 1] >= margin) & (uv[:, 1] <= h - 1 - margin)))
