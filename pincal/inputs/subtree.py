"""A capture folder of part of a tree, read in the tree's terms.

A tree's calibration (its targets and its sensor, docs/spec.md 1f) is scored (``evaluate``,
``check``) on a folder that holds part of it:

* one of its chains: capture.yaml ``tool_frame`` one target's frame with ``mount:
  eye-to-hand`` (the calibration's sensor fixed in the world): a motion-capture run of the
  torso and one arm, a tracker following one hand; every row is that target's;
* a tree of some of its targets (capture.yaml ``targets``: each one of the calibration's, by
  name and frame; the same ``sensor_frame``).

Its rows become rows of the calibration's tree (:func:`onto_tree`): a row's target is the
calibration's index of its target, a tree's boards (images) are the calibration's. The joints
the folder need not record are those that move none of its targets and not the sensor (the
other arm): a missing column of one of them gets a column of zeros, which moves no row
(``filled``, and the capture's ``unrecorded``); a calibration whose gravity terms see the whole
posture (compliance, lateral: the other arm's weight bends the torso) needs their values, and
:func:`pincal.inputs.offpath.terms_need_posture` says so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from .held import with_columns


@dataclass(frozen=True)
class SubTree:
    """A folder's capture read as rows of a calibration's tree."""

    capture: object
    """The capture, its tree the calibration's (measured rows with their targets); an image
    capture keeps a tree of its own targets for detection (:meth:`observations`)."""
    index: np.ndarray
    """The calibration's index of each of the folder's targets (T_folder,)."""
    filled: tuple[str, ...] = ()
    """The joints the folder has no column of, off the path of its targets and its sensor:
    each a column of zeros."""
    chain: bool = False
    """The folder is one chain of the tree (capture.yaml ``tool_frame``)."""

    def observations(self, obs, tree, boards):
        """The observations of an image folder in the calibration's tree (its boards, one per
        target, ``boards``); measured ones are already."""
        if obs.kind != "images":
            return obs
        return replace(obs, tree=tree, boards=tuple(boards), mount="tree",
                       row_target=self.index[np.asarray(obs.row_target, int)])


def onto_tree(capture, tree, kin, boards=()) -> SubTree | None:
    """``capture`` (:class:`pincal.inputs.captures.Capture`) as rows of ``tree`` (a
    :class:`pincal.model.placement.Tree`) on the tree's chain ``kin``; None when the folder is
    a capture of the whole tree. ``boards``: the calibration's boards (images), to check a
    chain's board against its target's. A folder that is no part of the tree is refused,
    naming what differs."""
    where = str(capture.yaml_path)
    if capture.tree is not None and capture.tree == tree:
        return None
    names = [t.name for t in tree.targets]
    if capture.tree is not None:
        if capture.tree.sensor_frame != tree.sensor_frame:
            raise InputError(f"{where}: sensor_frame '{capture.tree.sensor_frame}' differs from "
                             f"the calibration's '{tree.sensor_frame}'", culprit=where)
        index = []
        for t in capture.tree.targets:
            mine = next((u for u in tree.targets if u.name == t.name), None)
            if mine is None or mine.frame != t.frame:
                raise InputError(
                    f"{where}: target '{t.name}' on '{t.frame}' is none of the calibration's "
                    f"({_targets(tree)})",
                    culprit=where)
            index.append(names.index(t.name))
        index = np.array(index, int)
        seen = [tree.targets[k].frame for k in index]
        chain = False
        if capture.observations == "images" and boards:
            for t, b, k in zip(capture.tree.targets, capture.boards, index, strict=True):
                if b != boards[k]:
                    raise InputError(f"{where}: target '{t.name}''s board differs from the "
                                     "calibration's", culprit=where)
    else:
        if capture.mount != "eye-to-hand" or tree.carried:
            raise InputError(
                f"{where}: mount '{capture.mount}' with tool_frame '{capture.tool_frame}' is no "
                f"chain of the calibration's tree (its sensor "
                + (f"rides on '{tree.sensor_frame}'" if tree.carried else "is fixed") + "): "
                "give the folder the calibration's sensor_frame and the targets it sees "
                "(capture.yaml targets)", culprit=where)
        at = [k for k, t in enumerate(tree.targets) if t.frame == capture.tool_frame]
        if len(at) != 1:
            raise InputError(
                f"{where}: tool_frame '{capture.tool_frame}' is "
                + ("no target's frame" if not at else "the frame of several targets ("
                   + ", ".join(names[k] for k in at) + ")")
                + f" in the calibration's tree ({_targets(tree)})"
                + ("" if not at else ": give the folder capture.yaml targets naming its own"),
                culprit=where)
        index = np.array(at, int)
        seen = [capture.tool_frame]
        chain = True
        if capture.observations == "images":
            mine = boards[at[0]] if len(boards) > at[0] else None
            if mine is not None and capture.board != mine:
                raise InputError(f"{where}: its board differs from target '{names[at[0]]}''s "
                                 "in the calibration", culprit=where)
    frames = seen + ([tree.sensor_frame] if tree.carried else [])
    moved = np.zeros(kin.n, bool)
    for f in frames:
        moved |= kin.supports(f)
    have = set(capture.joint_header)
    off = tuple(cj.name for k, cj in enumerate(kin.chain)
                if not moved[k] and cj.follows is None and cj.name not in have)
    cap = capture
    if off:  # not recorded, like an empty cell off a row's path (pincal.inputs.offpath)
        cap = replace(with_columns(cap, off, np.zeros(len(off))),
                      unrecorded=tuple(cap.unrecorded) + off)
    if cap.observations != "images":
        rt = (np.zeros(len(cap.joint_table), int) if chain
              else np.asarray(cap.row_target, int))
        cap = replace(cap, tree=tree, mount="tree", row_target=index[rt])
    elif chain:  # detected as a tree of its one target, then remapped (:meth:`observations`)
        from ..model.placement import Tree

        cap = replace(cap, tree=Tree((tree.targets[int(index[0])],), None), mount="tree",
                      boards=(cap.board,))
    return SubTree(cap, index, off, chain)


def _targets(tree) -> str:
    return ", ".join(f"{t.name} on {t.frame}" for t in tree.targets)
