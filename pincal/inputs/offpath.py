"""A tree's rows with joints not recorded: empty cells off the row's own path.

A tracker's (or pose sensor's) row of a tree measures one target (docs/spec.md 1f); the joints
that move neither that target nor the sensor do not change it (the other arm, for a row of this
hand). poses.csv and points.csv of a tree may leave their cells empty. :func:`filled` checks
every empty cell against the tree's chain: one on the row's path (a joint that moves its target
or the sensor) is refused naming the row and the joint; the others become 0, which moves
nothing the row sees. The joints so filled are named (``Capture.unrecorded``): a gravity model
(compliance, lateral) takes the torque of the whole posture, which a joint not recorded would
invent, so :func:`need_posture` refuses one unless capture.yaml ``held_joints`` gives them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import CaptureError, InputError


def filled(capture, kin):
    """``capture`` with its empty joint cells (NaN) off each row's path set to 0 and the
    joints so filled named in ``unrecorded`` (the module docstring); one on a row's path is bad
    input naming the file, the row and the joint. ``kin``: the tree's chain."""
    table = np.asarray(capture.joint_table, float)
    if not np.isnan(table).any():
        return capture
    where = str(capture.csv_path)
    if capture.tree is None or capture.row_target is None:
        i, c = np.argwhere(np.isnan(table))[0]
        raise CaptureError(where, f"row '{capture.images[i]}' has no value of joint "
                           f"'{capture.joint_header[c]}' (an empty cell)",
                           column=capture.joint_header[c])
    tree = capture.tree
    sensor = kin.supports(tree.sensor_frame) if tree.carried else np.zeros(kin.n, bool)
    moves = np.array([kin.supports(t.frame) | sensor for t in tree.targets])
    chain = {cj.name: k for k, cj in enumerate(kin.chain)}
    rt = np.asarray(capture.row_target, int)
    names = []
    for c, name in enumerate(capture.joint_header):
        empty = np.isnan(table[:, c])
        if not empty.any():
            continue
        k = chain.get(name)
        on = empty & (moves[rt, k] if k is not None else False)
        if np.any(on):
            i = int(np.flatnonzero(on)[0])
            raise CaptureError(where, f"row '{capture.images[i]}' has no value of joint "
                               f"'{name}', which moves its target "
                               f"'{tree.targets[rt[i]].name}'" + (" or the sensor" if
                                                                  tree.carried else "")
                               + ": only a joint off the row's path may be left empty",
                               column=name)
        if k is not None:
            names.append(name)
    zero = np.nan_to_num(table, nan=0.0)
    measured = capture.measured
    if measured is not None and hasattr(measured, "joint_table"):
        measured = replace(measured, joint_table=np.nan_to_num(
            np.asarray(measured.joint_table, float), nan=0.0))
    return replace(capture, joint_table=zero, measured=measured,
                   unrecorded=tuple(dict.fromkeys((*capture.unrecorded, *names))))


GRAVITY_MODELS = ("compliance", "lateral", "full", "auto")
"""The ``--model`` values whose terms take gravity's torque over the whole posture (auto may
choose one)."""


def need_posture(captures, model: str) -> None:
    """Refuse a gravity model (:data:`GRAVITY_MODELS`) on captures with joints not recorded
    (``unrecorded``): their torque would be that of a posture nobody measured."""
    if model not in GRAVITY_MODELS:
        return
    for c in captures:
        gone = getattr(c, "unrecorded", ())
        if gone:
            raise InputError(
                f"{c.csv_path}: --model {model} takes gravity's torque over the whole posture, "
                f"and its rows leave {', '.join(gone[:4])}{', ...' if len(gone) > 4 else ''} "
                "empty: fill in their readings (or, for joints that stood still, drop their "
                "columns and give capture.yaml held_joints: {NAME: value}), or fit --model "
                "geometric or harmonic", culprit=str(c.csv_path))


def terms_need_posture(names, terms, kin, where: str) -> None:
    """Refuse a calibration's gravity terms (``terms``, a :class:`pincal.model.terms.TermSet`
    on the tree ``kin``, or None) on rows whose joints ``names`` were not recorded: terms from
    the inertias take the torque of the whole posture, those of a unit weight at a frame the
    posture of that frame's path."""
    if not names or terms is None:
        return
    gone = np.array([cj.name in names for cj in kin.chain])
    gravity = [t for t in terms.terms if t.block in ("compliance", "lateral")
               and (t.weight is None or np.any(kin.supports(t.weight) & gone))]
    if gravity:
        names = list(names)
        raise InputError(
            f"{where}: the calibration's {gravity[0].block} terms take gravity's torque over "
            f"the whole posture, and the folder does not record "
            f"{', '.join(names[:4])}{', ...' if len(names) > 4 else ''}: give their "
            "values (capture.yaml held_joints: {NAME: value}), or score a fit without them "
            "(fit --model geometric)", culprit=where)
