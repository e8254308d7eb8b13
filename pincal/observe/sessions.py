"""Several capture folders in one fit: each a session with its own sensor and target placement.

``fit ROBOT A/ B/ C/`` observes each folder and merges the records into one
(:func:`merge_sessions`): the rows of A, then of B, then of C, each row's name prefixed with
its session's label (``B/p00.png``), and :attr:`Observations.sessions` saying which rows are
whose. The robot is one: its kinematics are shared by every session, while the camera (or
tracker) and the board may have moved between sessions (a sensor and a target block per
session in the parameter vector, :class:`pincal.model.parameters.ParameterMap`).

What the sessions must share, else bad input naming the folder: the kind of observation, the
mount, the tool frame, the joint columns (in any order), the board, for points the markers, a
tree's targets, sensor frame and boards (its rows keep their targets). The
camera: folders whose capture.yaml ``camera: {name: ...}`` agree (or that none of them name)
are one camera with one set of intrinsics: those of the first folder of that name (its
capture.yaml, or calibrated from its intrinsics/ and robot images), with which those sessions'
boards are located; the fit refines them on all the sessions' images when it refines
intrinsics. Folders of different cameras (two cameras seeing the same poses are two sessions)
each keep their camera's intrinsics, held in the fit.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..inputs.captures import Capture
from ..inputs.measurements import PointTable, PoseTable
from .record import Observations, SessionRecord, observe


def _clean(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", name) or "session"


def session_labels(sources, given=None) -> tuple[str, ...]:
    """Unique short labels of capture folders: capture.yaml's ``session`` where ``given`` has
    one (two folders giving the same label are bad input), else each folder's name (characters
    other than letters, digits, '_' and '-' made '_'); where the names are alike
    (``s1/captures``, ``s2/captures``) their parents' (``s1``, ``s2``); numbered where those
    are alike too."""
    given = list(given or [None] * len(sources))
    named = [g for g in given if g]
    if len(set(named)) < len(named):
        dup = next(g for g in named if named.count(g) > 1)
        raise InputError(f"two capture folders give the session label '{dup}' (capture.yaml "
                         "session:); a label names one session", culprit=dup)
    if named:
        rest = [i for i, g in enumerate(given) if not g]
        auto = session_labels([sources[i] for i in rest]) if rest else ()
        out = list(given)
        for i, lab in zip(rest, auto, strict=True):
            while lab in named:
                lab += "_"
            out[i] = lab
        return tuple(_clean(v) for v in out)
    paths = [Path(str(src)).resolve() for src in sources]
    names = [_clean(p.name) for p in paths]
    if len(set(names)) < len(names):
        parents = [_clean(p.parent.name) for p in paths]
        if len(set(parents)) == len(parents):
            return tuple(parents)
    out, seen = [], {}
    for base in names:
        n = seen.get(base, 0) + 1
        seen[base] = n
        out.append(base if n == 1 else f"{base}_{n}")
    # a numbered label can meet a folder of that name: number those again
    while len(set(out)) < len(out):
        dup = next(lab for lab in out if out.count(lab) > 1)
        out[len(out) - 1 - out[::-1].index(dup)] += "_"
    return tuple(out)


def check_alike(captures: list[Capture]) -> None:
    """Refuse sessions that cannot be one robot's: the first folder is the reference."""
    first = captures[0]
    for c in captures[1:]:
        for what, a, b in (("observations", first.observations, c.observations),
                           ("mount", first.mount, c.mount),
                           ("tool_frame", first.tool_frame, c.tool_frame)):
            if a != b:
                raise InputError(f"{c.yaml_path}: {what} '{b}' differs from '{a}' in "
                                 f"{first.yaml_path}: the sessions of one fit are one robot "
                                 f"with one {what}", culprit=str(c.yaml_path))
        if set(c.joint_header) != set(first.joint_header):
            extra = sorted(set(c.joint_header) ^ set(first.joint_header))
            raise InputError(f"{c.csv_path}: its joint columns differ from {first.csv_path}'s "
                             f"(not in both: {', '.join(extra)})", culprit=str(c.csv_path))
        if c.tree != first.tree:
            raise InputError(f"{c.yaml_path}: its targets and sensor_frame differ from "
                             f"{first.yaml_path}'s: the sessions of a tree are one robot with "
                             "the same targets", culprit=str(c.yaml_path))
        if first.tree is not None and c.boards != first.boards:
            raise InputError(f"{c.yaml_path}: the targets' boards differ from "
                             f"{first.yaml_path}'s; the same boards are seen in every session",
                             culprit=str(c.yaml_path))
        if first.observations == "images":
            if c.board != first.board:
                raise InputError(f"{c.yaml_path}: the board differs from {first.yaml_path}'s; "
                                 "one board is seen in every session", culprit=str(c.yaml_path))
            same = next(f for f in captures if camera_name(f) == camera_name(c))
            if same is not c:  # one camera in several folders: the same image size and K
                if same.camera.image_size != c.camera.image_size:
                    raise InputError(f"{c.yaml_path}: camera.image_size {c.camera.image_size} "
                                     f"is not {same.camera.image_size} of {same.yaml_path}, "
                                     f"for the same camera ('{camera_name(c)}')",
                                     culprit=str(c.yaml_path))
                for key in ("K", "dist"):
                    a, b = getattr(same.camera, key), getattr(c.camera, key)
                    if a is not None and b is not None and not np.allclose(a, b):
                        raise InputError(f"{c.yaml_path}: camera.{key} differs from "
                                         f"{same.yaml_path}'s, for the same camera "
                                         f"('{camera_name(c)}'): give one camera's intrinsics "
                                         "once, or name the cameras apart (camera.name)",
                                         culprit=str(c.yaml_path))
        if (first.observations == "points" and first.tree is None
                and c.measured.markers != first.measured.markers):
            raise InputError(f"{c.csv_path}: markers {', '.join(c.measured.markers)} are not "
                             f"{', '.join(first.measured.markers)} of {first.csv_path}",
                             culprit=str(c.csv_path))


def camera_name(capture: Capture) -> str | None:
    """capture.yaml's camera.name (None when not given)."""
    return getattr(capture.camera, "name", None) if capture.camera is not None else None


def observe_sessions(captures: list[Capture], progress_factory=None, **kwargs) -> Observations:
    """One record of several capture folders (:func:`observe` each, the later ones located with
    the first one's intrinsics), merged (:func:`merge_sessions`)."""
    check_alike(captures)
    records, found = [], {}
    for c in captures:
        more = dict(kwargs)
        name = camera_name(c)
        known = found.get(name)
        if c.observations == "images" and known is not None and more.get("intrinsics") is None:
            more["intrinsics"] = (known.K, known.dist)
            # this folder's own intrinsics are not calibrated: no warning that they will be
            c = replace(c, warnings=tuple(w for w in c.warnings
                                          if not w.startswith(f"{c.yaml_path}: no camera.K")))
        r = observe(c, progress_factory, **more)
        if r.kind == "images":
            if known is not None and kwargs.get("intrinsics") is None:
                r = replace(r, camera=known)  # that camera's intrinsics, as they were found
            found.setdefault(name, r.camera)
        records.append(r)
    return merge_sessions(records, [camera_name(c) for c in captures],
                          [c.session for c in captures])


def _prefixed(label: str, name: str) -> str:
    return f"{label}/{name}"


def merge_sessions(records: list[Observations], camera_names=None,
                   labels=None) -> Observations:
    """One record of sessions' records (alike: :func:`check_alike`), rows in session order.
    Joint columns are put in the first record's order; the record's intrinsics are the first
    record's, and with several cameras (``camera_names`` that differ) each session keeps its
    own. ``labels``: capture.yaml's ``session`` per record, or None (:func:`session_labels`)."""
    names_of = list(camera_names or [None] * len(records))
    several = records[0].kind == "images" and len(set(names_of)) > 1
    first = records[0]
    labels = session_labels([r.source for r in records], labels)
    header = first.joint_header
    names, tables, images, warnings, sessions = [], [], [], [], []
    for lab, r in zip(labels, records, strict=True):
        cols = [r.joint_header.index(h) for h in header]
        names += [_prefixed(lab, n) for n in r.names]
        tables.append(r.joint_table[:, cols])
        images += [replace(d, image=_prefixed(lab, d.image)) for d in r.images]
        warnings += [f"{lab}: {w}" for w in r.warnings]
        sessions.append(SessionRecord(lab, r.source, r.n_rows, r.initial_guess,
                                      names_of[len(sessions)] if several else None,
                                      r.camera if several else None))
    table = None
    if isinstance(first.table, PoseTable):
        stds = (None if all(r.table.stds is None for r in records) else np.vstack(
            [r.table.stds if r.table.stds is not None else np.full((r.n_rows, 6), np.nan)
             for r in records]))  # a session without the columns: its stated noise
        table = PoseTable(tuple(names), np.concatenate([r.table.poses for r in records]), header,
                          np.vstack(tables), stds)
    elif isinstance(first.table, PointTable):
        offsets = np.cumsum([0] + [r.n_rows for r in records])[:-1]
        # a tree's sessions may each see other targets' markers (the left arm one day, the
        # right the next): the markers of all, each session's indices into them
        markers = tuple(dict.fromkeys(m for r in records for m in r.table.markers))
        table = PointTable(tuple(names), header, np.vstack(tables), markers,
                           np.concatenate([r.table.pose_index + o
                                           for r, o in zip(records, offsets, strict=True)]),
                           np.concatenate([np.array([markers.index(r.table.markers[i])
                                                     for i in r.table.marker_index], int)
                                           for r in records]),
                           np.vstack([r.table.points for r in records]),
                           None if all(r.table.stds is None for r in records) else np.vstack(
                               [r.table.stds if r.table.stds is not None
                                else np.full((len(r.table.points), 3), np.nan)
                                for r in records]))
    tree = ({} if first.tree is None else
            {"row_target": np.concatenate([np.asarray(r.row_target, int) for r in records])})
    return replace(first, source=" + ".join(r.source for r in records), joint_header=header,
                   names=tuple(names), joint_table=np.vstack(tables), initial_guess=None,
                   warnings=tuple(warnings), images=tuple(images), table=table,
                   intrinsics_images=first.intrinsics_images, sessions=tuple(sessions), **tree)
