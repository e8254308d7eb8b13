"""The paper's 36 parameters (Eq. 6): classic D-H offsets, camera_T_base, and the board's (dx, dy).

``--params paper`` solves over

* (Δθ_i, Δd_i, Δa_i, Δα_i) of every classic D-H row of the chain (4 n; 28 for offset7);
* the 6 of camera_T_base (Eq. 4), as a twist on its reference;
* (dx, dy), the board's translation in the tool frame (Eq. 5; its rotation and z neglected
  as the paper does: z is d of the last row).

It is a view onto the full parameterisation of :mod:`pincal.model.parameters`: with the D-H frames
F_i of the nominal chain at its zero pose and the joints' own frames J_i, ``U_i = J_i^-1 F_{i-1}``
is a constant transform on link i-1 whose z is joint i's axis. Row i < n then corrects joint
i + 1's placement by

    exp(x_{i+1}) = U_{i+1} . DH_i(nominal)^-1 DH_i(nominal + Δ_i) . U_{i+1}^-1

and row n the tool frame, hence the board: ``tool_T_board = R^-1 DH_n^-1 DH_n' R . T(dx, dy, 0) .
tool_T_board(ref)`` with R the residual frameN_T_tool of the table. The Jacobian is the full
analytic corner Jacobian times d(full)/d(paper), the latter by central differences of this
small map (a few hundred microseconds; checked against end-to-end differences in the tests).
"""

from __future__ import annotations

import numpy as np

from .chain import KinematicModel, invert, log6
from .dh import dh_table
from .parameters import TWIST_LABELS, Block, BlockLayout, ParameterMap

DH_LABELS = ("theta", "d", "a", "alpha")


def _dh(theta, d, a, alpha) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array([[c, -s * ca, s * sa, a * c], [s, c * ca, -c * sa, a * s],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


class PaperParameterMap(BlockLayout):
    """Named paper parameters <-> solver vector, and the map onto the full parameters."""

    kind = "paper"

    def __init__(self, kin: KinematicModel, tool_T_board_ref: np.ndarray):
        n = kin.n
        self.joint_names = tuple(kin.joint_names)
        self.full = ParameterMap(self.joint_names)
        self.has_intrinsics = False
        self.has_tool_points = False
        self.mount, self.sensor, self.target = "eye-to-hand", "camera_T_base", "tool_T_board"
        self.marker_names = ()
        table = dh_table(kin, "classic")
        self.table = table
        frames = [table.root_T_frame0]
        for i in range(n):
            frames.append(frames[-1] @ table.link(i, 0.0))
        J = kin.joint_frames(np.zeros(n))  # root_T_joint at zero (pre = post motion there)
        self._U = [invert(J[i]) @ frames[i] for i in range(n)]  # U_{i+1} in the module's words
        self._nominal = [(table.theta[i], table.d[i], table.a[i], table.alpha[i])
                         for i in range(n)]
        self._R = table.frameN_T_tool
        self._B_ref = np.asarray(tool_T_board_ref, float)
        blocks, start = [], 0
        for nm in self.joint_names:
            blocks.append(Block(nm, "dh", DH_LABELS, start))
            start += 4
        blocks.append(Block("camera_T_base", "camera_T_base", TWIST_LABELS, start))
        start += 6
        blocks.append(Block("tool_T_board", "tool_T_board", ("tx", "ty"), start))
        self._lay_out(blocks)
        self.joint_slice = slice(0, 4 * n)

    # the map onto the full parameters
    def to_full(self, p: np.ndarray) -> np.ndarray:
        """Full parameter vector (joint twists, camera twist, board twist) of paper vector p."""
        p = np.asarray(p, float)
        n = len(self.joint_names)
        x = self.full.zeros()
        corr = np.zeros((n, 6))
        A_last = np.eye(4)
        for i in range(n):
            nom = self._nominal[i]
            dlt = p[4 * i:4 * i + 4]
            A = invert(_dh(*nom)) @ _dh(*(np.array(nom) + dlt))
            if i < n - 1:
                U = self._U[i + 1]
                corr[i + 1] = log6(U @ A @ invert(U))
            else:
                A_last = A
        x = self.full.with_joint_corrections(x, corr)
        x[self.full.slice("camera_T_base")] = p[self.slice("camera_T_base")]
        dx, dy = p[self.slice("tool_T_board")]
        T = np.eye(4)
        T[0, 3], T[1, 3] = dx, dy
        board = invert(self._R) @ A_last @ self._R @ T @ self._B_ref
        x[self.full.slice("tool_T_board")] = log6(invert(self._B_ref) @ board)
        return x

    def full_jacobian(self, p: np.ndarray, h: float = 1e-7) -> np.ndarray:
        """d(full vector)/d(paper vector) (full size, 4 n + 8), central differences."""
        G = np.empty((self.full.size, self.size))
        for k in range(self.size):
            e = np.zeros(self.size)
            e[k] = h
            G[:, k] = (self.to_full(p + e) - self.to_full(p - e)) / (2 * h)
        return G

    def from_full_start(self, kin: KinematicModel, corrections: np.ndarray) -> np.ndarray:
        """Paper vector whose D-H rows match a corrected chain's classic D-H (camera and board
        offsets zero): a start for the paper's fine stage from the rough model."""
        cor = dh_table(kin.with_corrections(corrections), "classic")
        p = self.zeros()
        wrap = lambda v: (v + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
        for i in range(len(self.joint_names)):
            nom = np.array(self._nominal[i])
            now = np.array([cor.theta[i], cor.d[i], cor.a[i], cor.alpha[i]])
            dlt = now - nom
            dlt[[0, 3]] = wrap(dlt[[0, 3]])
            p[4 * i:4 * i + 4] = dlt
        return p
