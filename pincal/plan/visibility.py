"""Whether a camera sees a board well: in view with a margin, in front, facing it."""

from __future__ import annotations

import numpy as np

from ..board import BoardSpec
from ..model.camera import project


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


def square_px(camera_T_board: np.ndarray, board: BoardSpec, intrinsics: np.ndarray) -> float:
    """The board's smallest square in the image [px]: the shortest of its four outer edges
    (between the outermost inner corners, projected) over the squares along it; what the
    detector needs at least :attr:`pincal.options.PlanOptions.min_square_px` of."""
    c, r = board.cols, board.rows
    ids = np.array([0, c - 1, c * r - 1, c * (r - 1)])
    P = board.object_points(ids) @ camera_T_board[:3, :3].T + camera_T_board[:3, 3]
    uv = project(P, intrinsics)
    steps = (c - 1, r - 1, c - 1, r - 1)
    return float(min(np.linalg.norm(uv[(k + 1) % 4] - uv[k]) / steps[k] for k in range(4)))
