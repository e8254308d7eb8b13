"""The 3D accuracy of a calibration against a known truth (the held-out errors on other
captures are :func:`pincal.commands.evaluate.evaluate`'s).

* robot-frame board-corner error (benchmarks, simulated truth only): the corners of the board
  in the root frame by the calibrated model and by the true robot, after the one rigid
  alignment of the root frame that a camera cannot see (Kabsch on all corners).
"""

from __future__ import annotations

import numpy as np

from ..model.chain import KinematicModel
from ..model.geometry import rigid_fit


def robot_frame_corner_error(kin_a: KinematicModel, tool_T_board_a, kin_b: KinematicModel,
                             tool_T_board_b, joint_values, board_points) -> np.ndarray:
    """Distances [m] between board corners in the root frame by model a and by model b (the
    truth), after aligning a's root frame on b's."""
    Ta = kin_a.forward(joint_values) @ tool_T_board_a
    Tb = kin_b.forward(joint_values) @ tool_T_board_b
    Pa = np.concatenate([board_points @ T[:3, :3].T + T[:3, 3] for T in Ta])
    Pb = np.concatenate([board_points @ T[:3, :3].T + T[:3, 3] for T in Tb])
    G = rigid_fit(Pa, Pb)
    return np.linalg.norm(Pa @ G[:3, :3].T + G[:3, 3] - Pb, axis=1)
