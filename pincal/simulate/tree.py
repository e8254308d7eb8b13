"""A simulated rig on a tree (docs/spec.md 1f): several boards on several frames of a URDF,
one camera fixed in the world or carried by a frame, rendered images with known truth.

The actual robot is the nominal URDF with a random placement error on every joint of the tree's
chain (the union of the paths from the root to every target's frame and the sensor's; default
2 mm and 0.3 degree per axis). Each target carries a ChArUco board of its own marker ids
(``first_id`` apart), bolted near its frame's origin facing the camera at the home pose, with a
random mount error. The camera (an RGB-D head camera's colour sensor) sits at the sensor
frame's origin looking at the boards at home (carried), or in front of the robot looking at
them (fixed). Random poses about home (every tree joint within +-``random_range_deg``) are kept
when at least one board is seen well; each image shows every board in view. Every random draw
comes from one seeded generator.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..board import BoardSpec
from ..cores import processes
from ..errors import InputError
from ..model.camera import Intrinsics
from ..model.chain import KinematicModel, exp6
from ..model.geometry import invert, look_at
from ..model.placement import Target, Tree
from ..outputs.folder import check_writable
from ..outputs.urdf import write_corrected_urdf
from ..plan.visibility import visible
from ..vision import render as _render
from .cache import one_at_a_time, rendered
from .rig import KINECT_DIST, drawn_tolerances, extra_poses, freehand_poses

D435_K = ((615.0, 0.0, 320.0), (0.0, 615.0, 240.0), (0.0, 0.0, 1.0))
"""A 640 x 480 RGB-D colour camera's matrix [px] (a head camera's)."""
D435_DIST = (0.02, -0.05, 0.0005, -0.0005, 0.01)


@dataclass(frozen=True)
class TreeSimulation:
    """Everything that shapes a simulated tree capture."""

    targets: tuple
    """((name, frame), ...): each target's label and the frame its board is bolted to."""
    sensor_frame: str | None = None
    """The frame that carries the camera; None: fixed in front of the robot."""
    seed: int = 0
    n_random: int = 50
    n_heldout: int = 20
    joint_error_m: float = 2e-3
    joint_error_rad: float = float(np.radians(0.3))
    compliance: float = 0.0
    """[rad/(N m)] Every revolute joint's compliance in the truth: its actual value is the
    reading plus this times the torque gravity exerts about it (the URDF's inertias, nominal
    kinematics): what ``fit --model compliance`` identifies."""
    lateral: float = 0.0
    """[rad/(N m)] Every revolute joint's lateral compliance in the truth, about both
    directions across its axis (:mod:`pincal.model.terms`, the URDF's inertias): what ``fit
    --model lateral`` identifies beside the compliance."""
    random_range_deg: float = 20.0
    spans_deg: dict | None = None
    """{joint: half range of its random poses [deg (m for a slide: x 1e-3)]} instead of
    ``random_range_deg`` for those joints."""
    home: dict | None = None
    """Home joint values {joint: rad} (the others 0); None: searched (the boards in view)."""
    camera_distance: float = 0.9
    """A fixed camera's distance to the boards' middle at home [m]."""
    board_squares: tuple = (6, 5)
    """Each board's squares (ChArUco; inner corners one fewer each way)."""
    square_size: float = 0.02
    marker_size: float = 0.015
    dictionary: str = "DICT_5X5_250"
    image_size: tuple = (1280, 960)
    image_scale: float = 1.0
    """The images rendered this many times as wide and high, K with them (as
    :attr:`pincal.simulate.rig.SimulationOptions.image_scale`)."""
    K: tuple = ((900.0, 0.0, 640.0), (0.0, 900.0, 480.0), (0.0, 0.0, 1.0))
    dist: tuple = tuple(KINECT_DIST)
    n_intrinsics: int = 12
    max_tilt_deg: float = 55.0
    look: _render.Look = field(default_factory=_render.Look)
    workers: int = 0
    extra_poses: str | None = None
    """A joints.csv (plan's next.csv) whose poses are also rendered into captures/ (those that
    show no board are listed in truth.json ``skipped``)."""
    session: int = 0
    """A later session of the same robot (``simulate --sessions``): the camera moved by about
    20 mm and 2 degrees and each board by 10 mm and 2 degrees (seeded by the session), other
    poses and noise; 0 the first."""
    observations: str = "images"
    """'images' (rendered) or 'points': a tracker where the fixed camera would be, following
    ``markers`` markers on each target (where its board would be) while the target faces it,
    points.csv with ``position_std`` noise."""
    markers: int = 1
    position_std: float = 5e-5
    """[m] The tracker's (points) or pose sensor's (poses) noise per coordinate."""
    orientation_std: float = 5e-4
    """[rad] The pose sensor's noise per rotation-vector component (poses)."""

    def boards(self) -> tuple[BoardSpec, ...]:
        sx, sy = self.board_squares
        per = (sx * sy) // 2
        return tuple(BoardSpec("charuco", sx - 1, sy - 1, self.square_size, self.marker_size,
                               self.dictionary, k * per) for k in range(len(self.targets)))

    def tree(self) -> Tree:
        return Tree(tuple(Target(n, f) for n, f in self.targets), self.sensor_frame)


def _facing(centre: np.ndarray, camera: np.ndarray, board: BoardSpec,
            rng: np.random.Generator) -> np.ndarray:
    """root_T_board of a board whose centre is at ``centre`` [m], its printed face turned to
    the camera's position (z_b away from it), rolled at random about its normal."""
    T = look_at(camera, centre)  # z from the camera to the board: the board's z
    R = T[:3, :3] @ exp6(np.r_[0, 0, 0, 0, 0, rng.uniform(-np.pi, np.pi)])[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R
    out[:3, 3] = centre - R @ board.centre()
    return out


class TreeRig:
    """The drawn rig: the actual robot, the camera, the boards' mounts, home."""

    def __init__(self, urdf: Path, sim: TreeSimulation, rng: np.random.Generator):
        tree = sim.tree()
        frames = tree.frames
        self.nominal = KinematicModel.from_urdf(urdf, frames[0], frames=frames[1:])
        n = self.nominal.n
        errors = np.column_stack([rng.normal(0, sim.joint_error_m, (n, 3)),
                                  rng.normal(0, sim.joint_error_rad, (n, 3))])
        self.actual = self.nominal.with_corrections(errors)
        self.compliance = float(sim.compliance)
        self.lateral = float(sim.lateral)
        self.bending = None
        """The truth's lateral terms (a TermSet, its coefficients) or None."""
        if self.lateral:
            from ..model.terms import LATERAL, Term, TermSet

            bend = tuple(Term(k, cj.name, kind) for kind in LATERAL
                         for k, cj in enumerate(self.nominal.chain) if cj.kind != "prismatic")
            self.bending = (TermSet(bend), np.full(len(bend), self.lateral))
        self.compliant = np.array([cj.kind != "prismatic" for cj in self.nominal.chain])
        self.tree, self.boards = tree, sim.boards()
        self.intr = Intrinsics(np.array(sim.K, float), np.array(sim.dist, float),
                               tuple(sim.image_size)).scaled(sim.image_scale)
        lo, hi = self.nominal.limits()
        lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
        self.lo, self.hi = lo, hi
        names = self.nominal.joint_names
        bad = sorted(set(sim.spans_deg or {}) - set(names))
        if bad:
            raise InputError(f"{bad[0]!r} is not a moving joint of the tree; valid joints: "
                             f"{', '.join(names)}", culprit=bad[0])
        self.span = np.radians([float((sim.spans_deg or {}).get(nm, sim.random_range_deg))
                                for nm in names])
        """Half range of the random poses per joint [rad]."""
        self.home = (np.clip(self._home_of(sim.home), lo, hi) if sim.home is not None
                     else self._search_home(sim, rng))
        self._place(sim, rng, self.home)

    def _home_of(self, values: dict) -> np.ndarray:
        names = self.nominal.joint_names
        bad = sorted(set(values) - set(names))
        if bad:
            raise InputError(f"--home: {bad[0]!r} is not a moving joint of the tree; valid "
                             f"joints: {', '.join(names)}", culprit="--home")
        return np.array([float(values.get(nm, 0.0)) for nm in names])

    def _place(self, sim: TreeSimulation, rng, home: np.ndarray) -> None:
        """The camera and the boards' mounts for a home pose."""
        F_t = [self.actual.forward(home[None], t.frame)[0] for t in self.tree.targets]
        mid = np.mean([F[:3, 3] for F in F_t], axis=0)
        if self.tree.carried:
            F_s = self.actual.forward(home[None], self.tree.sensor_frame)[0]
            cam = look_at(F_s[:3, 3], mid)
            self.sensor = invert(cam) @ F_s  # camera_T_s
        else:
            eye = mid + np.array([sim.camera_distance, 0.0, 0.25])
            cam = look_at(eye, mid)
            self.sensor = invert(cam)  # camera_T_base
        self.targets = []
        for b, F in zip(self.boards, F_t, strict=True):
            root_T_board = _facing(F[:3, 3], cam[:3, 3], b, rng)
            err = np.r_[rng.normal(0, 0.003, 3), rng.normal(0, np.radians(2.0), 3)]
            self.targets.append(invert(F) @ root_T_board @ exp6(err))

    def actual_joints(self, Q: np.ndarray) -> np.ndarray:
        """The joints' actual values at readings Q (N, n): the readings plus the truth's
        compliance times gravity's torque about each revolute joint."""
        Q = np.atleast_2d(np.asarray(Q, float))
        if not self.compliance:
            return Q
        tau = self.nominal.gravity_torques(Q, (0.0, 0.0, -9.81))
        return Q + self.compliance * tau * self.compliant

    def frame(self, q: np.ndarray, frame: str, kin: KinematicModel | None = None) -> np.ndarray:
        """root_T_frame (4, 4) of the actual robot at readings q: the joints' actual values
        (:meth:`actual_joints`), and the truth's lateral bending (the nominal kinematics'
        joint frames and moments at the readings, as the fit's model has them)."""
        kin = kin or self.actual
        F = kin.forward(self.actual_joints(q), frame)[0]
        if self.bending is not None:
            terms, theta = self.bending
            F = terms.lateral(self.nominal, np.atleast_2d(q), theta, frame)[0][0] @ F
        return F

    def camera_T_boards(self, q: np.ndarray, kin: KinematicModel | None = None) -> list:
        """camera_T_board (4, 4) of every target at joint values q (the actual robot's)."""
        F_s = self.frame(q, self.tree.sensor_frame, kin) if self.tree.carried else np.eye(4)
        A = self.sensor @ invert(F_s)
        return [A @ self.frame(q, t.frame, kin) @ G
                for t, G in zip(self.tree.targets, self.targets, strict=True)]

    def seen(self, q: np.ndarray, tilt: float) -> list[int]:
        """Targets whose board the camera sees well at q."""
        iv = self.intr.vector()
        return [k for k, T in enumerate(self.camera_T_boards(q))
                if visible(T, self.boards[k], iv, self.intr.image_size, tilt, 20.0)]

    def _search_home(self, sim: TreeSimulation, rng) -> np.ndarray:
        """A home where the boards are in view and stay so about it: of seeded candidates
        (the zero pose, then poses within the limits' middle), the one with the most boards
        seen over random poses about it (the camera and mounts placed for each)."""
        cand_rng = np.random.default_rng([sim.seed, 17])
        cands = [np.zeros(self.nominal.n)] + list(
            cand_rng.uniform(0.4 * self.lo, 0.4 * self.hi, (40, self.nominal.n)))
        best, score = None, -1
        span = self.span
        for home in cands:
            home = np.clip(home, self.lo, self.hi)
            self._place(sim, np.random.default_rng([sim.seed, 18]), home)
            probe = np.random.default_rng([sim.seed, 19])
            s = sum(len(self.seen(np.clip(home + probe.uniform(-span, span, home.size),
                                          self.lo, self.hi), sim.max_tilt_deg))
                    for _ in range(12))
            if s > score:
                best, score = home, s
            if s >= 12 * len(self.tree.targets):
                break
        return best

    def random_poses(self, count: int, sim: TreeSimulation, rng, prefix: str):
        """``count`` random poses about home with at least one board in view: (name, q,
        targets seen)."""
        span = self.span
        out = []
        for k in range(count):
            for _ in range(400):
                q = np.clip(self.home + rng.uniform(-span, span, self.home.size), self.lo,
                            self.hi)
                seen = self.seen(q, sim.max_tilt_deg)
                if seen:
                    out.append((f"{prefix}{k:03d}.png", q, seen))
                    break
            else:
                raise InputError("could not draw a pose with a board in view; give --home",
                                 culprit="--home")
        return out


_WORK: dict = {}


def _render_one(job):
    path, views, seed = job
    T0, b0 = views[0]

    def make(where):
        img = _render.render(T0, b0, _WORK["iv"], _WORK["table"], _WORK["look"],
                             np.random.default_rng(seed), others=views[1:])
        _render.write_png(where, img)

    rendered(Path(path), ("boards", _WORK["iv"], _WORK["table"].size, _WORK["look"],
                          [(T, b) for T, b in views], seed), make)
    return path


def _render_all(jobs, intr: Intrinsics, look, workers: int) -> None:
    _WORK.update(iv=intr.vector(), look=look,
                 table=_render.UndistortionTable(intr.vector(), intr.image_size))
    workers = processes(workers)
    with one_at_a_time("boards batch", intr.vector(), intr.image_size, look,
                       [(Path(j[0]).name, *j[1:]) for j in jobs]):
        if workers > 1 and len(jobs) > 1 and "fork" in mp.get_all_start_methods():
            with mp.get_context("fork").Pool(workers) as pool:
                list(pool.imap_unordered(_render_one, jobs, chunksize=2))
        else:
            for job in jobs:
                _render_one(job)
    _WORK.clear()


def _capture_yaml(sim: TreeSimulation, rig: TreeRig, K=None, dist=None) -> dict:
    cam: dict = {"image_size": list(rig.intr.image_size)}
    if K is not None:
        cam.update(K=[list(map(float, r)) for r in K], dist=[float(v) for v in dist])
    doc = {"targets": [{"name": t.name, "frame": t.frame, "board": b.to_dict()}
                       for t, b in zip(rig.tree.targets, rig.boards, strict=True)],
           "camera": cam,
           **({"tolerances": drawn_tolerances(sim)} if drawn_tolerances(sim) else {})}
    if rig.tree.carried:
        doc["sensor_frame"] = rig.tree.sensor_frame
    return doc


def _write_folder(folder: Path, doc: dict, kin: KinematicModel, rows) -> None:
    (folder / "images").mkdir(parents=True, exist_ok=True)
    (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    lines = ["image," + ",".join(kin.reading_names)]  # a mimic joint has no column
    lines += [",".join([nm, *(repr(float(v)) for v in kin.readings(q))]) for nm, q, _ in rows]
    (folder / "joints.csv").write_text("\n".join(lines) + "\n")


MARKER_SPOTS = ((0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0))
"""Where a tracker's markers sit on a target, as fractions of its board's extent."""
MARKER_STANDOFF = 0.06
"""[m] The markers stand this far in front of the board's plane (toward the tracker): a
reflector on a hand, not on the wrist's axis."""


def _markers(rig: TreeRig, sim: TreeSimulation) -> list:
    """Per target: [(marker name, true xyz in its frame [m], start given [m])]: the first
    ``sim.markers`` of :data:`MARKER_SPOTS` in front of its board; the start is the truth
    rounded to the centimetre (what a drawing gives)."""
    out = []
    for t, b, G in zip(rig.tree.targets, rig.boards, rig.targets, strict=True):
        ext = np.array([b.cols - 1, b.rows - 1]) * b.square_size
        ms = []
        for j, (u, v) in enumerate(MARKER_SPOTS[:sim.markers]):
            p = G[:3, :3] @ np.array([u * ext[0], v * ext[1], -MARKER_STANDOFF]) + G[:3, 3]
            ms.append((f"{t.name}_m{j}", p, np.round(p, 2)))
        out.append(ms)
    return out


def _write_points(folder: Path, rig: TreeRig, sim: TreeSimulation, markers, rows, rng) -> None:
    """points.csv and capture.yaml of a tracker's tree capture: per pose, each marker of
    every target in view, S . root_T_t(q_actual) . p + noise."""
    from ..inputs.measurements import write_points_csv

    folder.mkdir(parents=True, exist_ok=True)
    doc = {"observations": "points", "position_std": sim.position_std,
           **({"tolerances": drawn_tolerances(sim)} if drawn_tolerances(sim) else {}),
           "targets": [{"name": t.name, "frame": t.frame,
                        "points": {nm: [float(v) for v in start] for nm, _, start in ms}}
                       for t, ms in zip(rig.tree.targets, markers, strict=True)]}
    (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    names = [nm for ms in markers for nm, _, _ in ms]
    ids, Q, pi, mi, P = [], [], [], [], []
    for nm, q, seen in rows:
        for k in seen:
            F = rig.frame(q, rig.tree.targets[k].frame)
            for mname, p, _ in markers[k]:
                pi.append(len(ids))
                mi.append(names.index(mname))
                P.append((rig.sensor @ F)[:3, :3] @ p + (rig.sensor @ F)[:3, 3]
                         + rng.normal(0, sim.position_std, 3))
        ids.append(nm.removesuffix(".png"))
        Q.append(q)
    write_points_csv(folder / "points.csv", ids, names, np.array(pi), np.array(mi),
                     np.array(P), rig.nominal.reading_names, rig.nominal.readings(np.array(Q)))


def _write_poses(folder: Path, rig: TreeRig, sim: TreeSimulation, rows, rng) -> None:
    """poses.csv (a ``target`` column after ``id``) and capture.yaml of a pose sensor's tree
    capture: per pose, each target in view, its board frame's pose in the sensor frame with
    ``position_std`` and ``orientation_std`` noise (a twist drawn per row)."""
    from ..inputs.measurements import POSE_COLUMNS, quaternion_from_rotation

    folder.mkdir(parents=True, exist_ok=True)
    doc = {"observations": "poses", "position_std": sim.position_std,
           "orientation_std": sim.orientation_std,
           **({"tolerances": drawn_tolerances(sim)} if drawn_tolerances(sim) else {}),
           "targets": [{"name": t.name, "frame": t.frame} for t in rig.tree.targets]}
    if rig.tree.carried:
        doc["sensor_frame"] = rig.tree.sensor_frame
    (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    lines = [",".join(["id", "target", *POSE_COLUMNS[1:], *rig.nominal.reading_names])]
    for nm, q, seen in rows:
        Ts = rig.camera_T_boards(q)
        for k in seen:
            T = Ts[k] @ exp6(np.r_[rng.normal(0, sim.position_std, 3),
                                   rng.normal(0, sim.orientation_std, 3)])
            quat = quaternion_from_rotation(T[:3, :3])
            lines.append(",".join([nm.removesuffix(".png"), rig.tree.targets[k].name,
                                   *(repr(float(v)) for v in T[:3, 3]),
                                   *(repr(float(v)) for v in quat),
                                   *(repr(float(v)) for v in rig.nominal.readings(q))]))
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")


def simulate_tree(urdf: str | Path, out: str | Path, sim: TreeSimulation) -> dict:
    """OUT/captures, OUT/heldout and OUT/truth of a tree's rig (the module docstring)."""
    urdf, out = Path(urdf), Path(out)
    check_writable(out)
    if len({t[0] for t in sim.targets}) < len(sim.targets):
        raise InputError("two targets have one name", culprit="--targets")
    if sim.observations not in ("images", "points", "poses"):
        raise InputError(f"--observations must be images, poses or points, not "
                         f"'{sim.observations}'", culprit="--observations")
    if sim.observations == "points" and sim.sensor_frame is not None:
        raise InputError("a tracker is fixed in the world: --observations points on a tree "
                         "needs --sensor-frame world", culprit="--sensor-frame")
    if not 1 <= sim.markers <= len(MARKER_SPOTS):
        raise InputError(f"--markers must be 1 to {len(MARKER_SPOTS)}, not {sim.markers}",
                         culprit="--markers")
    rng = np.random.default_rng(sim.seed)
    rig = TreeRig(urdf, sim, rng)
    if sim.session:  # the same robot; the camera and the boards moved, other poses
        move = np.random.default_rng([sim.seed, 40, sim.session])

        def nudge(m, deg):
            d = move.normal(size=(2, 3))
            d /= np.linalg.norm(d, axis=1)[:, None]
            return exp6(np.r_[m * d[0], np.radians(deg) * d[1]])

        rig.sensor = nudge(0.02, 2.0) @ rig.sensor
        rig.targets = [G @ nudge(0.01, 2.0) for G in rig.targets]
        rng = np.random.default_rng([sim.seed, 41, sim.session])
    captures = rig.random_poses(sim.n_random, sim, rng, "r")
    heldout = rig.random_poses(sim.n_heldout, sim, rng, "h")
    skipped = []
    if sim.extra_poses:
        for nm, q in extra_poses(sim.extra_poses, rig.nominal):
            seen = rig.seen(q, sim.max_tilt_deg)
            (captures.append((nm, q, seen)) if seen else skipped.append(nm))
    if sim.observations in ("points", "poses"):
        return _simulate_points(urdf, out, sim, rig, captures, heldout, rng)
    freehand = freehand_poses(rig.boards[0], rig.intr, sim.n_intrinsics, rng)
    cap, held, truth_dir = out / "captures", out / "heldout", out / "truth"
    names = rig.nominal.joint_names
    _write_folder(cap, _capture_yaml(sim, rig), rig.nominal, captures)
    _write_folder(held, _capture_yaml(sim, rig, rig.intr.K, rig.intr.dist), rig.nominal,
                  heldout)
    (cap / "intrinsics").mkdir(exist_ok=True)
    truth_dir.mkdir(parents=True, exist_ok=True)
    seeds = np.random.SeedSequence([sim.seed, 1]).spawn(len(captures) + len(heldout)
                                                        + len(freehand))
    jobs = []
    for k, (folder, (nm, q, seen)) in enumerate([(cap, r) for r in captures]
                                                + [(held, r) for r in heldout]):
        Ts = rig.camera_T_boards(q)
        jobs.append((str(folder / "images" / nm), [(Ts[i], rig.boards[i]) for i in seen],
                     seeds[k]))
    for k, T in enumerate(freehand):
        jobs.append((str(cap / "intrinsics" / f"i{k:02d}.png"), [(T, rig.boards[0])],
                     seeds[len(captures) + len(heldout) + k]))
    _render_all(jobs, rig.intr, sim.look, sim.workers)
    truth = _truth(urdf, truth_dir, sim, rig, captures, heldout)
    truth.update(K=rig.intr.K.tolist(), dist=rig.intr.dist.tolist(),
                 image_size=list(rig.intr.image_size), skipped=skipped)
    (truth_dir / "truth.json").write_text(json.dumps(truth, indent=1))
    both = sum(len(s) == len(rig.tree.targets) for _, _, s in captures)
    return {"captures": len(captures), "heldout": len(heldout), "intrinsics": len(freehand),
            "all_targets": both, "joints": len(names), "out": str(out)}


def _simulate_points(urdf: Path, out: Path, sim: TreeSimulation, rig: TreeRig, captures,
                     heldout, rng) -> dict:
    """A tracker's tree capture (``sim.observations == 'points'``), or a pose sensor's
    (``'poses'``)."""
    markers = _markers(rig, sim)
    noise = np.random.default_rng([sim.seed, 2])
    for folder, rows in ((out / "captures", captures), (out / "heldout", heldout)):
        if sim.observations == "points":
            _write_points(folder, rig, sim, markers, rows, noise)
        else:
            _write_poses(folder, rig, sim, rows, noise)
    truth_dir = out / "truth"
    truth_dir.mkdir(parents=True, exist_ok=True)
    truth = _truth(urdf, truth_dir, sim, rig, captures, heldout)
    if sim.observations == "points":
        truth["tracker_T_base"] = truth["camera_T_base"]
        truth["tool_points"] = {nm: p.tolist() for ms in markers for nm, p, _ in ms}
    (truth_dir / "truth.json").write_text(json.dumps(truth, indent=1))
    both = sum(len(s) == len(rig.tree.targets) for _, _, s in captures)
    return {"captures": len(captures), "heldout": len(heldout), "intrinsics": 0,
            "all_targets": both, "joints": rig.nominal.n, "out": str(out),
            "markers": sum(len(ms) for ms in markers)}


def _truth(urdf: Path, truth_dir: Path, sim: TreeSimulation, rig: TreeRig, captures,
           heldout) -> dict:
    """truth.urdf written, and truth.json's common entries."""
    names = rig.nominal.joint_names
    write_corrected_urdf(urdf, truth_dir / "truth.urdf",
                         dict(zip(names, rig.actual.corrections, strict=True)))
    return {"robot": str(urdf), "seed": sim.seed, "mount": "tree",
             **rig.tree.to_report(rig.sensor, rig.targets),
             "home": rig.home.tolist(),
             "joint_names": list(names),
             "joint_corrections": {nm: c.tolist() for nm, c in
                                   zip(names, rig.actual.corrections, strict=True)},
             "joint_corrections_convention": "parent_M_j = parent_M_j(nominal) . exp(x_j), "
                                             "x_j = (v [m], w [rad]) in the joint frame",
             "model": ({"compliance": rig.compliance, "lateral": rig.lateral,
                        "joints": [nm for nm, c in zip(names, rig.compliant, strict=True) if c],
                        "formula": "q_actual = q_reading + compliance x gravity torque about "
                                   "the joint (the URDF's inertias) [rad/(N m)]; each "
                                   "revolute joint's frame turned by lateral x the gravity "
                                   "moment about each direction across its axis (pincal."
                                   "model.terms, lateral)"}
                       if rig.compliance or rig.lateral else None),
             "images": {nm: {"joints": q.tolist(), "targets": [rig.tree.targets[i].name
                                                               for i in seen]}
                        for nm, q, seen in captures},
             "heldout": {nm: {"joints": q.tolist(), "targets": [rig.tree.targets[i].name
                                                                for i in seen]}
                         for nm, q, seen in heldout},
             "options": {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in asdict(sim).items() if k != "look"}}
