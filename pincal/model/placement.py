"""The mount: where the sensor and the target sit, and which of them the robot carries.

Every image (or pose row) sees the target in the sensor frame through the chain's root_T_tool:

* ``eye-to-hand`` (the paper's rig: camera fixed, board on the tool)::

      sensor_T_target = camera_T_base . root_T_tool(q) . tool_T_board

* ``eye-in-hand`` (camera on the tool, board fixed in the world)::

      sensor_T_target = camera_T_tool . root_T_tool(q)^-1 . base_T_board

The two 4x4 blocks are called the *sensor* block (camera_T_base, or camera_T_tool) and the
*target* block (tool_T_board, or base_T_board). :class:`Mount` is the only code that composes
them, names them, and turns them into the report's entries (which use ``tool_T_camera`` rather
than camera_T_tool, docs/spec.md section 2) and back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, ModelError
from .geometry import chordal_mean, invert, inverts

MOUNTS = ("eye-to-hand", "eye-in-hand")


@dataclass(frozen=True)
class Target:
    """One target of a tree (capture.yaml ``targets``): its label, the frame it is fixed to
    and, for a tracker (``observations: points``), its markers' starts in that frame."""

    name: str
    frame: str
    points: tuple = field(default=(), compare=False)
    """((marker, (x, y, z) [m] in ``frame``), ...): a tracker's markers on this target, where
    the fit starts them (refined); () for a board. Not part of the rig's identity (a
    calibration's tree holds its fitted markers elsewhere)."""


@dataclass(frozen=True)
class Tree:
    """A rig on a tree (docs/spec.md 1f): several targets, each fixed to a frame of the URDF,
    and a sensor fixed in the world (``sensor_frame`` None) or carried by a frame. Every row
    sees one target::

        sensor_T_target = camera_T_s . root_T_s(q)^-1 . root_T_t(q) . t_T_board

    (s the sensor's frame, the root itself when it is fixed: camera_T_base then; t the target's
    frame). The sensor block is ``camera_T_base`` (fixed) or ``camera_T_sensor`` (carried: the
    inverse of the report's ``sensor_T_camera``); each target's block is ``NAME_T_board``
    (frame_T_board: the board in its frame)."""

    targets: tuple[Target, ...]
    sensor_frame: str | None = None

    @property
    def carried(self) -> bool:
        return self.sensor_frame is not None

    @property
    def sensor_block(self) -> str:
        return "camera_T_sensor" if self.carried else "camera_T_base"

    def target_block(self, k: int) -> str:
        return f"{self.targets[k].name}_T_board"

    @property
    def frames(self) -> tuple[str, ...]:
        """Every frame whose path joins the chain: the targets' and the sensor's."""
        return tuple(t.frame for t in self.targets) + ((self.sensor_frame,) if self.carried
                                                       else ())

    def index(self, name: str) -> int:
        return next(k for k, t in enumerate(self.targets) if t.name == name)

    def to_report(self, sensor: np.ndarray, targets) -> dict:
        """The report's entries: the sensor (``camera_T_base``, or ``sensor_frame`` and
        ``sensor_T_camera``) and ``targets`` [{name, frame, frame_T_board}] [m]."""
        out = ({"sensor_frame": self.sensor_frame,
                "sensor_T_camera": invert(np.asarray(sensor, float)).tolist()} if self.carried
               else {"camera_T_base": np.asarray(sensor, float).tolist()})
        out["targets"] = [{"name": t.name, "frame": t.frame,
                           "frame_T_board": np.asarray(G, float).tolist()}
                          for t, G in zip(self.targets, targets, strict=True)]
        return out

    def from_report(self, entry: dict, where) -> tuple[np.ndarray, np.ndarray]:
        """(sensor block 4x4, target blocks (T, 4, 4)) of a report's entry."""
        try:
            S = (invert(np.array(entry["sensor_T_camera"], float)) if self.carried
                 else np.array(entry["camera_T_base"], float))
            by = {t["name"]: np.array(t["frame_T_board"], float) for t in entry["targets"]}
            G = np.array([by[t.name] for t in self.targets])
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{where}: not a pincal report.json of this tree ({exc})",
                             culprit=str(where)) from None
        return S, G

    def to_dict(self) -> dict:
        return {"targets": [{"name": t.name, "frame": t.frame,
                             **({"points": {m: list(p) for m, p in t.points}} if t.points
                                else {})} for t in self.targets],
                "sensor_frame": self.sensor_frame}

    @classmethod
    def from_dict(cls, d: dict) -> Tree:
        return cls(tuple(Target(t["name"], t["frame"],
                                tuple((str(m), tuple(float(v) for v in p))
                                      for m, p in (t.get("points") or {}).items()))
                         for t in d["targets"]), d.get("sensor_frame"))

    def marker_target(self, marker: str) -> int | None:
        """The index of the target carrying ``marker`` (points), None for no target."""
        return next((k for k, t in enumerate(self.targets)
                     if any(m == marker for m, _ in t.points)), None)


@dataclass(frozen=True)
class Mount:
    """One of :data:`MOUNTS`, with its frame names and its composition."""

    name: str = "eye-to-hand"

    def __post_init__(self):
        if self.name not in MOUNTS:
            raise ModelError(f"unknown mount '{self.name}'; valid: {', '.join(MOUNTS)}")

    @property
    def in_hand(self) -> bool:
        """The sensor rides on the tool (the target is fixed in the world)."""
        return self.name == "eye-in-hand"

    @property
    def sensor_block(self) -> str:
        """Name of the sensor block in the parameter vector."""
        return "camera_T_tool" if self.in_hand else "camera_T_base"

    @property
    def target_block(self) -> str:
        """Name of the target block in the parameter vector."""
        return "base_T_board" if self.in_hand else "tool_T_board"

    @property
    def report_keys(self) -> tuple[str, str]:
        """The report's names of the two placements (docs/spec.md section 2)."""
        return ("tool_T_camera", "base_T_board") if self.in_hand else ("camera_T_base",
                                                                        "tool_T_board")

    # ------------------------------------------------------------ composition
    def compose(self, sensor: np.ndarray, root_T_tool: np.ndarray,
                target: np.ndarray) -> np.ndarray:
        """sensor_T_target (N, 4, 4) [m] from the blocks and root_T_tool (N, 4, 4)."""
        F = np.asarray(root_T_tool, float)
        return sensor @ (inverts(F) if self.in_hand else F) @ target

    def chain_side(self, sensor: np.ndarray, root_T_tool: np.ndarray):
        """What carries a world twist xi of root_T_tool into sensor_T_target, and its sign:
        ``(A, s)`` with ``d(sensor_T_target) = s Ad(A) . xi``. Eye-to-hand A is the sensor
        block (4, 4), the same for every image, and s = +1; eye-in-hand a left twist of
        root_T_tool is a right twist, negated, of its inverse: A = sensor . root_T_tool^-1
        (N, 4, 4), s = -1."""
        if self.in_hand:
            return sensor @ inverts(np.asarray(root_T_tool, float)), -1.0
        return np.asarray(sensor, float), 1.0

    def moving_block(self, fixed_side: np.ndarray, root_T_tool: np.ndarray,
                     sensor_T_target) -> tuple[np.ndarray, np.ndarray]:
        """(sensor block, target block) from the fixed side and measured sensor_T_target: the
        block the robot carries is the (chordal) mean over the observations of what the chain
        leaves: a start for least squares. ``fixed_side`` is camera_T_base eye-to-hand,
        board_T_base eye-in-hand."""
        F = np.asarray(root_T_tool, float)
        if self.in_hand:
            base_T_board = invert(fixed_side)
            sensor = chordal_mean(np.asarray(sensor_T_target, float) @ fixed_side @ F)
            return sensor, base_T_board
        target = chordal_mean(inverts(fixed_side @ F) @ np.asarray(sensor_T_target, float))
        return np.asarray(fixed_side, float), target

    # ------------------------------------------------------------ the report's names
    def to_report(self, sensor: np.ndarray, target: np.ndarray) -> dict:
        """{camera_T_base, tool_T_board} or {tool_T_camera, base_T_board} as lists [m]."""
        a, b = self.report_keys
        S = invert(sensor) if self.in_hand else np.asarray(sensor, float)
        return {a: S.tolist(), b: np.asarray(target, float).tolist()}

    def from_report(self, entry: dict, where) -> tuple[np.ndarray, np.ndarray]:
        """(sensor block, target block) 4x4 from a report's entry (or its 'classic' one)."""
        a, b = self.report_keys
        try:
            S = np.array(entry[a], float)
            G = np.array(entry[b], float)
            if S.shape != (4, 4) or G.shape != (4, 4):
                raise ModelError(f"{a} and {b} must be 4x4")
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{where}: not a pincal report.json of a {self.name} rig ({exc})",
                             culprit=str(where)) from None
        return (invert(S) if self.in_hand else S), G

    def from_guess(self, guess: dict | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(sensor block, target block) of capture.yaml's ``initial_guess`` (None where not
        given)."""
        g = guess or {}
        a, b = self.report_keys
        S = g.get(a)
        if S is not None and self.in_hand:
            S = invert(S)
        return S, g.get(b)
