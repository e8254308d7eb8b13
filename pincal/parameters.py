"""The map between named calibration parameters and the solver vector.

The vector is a concatenation of blocks, each a small correction on a reference value:

* ``<joint>.{tx,ty,tz,rx,ry,rz}`` for every chain joint: the twist ``x_j`` of
  ``parent_M_j = parent_M_j(nominal) . exp(x_j)`` ([m] then [rad]; see :mod:`pincal.model`);
* ``camera_T_base.{...}``: ``camera_T_base = camera_T_base(ref) . exp(x_c)``;
* ``tool_T_board.{...}``: ``tool_T_board = tool_T_board(ref) . exp(x_b)``;
* ``intrinsics.{fx,fy,cx,cy,k1,k2,p1,p2,k3}`` (optional): added to the reference intrinsics.

:class:`ParameterMap` is the only code that knows where a parameter sits in the vector; every
other module asks it for blocks by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import INTRINSIC_NAMES
from .model import exp6

TWIST_LABELS = ("tx", "ty", "tz", "rx", "ry", "rz")
"""Components of a 6-D correction: translation [m] along, then rotation [rad] about x, y, z."""


@dataclass(frozen=True)
class Block:
    """A contiguous run of the solver vector."""

    name: str
    """'<joint name>', 'camera_T_base', 'tool_T_board' or 'intrinsics'."""
    kind: str
    """'joint', 'camera_T_base', 'tool_T_board' or 'intrinsics'."""
    labels: tuple[str, ...]
    """Component names within the block."""
    start: int
    """Index of the first component in the vector."""

    @property
    def size(self) -> int:
        return len(self.labels)

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.size)


class BlockLayout:
    """Blocks laid end to end: names, slices and lookups shared by every parameter map."""

    def _lay_out(self, blocks: list[Block]) -> None:
        self.blocks: tuple[Block, ...] = tuple(blocks)
        self.size = sum(b.size for b in blocks)
        self._by_name = {b.name: b for b in blocks}
        if len(self._by_name) != len(blocks):
            raise ValueError("a joint is named like a calibration block")
        self.names: tuple[str, ...] = tuple(f"{b.name}.{lab}" for b in blocks for lab in b.labels)

    def block(self, name: str) -> Block:
        return self._by_name[name]

    def slice(self, name: str) -> slice:
        return self._by_name[name].slice

    def index(self, full_name: str) -> int:
        """Vector index of '<block>.<label>'."""
        return self.names.index(full_name)

    def describe(self, i: int) -> tuple[Block, str]:
        """Block and label of vector index i."""
        for b in self.blocks:
            if b.start <= i < b.start + b.size:
                return b, b.labels[i - b.start]
        raise IndexError(i)

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)


class ParameterMap(BlockLayout):
    """Named parameters <-> solver vector, for one chain."""

    def __init__(self, joint_names: tuple[str, ...] | list[str], intrinsics: bool = False):
        self.joint_names = tuple(joint_names)
        blocks, start = [], 0
        for nm in self.joint_names:
            blocks.append(Block(nm, "joint", TWIST_LABELS, start))
            start += 6
        for nm in ("camera_T_base", "tool_T_board"):
            blocks.append(Block(nm, nm, TWIST_LABELS, start))
            start += 6
        if intrinsics:
            blocks.append(Block("intrinsics", "intrinsics", INTRINSIC_NAMES, start))
            start += len(INTRINSIC_NAMES)
        self._lay_out(blocks)
        self.has_intrinsics = intrinsics
        self.joint_slice = slice(0, 6 * len(self.joint_names))

    # ------------------------------------------------------------ reading the vector
    def joint_corrections(self, x: np.ndarray) -> np.ndarray:
        """Corrections (n, 6) of the chain joints."""
        return np.asarray(x, float)[self.joint_slice].reshape(len(self.joint_names), 6)

    def joint_corrections_by_name(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """{joint name: correction twist (6,)} for the URDF writer."""
        return dict(zip(self.joint_names, self.joint_corrections(x), strict=True))

    def twist(self, x: np.ndarray, name: str) -> np.ndarray:
        """The 6-D correction of block ``name``."""
        return np.asarray(x, float)[self.slice(name)]

    def transform(self, x: np.ndarray, name: str, reference: np.ndarray) -> np.ndarray:
        """reference . exp(x_block) for the 'camera_T_base' or 'tool_T_board' block."""
        return np.asarray(reference, float) @ exp6(self.twist(x, name))

    def intrinsics(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Intrinsics vector (9,): reference plus the block (unchanged without the block)."""
        ref = np.asarray(reference, float)
        if not self.has_intrinsics:
            return ref.copy()
        return ref + np.asarray(x, float)[self.slice("intrinsics")]

    # ------------------------------------------------------------ writing the vector
    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """A vector from {block name: values}; blocks not named are zero."""
        x = self.zeros()
        for name, v in values.items():
            x[self.slice(name)] = np.asarray(v, float).ravel()
        return x

    def with_joint_corrections(self, x: np.ndarray, corrections: np.ndarray) -> np.ndarray:
        out = np.array(x, float)
        out[self.joint_slice] = np.asarray(corrections, float).ravel()
        return out
