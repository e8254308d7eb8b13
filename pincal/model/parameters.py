"""The map between named calibration parameters and the solver vector.

The vector is a concatenation of blocks, each a small correction on a reference value:

* ``<joint>.{tx,ty,tz,rx,ry,rz}`` for every chain joint: the twist ``x_j`` of
  ``parent_M_j = parent_M_j(nominal) . exp(x_j)`` ([m] then [rad]; see :mod:`pincal.model.chain`);
* the sensor block, ``camera_T_base.{...}``: ``camera_T_base = camera_T_base(ref) . exp(x_c)``
  (for ``mount: eye-in-hand`` it is ``camera_T_tool``, the inverse of the report's tool_T_camera);
* the target block, ``tool_T_board.{...}``: ``tool_T_board = tool_T_board(ref) . exp(x_b)``
  (``base_T_board`` for eye-in-hand);
* several sessions (capture folders fitted together, ``sessions`` labels): a sensor and a target
  block per session, named ``camera_T_base@LABEL`` and ``tool_T_board@LABEL``, in session order;
  the chain blocks are shared;
* ``intrinsics.{fx,fy,cx,cy,k1,k2,p1,p2,k3}`` (optional): added to the reference intrinsics;
* ``tool_points.<marker>_{x,y,z}`` (points observations): each marker's position in the target
  frame [m], added to its reference;
* ``compliance.<joint>[@<frame>]`` and ``harmonic.<joint>.{sin1,cos1,sin2,cos2}`` (``--model``):
  the non-geometric terms' coefficients (:mod:`pincal.model.terms`), from zero;
* ``<joint>@LABEL.{tx,...}`` (``--per-session``, several sessions): a joint whose placement
  differs between sessions. The joint's own block is the last session's (the rig as it stands
  now: what calibrated.urdf holds); every earlier session k adds d_jk to it,
  ``parent_M_j = nominal . exp(x_j + d_jk)`` for that session's rows, with only the components
  asked for (all six, or those named). The twist is added before the exponential, so d_jk's
  columns of the Jacobian are x_j's own on the session's rows.

:class:`ParameterMap` is the only code that knows where a parameter sits in the vector; every
other module asks it for blocks by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from .camera import INTRINSIC_NAMES
from .chain import exp6
from .placement import Mount

TWIST_LABELS = ("tx", "ty", "tz", "rx", "ry", "rz")
"""Components of a 6-D correction: translation [m] along, then rotation [rad] about x, y, z."""


@dataclass(frozen=True)
class Block:
    """A contiguous run of the solver vector."""

    name: str
    """'<joint name>', 'camera_T_base', 'tool_T_board', 'camera_T_tool', 'base_T_board',
    'intrinsics' or 'tool_points'."""
    kind: str
    """'joint', the block's name for the sensor and target blocks, 'intrinsics', 'tool_points',
    'session_joint' (a joint's change in an earlier session, ``--per-session``), the terms'
    block names (or 'dh' in the paper's map)."""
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
            raise ModelError("a joint is named like a calibration block")
        self.names: tuple[str, ...] = tuple(f"{b.name}.{lab}" for b in blocks for lab in b.labels)

    def block(self, name: str) -> Block:
        return self._by_name[name]

    def slice(self, name: str) -> slice:
        return self._by_name[name].slice

    def index(self, full_name: str) -> int:
        """Vector index of '<block>.<label>'."""
        return self.names.index(full_name)

    def describe(self, i: int) -> tuple[Block, str]:
        """Block and label of vector index i (a table made at the first call: the fine stage
        asks about a hundred times a fit)."""
        table = self.__dict__.get("_described")
        if table is None:
            table = {b.start + k: (b, lab) for b in self.blocks for k, lab in enumerate(b.labels)}
            self._described = table
        try:
            return table[int(i)]
        except KeyError:
            raise IndexError(i) from None

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)


class ParameterMap(BlockLayout):
    """Named parameters <-> solver vector, for one chain."""

    def __init__(self, joint_names: tuple[str, ...] | list[str], intrinsics: bool = False,
                 mount: str = "eye-to-hand", tool_points: tuple[str, ...] = (),
                 sessions: tuple[str, ...] = (), terms=None, tree=None,
                 per_session: dict | None = None):
        self.joint_names = tuple(joint_names)
        self.mount = mount
        self.tree = tree
        """A :class:`pincal.model.placement.Tree` (several targets; the mount then ``tree``),
        or None."""
        if tree is not None:
            sensor = tree.sensor_block
            per_target = [tree.target_block(k) for k in range(len(tree.targets))]
        else:
            placement = Mount(mount)
            sensor, per_target = placement.sensor_block, [placement.target_block]
        self.n_targets = len(per_target)
        self.sessions = tuple(sessions) if len(sessions) > 1 else ()
        """Session labels (several capture folders in one fit), () for one session."""
        self.sensors = (tuple(f"{sensor}@{s}" for s in self.sessions) if self.sessions
                        else (sensor,))
        """The sensor block of each session, in session order."""
        self.targets = (tuple(f"{t}@{s}" for s in self.sessions for t in per_target)
                        if self.sessions else tuple(per_target))
        """The target blocks: of each session, in session order, its targets in order."""
        self.sensor, self.target = self.sensors[0], self.targets[0]
        """The first session's blocks (the only ones of a one-session, one-target map)."""
        self.marker_names = tuple(tool_points)
        blocks, start = [], 0
        for nm in self.joint_names:
            blocks.append(Block(nm, "joint", TWIST_LABELS, start))
            start += 6
        T = self.n_targets
        for k, s_nm in enumerate(self.sensors):
            blocks.append(Block(s_nm, sensor, TWIST_LABELS, start))
            start += 6
            for t_nm, kind in zip(self.targets[k * T:(k + 1) * T], per_target, strict=True):
                blocks.append(Block(t_nm, kind, TWIST_LABELS, start))
                start += 6
        if intrinsics:
            blocks.append(Block("intrinsics", "intrinsics", INTRINSIC_NAMES, start))
            start += len(INTRINSIC_NAMES)
        if self.marker_names:
            labels = tuple(f"{m}_{c}" for m in self.marker_names for c in "xyz")
            blocks.append(Block("tool_points", "tool_points", labels, start))
            start += len(labels)
        self.terms = terms if terms is not None and len(terms) else None
        """The non-geometric terms (:class:`pincal.model.terms.TermSet`), None for none."""
        term_start = start
        for name, labels in (self.terms.blocks() if self.terms else ()):
            blocks.append(Block(name, name, labels, start))
            start += len(labels)
        self.term_slice = slice(term_start, start)
        self.per_session = {}
        """{joint name: its components (labels, in TWIST_LABELS order)} with a block per earlier
        session (module docstring); {} for none."""
        self.session_blocks: tuple = ()
        """(session k, chain joint index j, component indices into the joint's six, block name)
        of every per-session block."""
        if per_session and self.sessions:
            if tree is not None or self.terms is not None:
                raise ModelError("per-session joints are for a chain's geometric model (not "
                                 "a tree's, nor with --model terms)")
            unknown = [nm for nm in per_session if nm not in self.joint_names]
            if unknown:
                raise ModelError(f"per-session joint '{unknown[0]}' is not on the chain")
            sb = []
            for k, label in enumerate(self.sessions[:-1]):
                for nm in self.joint_names:
                    if nm not in per_session:
                        continue
                    labels = tuple(c for c in TWIST_LABELS if c in per_session[nm])
                    self.per_session[nm] = labels
                    name = f"{nm}@{label}"
                    blocks.append(Block(name, "session_joint", labels, start))
                    start += len(labels)
                    sb.append((k, self.joint_names.index(nm),
                               np.array([TWIST_LABELS.index(c) for c in labels], int), name))
            self.session_blocks = tuple(sb)
        self._lay_out(blocks)
        self.has_intrinsics = intrinsics
        self.has_tool_points = bool(self.marker_names)
        self.joint_slice = slice(0, 6 * len(self.joint_names))

    # ------------------------------------------------------------ reading the vector
    def joint_corrections(self, x: np.ndarray, session: int = -1) -> np.ndarray:
        """Corrections (n, 6) of the chain joints as ``session`` saw them (default the last:
        the rig as it stands now; the joints' own blocks, plus an earlier session's
        per-session blocks)."""
        c = np.asarray(x, float)[self.joint_slice].reshape(len(self.joint_names), 6)
        if not self.session_blocks:
            return c
        k = range(self.n_sessions)[session]
        c = c.copy()
        for s, j, comps, name in self.session_blocks:
            if s == k:
                c[j, comps] += np.asarray(x, float)[self.slice(name)]
        return c

    def session_joint_of(self, name: str) -> tuple[str, str]:
        """(joint, session label) of a per-session block's name."""
        joint, _, label = name.rpartition("@")
        return joint, label

    def joint_corrections_by_name(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """{joint name: correction twist (6,)} for the URDF writer."""
        return dict(zip(self.joint_names, self.joint_corrections(x), strict=True))

    def twist(self, x: np.ndarray, name: str) -> np.ndarray:
        """The 6-D correction of block ``name``."""
        return np.asarray(x, float)[self.slice(name)]

    def transform(self, x: np.ndarray, name: str, reference: np.ndarray) -> np.ndarray:
        """reference . exp(x_block) for the sensor or the target block."""
        return np.asarray(reference, float) @ exp6(self.twist(x, name))

    def tool_points(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Marker positions (K, 3) in the target frame [m]: reference plus the block."""
        ref = np.asarray(reference, float)
        if not self.has_tool_points:
            return ref.copy()
        return ref + np.asarray(x, float)[self.slice("tool_points")].reshape(-1, 3)

    @property
    def n_sessions(self) -> int:
        return len(self.sensors)

    def frame_indices(self) -> np.ndarray:
        """Vector indices of the sensor and target blocks (of every session)."""
        return np.concatenate([np.arange(self.block(nm).start, self.block(nm).start + 6)
                               for nm in (*self.sensors, *self.targets)])

    def target_of(self, session: int, target: int) -> str:
        """The block name of a session's target."""
        return self.targets[session * self.n_targets + target]

    def target_indices(self) -> np.ndarray:
        """Vector indices of the target blocks (of every session)."""
        return np.concatenate([np.arange(self.block(nm).start, self.block(nm).start + 6)
                               for nm in self.targets])

    def intrinsics(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Intrinsics vector (9,): reference plus the block (unchanged without the block)."""
        ref = np.asarray(reference, float)
        if not self.has_intrinsics:
            return ref.copy()
        return ref + np.asarray(x, float)[self.slice("intrinsics")]

    def term_values(self, x: np.ndarray) -> np.ndarray:
        """The non-geometric terms' coefficients (K,) (empty without terms)."""
        return np.asarray(x, float)[self.term_slice]

    # ------------------------------------------------------------ writing the vector
    def with_joint_corrections(self, x: np.ndarray, corrections: np.ndarray) -> np.ndarray:
        out = np.array(x, float)
        out[self.joint_slice] = np.asarray(corrections, float).ravel()
        return out
