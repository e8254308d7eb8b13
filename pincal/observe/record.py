"""Observation: a capture folder -> one serialisable record of everything a fit sees.

Whatever the capture holds, the fit is handed one :class:`Observations` record:

* the rig: kind of observation (``images``, ``poses`` or ``points``), mount, tool frame, and
  capture.yaml's ``initial_guess``;
* per robot row (an image, or a pose row): its name, the joint readings [rad or m] in the
  capture's column order, and whether it is usable (and why not);
* images: the board, the intrinsics as found (K, dist, image size, RMS [px], per-intrinsic std,
  where they came from), per image the corner ids, pixels [px], solvePnP's camera_T_board [m]
  and its RMS [px], and the intrinsics views (:mod:`pincal.observe.detection`, the OpenCV stage);
* poses: the measured sensor_T_target [m] per row and the stated noise (position [m],
  orientation [rad]);
* points: the marker names and each measured point [m] with its row and marker, and the noise.

``observations.json`` (docs/spec.md section 2) is this record as JSON (floats written with Python's
``repr``, so they read back bit for bit): ``fit ROBOT --observations observations.json`` reruns
any fit without the images or CSVs, to the same result.

The record also says what the fine stage takes of it: :meth:`Observations.chain_data` (the
rows the fit uses, as the chain model's observations). The rough stage reads what it measures
the joint axes from itself (:func:`pincal.identify.rough.rough_records`): this stage comes
before it and knows nothing of it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..board import BoardSpec
from ..errors import CaptureError
from ..inputs.captures import Capture, parse_board, parse_guess
from ..inputs.measurements import PointTable, PoseTable
from ..model.camera import Intrinsics
from ..model.observations import CornerObservations, PointObservations, PoseObservations
from ..model.placement import MOUNTS, Mount, Tree
from .detection import DetectionRecord, detect_capture

FORMAT = "pincal observations 1"
"""The ``format`` key of observations.json."""
KINDS = ("images", "poses", "points")


@dataclass(frozen=True)
class CameraRecord:
    """The intrinsics as the observation stage found them."""

    K: np.ndarray
    """Camera matrix [px]. Shape (3, 3)."""
    dist: np.ndarray
    """OpenCV distortion (k1, k2, p1, p2, k3). Shape (5,)."""
    image_size: tuple[int, int]
    """(width, height) [px]."""
    rms_px: float | None = None
    """calibrateCamera's reprojection RMS [px] (None: given, not calibrated)."""
    std: dict | None = None
    """Per-intrinsic std from calibrateCamera [px or unitless]."""
    source: str = "capture.yaml"
    """'capture.yaml', 'given', 'intrinsics images', 'robot images' or 'intrinsics and robot
    images'."""
    covariance: np.ndarray | None = None
    """(9, 9) of (fx, fy, cx, cy, k1, k2, p1, p2, k3) from the calibration (None: given)."""
    views_left_out: tuple = ()
    """Images (robot images by name, intrinsics/NAME) whose view the calibration left out."""

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics(self.K, self.dist, self.image_size)


@dataclass(frozen=True)
class ChainData:
    """The rows a fit uses, as the chain model's observations."""

    observations: object
    """CornerObservations, PoseObservations or PointObservations over the used rows (their
    image index k is the k-th used row)."""
    rows: np.ndarray
    """Record row of each used row. Shape (N_used,)."""
    unit_ids: np.ndarray
    """Per residual unit: the corner id (images), the row (poses) or the marker (points)."""


@dataclass(frozen=True)
class SessionRecord:
    """One capture folder of several fitted together (a session: its own sensor and target
    placement, the robot's kinematics shared)."""

    label: str
    """Short name: the folder's name (made unique), used in parameter names
    (``camera_T_base@LABEL``) and before each row's name (``LABEL/p00.png``)."""
    source: str
    """The capture folder, as given."""
    rows: int
    """How many rows of the record are this session's (the sessions' rows follow each other
    in session order)."""
    initial_guess: dict | None = None
    """This folder's capture.yaml initial_guess."""
    camera_name: str | None = None
    """capture.yaml's camera.name (sessions whose names agree are one camera)."""
    camera: CameraRecord | None = None
    """Its camera's intrinsics as found (images; None: the record's ``camera``)."""


def _camera_json(c: CameraRecord) -> dict:
    return {"K": c.K.tolist(), "dist": c.dist.tolist(), "image_size": list(c.image_size),
            "rms_px": c.rms_px, "std": c.std, "source": c.source,
            "covariance": None if c.covariance is None else c.covariance.tolist(),
            "views_left_out": list(c.views_left_out)}


def _camera_record(c: dict) -> CameraRecord:
    cov = c.get("covariance")
    return CameraRecord(np.array(c["K"], float).reshape(3, 3),
                        np.array(c["dist"], float).reshape(5),
                        tuple(int(v) for v in c["image_size"]), c.get("rms_px"), c.get("std"),
                        str(c.get("source", "")),
                        None if cov is None else np.array(cov, float).reshape(9, 9),
                        tuple(str(v) for v in c.get("views_left_out", ())))


def json_lines(d: dict) -> str:
    """A dict as JSON with one line per top-level key and, for a list of records, one line per
    record."""
    parts = []
    for k, v in d.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            body = ",\n  ".join(json.dumps(x) for x in v)
            parts.append(f"{json.dumps(k)}: [\n  {body}\n ]")
        else:
            parts.append(f"{json.dumps(k)}: {json.dumps(v)}")
    return "{\n " + ",\n ".join(parts) + "\n}\n"


@dataclass(frozen=True)
class Observations:
    """Everything a fit sees, of one capture (see the module docstring)."""

    kind: str
    """'images', 'poses' or 'points'."""
    source: str
    """The capture folder the record was made from, as given."""
    tool_frame: str
    mount: str
    joint_header: tuple[str, ...]
    """Joint columns, in the capture's order."""
    names: tuple[str, ...]
    """Per row: image file name, or row id."""
    joint_table: np.ndarray
    """Joint readings (N, len(joint_header)) [rad or m]."""
    initial_guess: dict | None = None
    warnings: tuple[str, ...] = ()
    """What the capture reader noticed (shown in the summary and the report)."""
    board: BoardSpec | None = None
    camera: CameraRecord | None = None
    images: tuple[DetectionRecord, ...] = ()
    """Per row (images): what detection found."""
    intrinsics_images: tuple[DetectionRecord, ...] = ()
    table: PoseTable | PointTable | None = None
    """The measured poses or points (poses, points)."""
    position_std: float | None = None
    """Stated noise of each measured coordinate [m] (poses, points)."""
    orientation_std: float | None = None
    """Stated noise of each measured rotation-vector component [rad] (poses)."""
    sessions: tuple[SessionRecord, ...] = ()
    """Several capture folders fitted together (:func:`merge_sessions`), () for one."""
    tree: object = None
    """A tree's rig (:class:`pincal.model.placement.Tree`: its targets and sensor frame); None
    for one target. Each row is then one target in one image (``IMAGE@TARGET``)."""
    boards: tuple = ()
    """A tree's boards, one per target (images)."""
    row_target: np.ndarray | None = None
    """A tree's target of each row (index into ``tree.targets``). Shape (N,)."""
    tolerances: dict | None = None
    """capture.yaml's ``tolerances`` (:class:`pincal.identify.tolerances.Tolerances`'s dict),
    None for the defaults."""

    # ------------------------------------------------------------ sessions
    @property
    def placement(self):
        """What names and reports the placements: the tree (:class:`Tree`) or the mount
        (:class:`pincal.model.placement.Mount`); both have ``to_report(sensor, target)``."""

        return self.tree if self.tree is not None else Mount(self.mount)

    def detection_var(self, rows) -> np.ndarray:
        """(N,) [px^2] per record row in ``rows`` (images): the mean over its corners of
        detection's predicted variance (``pixel_std`` squared), NaN where detection gave it
        for fewer than half its corners."""
        out = np.full(len(rows), np.nan)
        for k, i in enumerate(rows):
            std = self.images[int(i)].pixel_std
            std = np.zeros(0) if std is None else np.asarray(std, float)
            ok = np.isfinite(std)
            if len(std) and 2 * ok.sum() >= len(std):
                out[k] = float(np.mean(np.square(std[ok])))
        return out

    @property
    def n_sessions(self) -> int:
        return max(len(self.sessions), 1)

    @property
    def session_labels(self) -> tuple[str, ...]:
        """The session labels, () for one session (the parameter map's ``sessions``)."""
        return tuple(s.label for s in self.sessions)

    @property
    def session_of_row(self) -> np.ndarray:
        """Session index (0 ..) of each row. Shape (N,)."""
        if not self.sessions:
            return np.zeros(self.n_rows, int)
        return np.repeat(np.arange(len(self.sessions)), [s.rows for s in self.sessions])

    def session_record(self, k: int) -> Observations:
        """Session k alone, as a record of one session (its rows, source, guess, camera)."""
        if not self.sessions:
            return self
        s = self.sessions[k]
        rows = np.flatnonzero(self.session_of_row == k)
        return replace(self.subset(rows), source=s.source, initial_guess=s.initial_guess,
                       sessions=(), camera=s.camera or self.camera)

    @property
    def camera_names(self) -> tuple:
        """The cameras of the sessions, in order of first appearance (one entry, None, for a
        record whose sessions share one camera)."""
        if self.kind != "images" or not self.sessions:
            return (None,)
        out = []
        for s in self.sessions:
            if s.camera_name not in out:
                out.append(s.camera_name)
        return tuple(out)

    @property
    def camera_of_session(self) -> np.ndarray:
        """Each session's camera (index into :attr:`camera_names`). Shape (sessions,)."""
        names = self.camera_names
        if len(names) == 1:
            return np.zeros(self.n_sessions, int)
        return np.array([names.index(s.camera_name) for s in self.sessions], int)

    @property
    def cameras(self) -> tuple:
        """The intrinsics of each camera of :attr:`camera_names`."""
        if len(self.camera_names) == 1:
            return (self.camera,)
        first = {}
        for s in self.sessions:
            first.setdefault(s.camera_name, s.camera or self.camera)
        return tuple(first[n] for n in self.camera_names)

    # ------------------------------------------------------------ what the stages take
    @property
    def n_rows(self) -> int:
        return len(self.names)

    @property
    def markers(self) -> tuple[str, ...]:
        """Marker names (points), else ()."""
        return self.table.markers if isinstance(self.table, PointTable) else ()

    @property
    def used(self) -> np.ndarray:
        """Per row: usable by the fit (images: the board was found)."""
        if self.kind == "images":
            return np.array([r.found for r in self.images], bool)
        return np.ones(self.n_rows, bool)

    @property
    def reasons(self) -> tuple[str, ...]:
        """Per row: why it is not usable ('' when it is)."""
        if self.kind == "images":
            return tuple(r.reason for r in self.images)
        return ("",) * self.n_rows

    @property
    def table_path(self) -> str:
        """The file the joint readings came from (joints.csv, poses.csv or points.csv); with
        several sessions, each one's file joined by ' + ' (:meth:`table_of` names a row's)."""
        name = {"images": "joints.csv", "poses": "poses.csv", "points": "points.csv"}[self.kind]
        if self.sessions:
            return " + ".join(str(Path(s.source) / name) for s in self.sessions)
        return str(Path(self.source) / name)

    def table_of(self, row: int) -> str:
        """The file row ``row``'s readings came from: its session's, with several."""
        name = {"images": "joints.csv", "poses": "poses.csv", "points": "points.csv"}[self.kind]
        if self.sessions:
            return str(Path(self.sessions[int(self.session_of_row[row])].source) / name)
        return str(Path(self.source) / name)

    @property
    def what(self) -> str:
        """What a row is, in words."""
        return "robot images" if self.kind == "images" else "robot poses"

    def joint_values(self, kinematics) -> np.ndarray:
        """Chain joint values (N, n) in chain order; raises JointNameError on a bad header."""
        idx = kinematics.column_indices(list(self.joint_header), f"{self.source} joint columns")
        return self.joint_table[:, idx]

    def chain_data(self, joint_values: np.ndarray) -> ChainData:
        """The used rows as the chain model's observations, with chain joint values (N, n)."""
        rows = np.flatnonzero(self.used)
        Q = np.asarray(joint_values, float)
        ses = self.session_of_row if self.sessions else None
        if self.kind == "images":
            idx, pts, px, ids = [], [], [], []
            tgt = self.row_target
            for k, i in enumerate(rows):
                r = self.images[i]
                board = self.board if tgt is None else self.boards[int(tgt[i])]
                idx.append(np.full(len(r.ids), k))
                pts.append(board.object_points(r.ids))
                px.append(r.pixels)
                ids.append(r.ids)
            empty = [np.zeros(0, int)]
            obs = CornerObservations(Q[rows], np.concatenate(idx or empty),
                                     np.vstack(pts or [np.zeros((0, 3))]),
                                     np.vstack(px or [np.zeros((0, 2))]),
                                     None if ses is None else ses[rows],
                                     None if tgt is None else np.asarray(tgt)[rows])
            return ChainData(obs, rows, np.concatenate(ids or empty))
        t = self.table
        if self.kind == "poses":
            obs = PoseObservations(Q[rows], t.poses[rows], self.position_std,
                                   self.orientation_std,
                                   session=None if ses is None else ses[rows],
                                   target=None if self.row_target is None
                                   else np.asarray(self.row_target)[rows])
            return ChainData(obs, rows, rows.copy())
        obs = PointObservations(Q, t.pose_index, t.marker_index, t.points, self.position_std,
                                ses, self.row_target)
        return ChainData(obs, rows, t.marker_index.copy())

    def measured_sensor_T_target(self) -> list:
        """Per row: the measured sensor_T_target (solvePnP's camera_T_board for images, the
        pose for poses; None for points and for rows not used)."""
        if self.kind == "images":
            return [r.camera_T_board if r.found else None for r in self.images]
        if self.kind == "poses":
            return list(self.table.poses)
        return [None] * self.n_rows

    def subset(self, rows) -> Observations:
        """The record with only the rows given (indices, in that order): cross-validation."""
        rows = np.asarray(rows, dtype=int)
        names = tuple(self.names[i] for i in rows)
        table = None
        t = self.table
        if isinstance(t, PoseTable):
            table = PoseTable(names, t.poses[rows], t.joint_header, t.joint_table[rows],
                              None if t.stds is None else t.stds[rows])
        elif isinstance(t, PointTable):
            new = {int(r): k for k, r in enumerate(rows)}
            sel = np.flatnonzero(np.isin(t.pose_index, rows))
            pi = np.array([new[int(i)] for i in t.pose_index[sel]], dtype=int)
            order = np.argsort(pi, kind="stable")
            table = PointTable(names, t.joint_header, t.joint_table[rows], t.markers, pi[order],
                               t.marker_index[sel][order], t.points[sel][order],
                               None if t.stds is None else t.stds[sel][order])
        sessions = self.sessions
        if sessions:  # the rows kept of each session (in session order: rows sorted within)
            ses = self.session_of_row[rows]
            if np.any(np.diff(ses) < 0):
                raise ValueError("a subset of several sessions keeps their order")
            sessions = tuple(replace(s, rows=int(np.sum(ses == k)))
                             for k, s in enumerate(sessions))
        return replace(self, names=names, joint_table=self.joint_table[rows], table=table,
                       images=tuple(self.images[i] for i in rows) if self.images else (),
                       sessions=sessions,
                       row_target=None if self.row_target is None else self.row_target[rows])

    # ------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        rows = []
        for i, name in enumerate(self.names):
            row = {"name": name, "joints": self.joint_table[i].tolist()}
            if self.kind == "images":
                d = self.images[i].to_dict()
                d.pop("image")
                row.update(d)
                if self.row_target is not None:
                    row["target"] = self.tree.targets[int(self.row_target[i])].name
            elif self.kind == "poses":
                row["pose"] = self.table.poses[i].tolist()
                if self.table.stds is not None:  # NaN (not given) as null
                    row["std"] = [None if np.isnan(v) else float(v) for v in self.table.stds[i]]
                if self.row_target is not None:
                    row["target"] = self.tree.targets[int(self.row_target[i])].name
            else:
                t = self.table
                sel = np.flatnonzero(t.pose_index == i)
                row["points"] = [{"marker": self.markers[t.marker_index[k]],
                                  "xyz": t.points[k].tolist(),
                                  **({} if t.stds is None else {"std": [
                                      None if np.isnan(v) else float(v) for v in t.stds[k]]})}
                                 for k in sel]
                if self.row_target is not None:
                    row["target"] = self.tree.targets[int(self.row_target[i])].name
            rows.append(row)
        out = {"format": FORMAT, "kind": self.kind, "source": self.source,
               "tool_frame": self.tool_frame, "mount": self.mount,
               "joint_names": list(self.joint_header),
               "initial_guess": _guess_to_json(self.initial_guess),
               "warnings": list(self.warnings)}
        if self.tolerances is not None:
            out["tolerances"] = self.tolerances
        if self.sessions:
            out["sessions"] = [{"label": x.label, "source": x.source, "rows": x.rows,
                                "initial_guess": _guess_to_json(x.initial_guess),
                                **({"camera_name": x.camera_name} if x.camera_name else {}),
                                **({"camera": _camera_json(x.camera)} if x.camera else {})}
                               for x in self.sessions]
        if self.tree is not None:
            out["tree"] = {**self.tree.to_dict(),
                           **({"boards": [b.to_dict() for b in self.boards]}
                              if self.kind == "images" else {})}
        if self.kind == "images":
            out["board"] = self.board.to_dict()
            out["camera"] = _camera_json(self.camera)
            out["intrinsics_images"] = [r.to_dict() for r in self.intrinsics_images]
        else:
            out["noise"] = {"position_std": self.position_std,
                            "orientation_std": self.orientation_std}
            if self.kind == "points":
                out["markers"] = list(self.markers)
        out["rows"] = rows
        return out

    def write(self, path: Path) -> None:
        """observations.json: each top-level entry on a line of its own, and each row and image
        record on one line (json's C encoder: an indented file took 0.15 s for 100 images)."""
        Path(path).write_text(json_lines(self.to_dict()))

    @classmethod
    def read(cls, path: str | Path) -> Observations:
        """Read observations.json; a malformed file is bad input naming it."""
        path = Path(path)
        if not path.is_file():
            raise CaptureError(str(path), "no such observations file")
        try:
            d = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise CaptureError(str(path), f"not an observations file ({exc})") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            older = isinstance(d, dict) and "images" in d and "board" in d
            raise CaptureError(str(path), "written by an older pincal (detections.json): rerun "
                               "fit on the images to write observations.json" if older else
                               f"not an observations file (no format '{FORMAT}')")
        try:
            _check_finite(d, path)
            return cls.from_dict(d, path)
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise CaptureError(str(path), f"not an observations file ({type(exc).__name__}: "
                               f"{exc})") from None

    @classmethod
    def from_dict(cls, d: dict, path: Path) -> Observations:
        kind, mount = d["kind"], d["mount"]
        if kind not in KINDS or (mount not in MOUNTS and mount != "tree"):
            raise ValueError(f"kind '{kind}' or mount '{mount}' unknown")
        header = tuple(str(h) for h in d["joint_names"])
        rows = d["rows"]
        names = tuple(str(r["name"]) for r in rows)
        table = np.array([r["joints"] for r in rows], float).reshape(len(rows), len(header))
        if not np.all(np.isfinite(table)):
            raise ValueError("a joint reading is not finite")
        common = dict(kind=kind, source=str(d["source"]), tool_frame=str(d["tool_frame"]),
                      mount=mount, joint_header=header, names=names, joint_table=table,
                      initial_guess=(None if mount == "tree" else
                                     parse_guess(d.get("initial_guess"), path, mount)),
                      warnings=tuple(d.get("warnings", ())),
                      tolerances=d.get("tolerances"),
                      sessions=tuple(SessionRecord(str(x["label"]), str(x["source"]),
                                                   int(x["rows"]),
                                                   parse_guess(x.get("initial_guess"), path,
                                                               mount),
                                                   x.get("camera_name"),
                                                   _camera_record(x["camera"]) if x.get("camera")
                                                   else None)
                                     for x in d.get("sessions", ())))
        if common["sessions"] and sum(x.rows for x in common["sessions"]) != len(rows):
            raise ValueError("the sessions' rows do not add up to the rows")
        if kind == "images":
            camera = _camera_record(d["camera"])
            images = tuple(DetectionRecord.from_dict({**r, "image": r["name"]}) for r in rows)
            intr = tuple(DetectionRecord.from_dict(r) for r in d.get("intrinsics_images", ()))
            tree = {}
            if d.get("tree"):

                t = Tree.from_dict(d["tree"])
                names_t = [x.name for x in t.targets]
                tree = dict(tree=t, boards=tuple(parse_board(b, path)
                                                 for b in d["tree"]["boards"]),
                            row_target=np.array([names_t.index(r["target"]) for r in rows],
                                                int))
            return cls(**common, board=parse_board(d["board"], path), camera=camera,
                       images=images, intrinsics_images=intr, **tree)
        noise = d["noise"]
        pos_std = float(noise["position_std"])
        tree = {}
        if d.get("tree"):
            t = Tree.from_dict(d["tree"])
            names_t = [x.name for x in t.targets]
            tree = dict(tree=t, row_target=np.array([names_t.index(r["target"]) for r in rows],
                                                    int))
        if kind == "poses":
            poses = np.array([r["pose"] for r in rows], float).reshape(len(rows), 4, 4)
            stds = None
            if any("std" in r for r in rows):
                stds = np.array([[np.nan if v is None else float(v) for v in
                                  (r.get("std") or [None] * 6)] for r in rows], float)
            return cls(**common, table=PoseTable(names, poses, header, table, stds),
                       position_std=pos_std, orientation_std=float(noise["orientation_std"]),
                       **tree)
        markers = tuple(str(m) for m in d["markers"])
        pose_index, marker_index, points, stds = [], [], [], []
        for i, r in enumerate(rows):
            for p in r["points"]:
                pose_index.append(i)
                marker_index.append(markers.index(p["marker"]))
                points.append(p["xyz"])
                stds.append([np.nan if v is None else float(v)
                             for v in (p.get("std") or [None] * 3)])
        with_std = any("std" in p for r in rows for p in r["points"])
        table_p = PointTable(names, header, table, markers, np.array(pose_index, int),
                             np.array(marker_index, int), np.array(points, float).reshape(-1, 3),
                             np.array(stds, float).reshape(-1, 3) if with_std else None)
        return cls(**common, table=table_p, position_std=pos_std, **tree)


ROW_NUMBERS = {"images": ("joints", "pixels", "camera_T_board"), "poses": ("joints", "pose"),
               "points": ("joints",)}
"""The fields of an observations.json row that must hold finite numbers, by kind (``pixel_std``
and ``rms_px`` may be null; a point's ``xyz`` is checked on its own)."""


def _check_finite(d: dict, path: Path) -> None:
    """Every number the fit reads from observations.json is finite: else bad input naming the
    row (its index and name) and the field, as a capture folder's CSV names line and column.
    Python's json reads NaN and Infinity, so a hand-edited or foreign file can hold them."""

    def bad(value) -> bool:
        return value is not None and not np.all(np.isfinite(np.asarray(value, float)))

    for i, r in enumerate(d.get("rows", ())):
        name = r.get("name", "?")
        for field in ROW_NUMBERS.get(d.get("kind"), ()):
            if bad(r.get(field)):
                raise CaptureError(str(path), f"row {i} ('{name}'): {field} holds a value that "
                                   "is not finite (NaN or infinity)", key=f"rows[{i}].{field}")
        for k, p in enumerate(r.get("points", ()) if d.get("kind") == "points" else ()):
            if bad(p.get("xyz")):
                raise CaptureError(str(path), f"row {i} ('{name}'): point {k} (marker "
                                   f"'{p.get('marker')}') is not finite (NaN or infinity)",
                                   key=f"rows[{i}].points[{k}].xyz")
    for k, r in enumerate(d.get("intrinsics_images", ())):
        for field in ("pixels", "camera_T_board"):
            if bad(r.get(field)):
                raise CaptureError(str(path), f"intrinsics image {k} ('{r.get('image', '?')}'): "
                                   f"{field} holds a value that is not finite (NaN or "
                                   "infinity)", key=f"intrinsics_images[{k}].{field}")
    blocks = (("camera", ("K", "dist")), ("noise", ("position_std", "orientation_std")))
    for block, fields in blocks:
        for field in fields:
            if bad((d.get(block) or {}).get(field)):
                raise CaptureError(str(path), f"{block} {field} holds a value that is not finite "
                                   "(NaN or infinity)", key=f"{block}.{field}")


def _guess_to_json(guess: dict | None):
    if guess is None:
        return None
    out = {}
    for k, v in guess.items():
        out[k] = ({m: np.asarray(p).tolist() for m, p in v.items()} if k == "tool_points"
                  else np.asarray(v).tolist())
    return out


# ------------------------------------------------------------------------------ the stage
def observe(capture: Capture, progress_factory=None, robot_images_join: bool = True,
            intrinsics=None, workers: int = 0, max_views: int = 100,
            chain_joints=None, search=None) -> Observations:
    """The observations of a capture folder: detection for images (``intrinsics`` = (K, dist)
    overrides capture.yaml and the intrinsics images, as evaluation with a calibration's own
    camera does), the measured tables otherwise."""
    common = dict(kind=capture.observations, source=str(capture.root),
                  tool_frame=capture.tool_frame, mount=capture.mount,
                  joint_header=capture.joint_header, names=capture.images,
                  joint_table=capture.joint_table, initial_guess=capture.initial_guess,
                  warnings=capture.warnings, tolerances=capture.tolerances)
    if capture.observations != "images":
        tree = ({} if getattr(capture, "tree", None) is None else
                dict(tree=capture.tree, row_target=np.asarray(capture.row_target, int)))
        return Observations(**common, table=capture.measured,
                            position_std=capture.position_std,
                            orientation_std=capture.orientation_std, **tree)
    det = detect_capture(capture, workers=workers, progress_factory=progress_factory,
                         robot_images_join=robot_images_join, intrinsics=intrinsics,
                         max_views=max_views, chain_joints=chain_joints, search=search)
    return record_of(capture, det)


def record_of(capture: Capture, det) -> Observations:
    """The observations record of an image capture from its detections
    (:class:`pincal.observe.detection.Detections`)."""
    common = dict(kind=capture.observations, source=str(capture.root),
                  tool_frame=capture.tool_frame, mount=capture.mount,
                  joint_header=capture.joint_header, names=capture.images,
                  joint_table=capture.joint_table, initial_guess=capture.initial_guess,
                  warnings=capture.warnings, tolerances=capture.tolerances)
    camera = CameraRecord(det.K, det.dist, det.image_size,
                          None if not np.isfinite(det.intrinsics_rms_px)
                          else float(det.intrinsics_rms_px), det.intrinsics_std,
                          det.intrinsics_source, det.intrinsics_covariance,
                          det.intrinsics_left_out)
    tree = {}
    if getattr(capture, "tree", None) is not None:  # a row per target of each image
        T = len(capture.tree.targets)
        tree = dict(tree=capture.tree, boards=tuple(capture.boards),
                    row_target=np.tile(np.arange(T), len(capture.images)))
        common.update(names=tuple(r.image for r in det.images),
                      joint_table=np.repeat(np.asarray(capture.joint_table, float), T, axis=0))
    return Observations(**common, board=det.board, camera=camera, images=det.images,
                        intrinsics_images=det.intrinsics_images, **tree)
