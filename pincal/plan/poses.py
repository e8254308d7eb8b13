"""Planned poses (docs/spec.md section 2, ``plan``): the N robot poses that add most to
identifiability.

From a first calibration (report.json: camera and board placement, intrinsics, the calibrated
chain) and the rig (capture.yaml: board, camera, mount):

1. **Candidates**: random configurations within the joint limits, drawn about seed poses (the
   rows already captured, else the home pose) with spreads of 10, 25 and 45 degrees, kept when
   the calibrated model says the board is seen well (:func:`pincal.plan.visibility.visible`: all of
   it in view ``margin_px`` inside the image, in front, turned at most ``max_tilt_deg`` from the
   line of sight).
2. **Greedy choice** over the identifiable parameters F, by default D-optimal (or, with
   ``strategy='workspace'``, of the pose that most lowers the mean predicted squared tool
   position error over the captured joint range, trace(W A^-1), :func:`greedy_workspace`): with
   the information matrix
   A = sum_i J_i^T J_i of the poses so far (the captured ones; J_i the corner Jacobian of pose i
   at the calibration, every corner seen), each step adds the candidate c maximising
   det(A + J_c^T J_c) = det(A) det(I_6 + S_c A^-1 S_c^T), S_c (6 x F) the pose's information
   factor (S_c^T S_c = J_c^T J_c, :meth:`pincal.model.predict.ChainModel.image_factors`).
   D-optimality does not depend on the parameters' units. ``strategy='random'`` picks N candidates
   at random instead (the baseline of benchmarks/plan.py).
3. The predicted tool position std (:func:`pincal.outputs.report.accuracy.tool_position_std`, sigma
   from the report) over the poses' joint range, before and after the new poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..identify.identifiability import analyse
from ..inputs.captures import (
    TOP_KEYS,
    check_keys,
    parse_board,
    parse_camera,
    parse_workcell,
    read_yaml,
)
from ..inputs.csvfiles import read_joints_csv
from ..model.calibration import Calibration
from ..model.camera import Intrinsics
from ..model.chain import KinematicModel
from ..model.observations import CornerObservations
from ..model.parameters import ParameterMap
from ..model.placement import Mount
from ..model.predict import CornerModel
from ..options import PlanOptions
from ..outputs.report.accuracy import tool_position_jacobian, tool_position_std
from .choose import draw_about, greedy, greedy_d_optimal, order_by_travel, travel, write_joints_csv
from .visibility import visible

STRATEGIES = PlanOptions.__dataclass_fields__["strategy"].metadata["choices"]


REASONS = ("board not in view", "board too small", "self-collision", "work cell",
           "board hidden by the robot")
"""Why a candidate pose is not proposed, in the order the tests run."""


@dataclass
class CalibratedRig:
    """What plan knows of the rig: the calibrated chain and placements."""

    kin: KinematicModel
    """The calibrated chain."""
    nominal: KinematicModel
    """The nominal chain: a model's parameter vector carries the corrections on it."""
    corrections: np.ndarray
    """Joint corrections (n, 6) of the calibration."""
    sensor: np.ndarray
    target: np.ndarray
    intrinsics: Intrinsics
    mount: str
    board: object
    sigma_px: float
    home: np.ndarray | None
    urdf: str = "nominal"
    """Which URDF of the calibration was given: 'nominal' or 'calibrated' (then ``nominal`` is
    the calibrated chain and ``corrections`` zero)."""
    obstacles: tuple = ()
    """capture.yaml's work cell (:class:`pincal.inputs.captures.Obstacle`)."""
    clearance: float | None = None
    """capture.yaml's clearance [m], if given."""

    def camera_T_board(self, Q: np.ndarray) -> np.ndarray:
        """camera_T_board (N, 4, 4) [m] by the calibrated model at joint values (N, n)."""
        return Mount(self.mount).compose(self.sensor, self.kin.forward(np.atleast_2d(Q)),
                                         self.target)


def load_rig(urdf: Path, capture_yaml: Path, calibration) -> CalibratedRig:
    """What plan knows of the rig: the calibration (report.json's path, or a
    :class:`pincal.model.calibration.Calibration`) on the chain of ``urdf``, and capture.yaml's
    board, camera, mount and work cell (which must be the calibration's)."""
    cal = Calibration.of(calibration)
    rep, report_path = cal.report, cal.where
    data = read_yaml(capture_yaml)
    check_keys(data, TOP_KEYS, capture_yaml)
    if data.get("observations", "images") != "images":
        raise InputError(f"{capture_yaml}: plan chooses poses for images of a board (observations:"
                         " images)", culprit=str(capture_yaml))
    if "targets" in data or cal.tree is not None:
        raise InputError(f"{capture_yaml}: plan does not choose poses for a tree's capture yet "
                         "(targets, sensor_frame): draw them with simulate's random poses about "
                         "a home, or by hand", culprit=str(capture_yaml))
    board = parse_board(data.get("board"), capture_yaml)
    camera = parse_camera(data.get("camera"), capture_yaml)
    mount = data.get("mount", "eye-to-hand")
    if mount != rep.get("mount", "eye-to-hand"):
        raise InputError(f"{capture_yaml}: mount '{mount}' differs from the calibration's",
                         culprit=str(capture_yaml))
    tool = data.get("tool_frame")
    if tool != rep["tool_frame"]:
        raise InputError(f"{capture_yaml}: tool_frame '{tool}' differs from the calibration's "
                         f"'{rep['tool_frame']}'", culprit=str(capture_yaml))
    chain = cal.chain(urdf)
    kin, corr = chain.kin, chain.corrections
    (S, G), intr = cal.placements, cal.intrinsics
    if intr is None and camera.K is not None:
        intr = Intrinsics(camera.K, camera.dist, camera.image_size)
    if intr is None:
        raise InputError(f"{report_path}: no intrinsics", culprit=str(report_path))
    sigma = (rep.get("residuals_px") or {}).get("sigma_px") or 0.1
    home = (rep.get("rough") or {}).get("home")
    obstacles, clearance = parse_workcell(data, capture_yaml)
    return CalibratedRig(kin.with_corrections(corr), kin, corr, S, G, intr, mount, board,
                         float(sigma), None if home is None else np.array(home, float),
                         chain.urdf, obstacles, clearance)


def existing_poses(rig: CalibratedRig, path: Path | None) -> np.ndarray:
    """Chain joint values (N, n) of a joints.csv (none: an empty array)."""
    if path is None or not Path(path).is_file():
        return np.zeros((0, rig.kin.n))
    header, _, table = read_joints_csv(Path(path), None)
    idx = rig.kin.column_indices(list(header), f"{path} header")
    return table[:, idx]


def safety_model(rig: CalibratedRig, urdf: Path, clearance: float, srdf=None,
                 package_paths=()):
    """The rig's collision geometry (:mod:`pincal.body.collision`): the robot's links, the board as
    a box where the calibration puts it, capture.yaml's work cell."""
    from ..body.collision import BOARD_THICKNESS, build

    b = rig.board
    s = b.square_size
    size = ((b.cols + 3) * s, (b.rows + 3) * s, BOARD_THICKNESS)
    centre = np.eye(4)
    centre[:3, 3] = b.centre() + [0.0, 0.0, BOARD_THICKNESS / 2]  # behind the printed face
    in_hand = Mount(rig.mount).in_hand
    return build(urdf, rig.kin.joint_names, (rig.target @ centre, size), rig.obstacles,
                 clearance, srdf, package_paths, rig.kin.tool_frame, board_on_tool=not in_hand)


def root_T_camera(rig: CalibratedRig, q: np.ndarray) -> np.ndarray:
    """The camera in the root frame at joint values (n,) (on the tool eye-in-hand)."""
    from ..model.geometry import invert

    if Mount(rig.mount).in_hand:
        return rig.kin.forward(q[None])[0] @ invert(rig.sensor)
    return invert(rig.sensor)


def candidate_poses(rig: CalibratedRig, seeds: np.ndarray, opts: PlanOptions,
                    rng: np.random.Generator, safety=None, max_tries: int = 60):
    """Runnable configurations (M, n) within the joint limits, drawn about the seed poses, and
    {reason: count} of those turned down (:data:`REASONS`): the board in view and seen well,
    its squares at least ``min_square_px``, and with a ``safety`` model no self-collision, the
    work cell cleared, no link across the camera's view of the board."""
    from ..body.collision import check_pose, line_of_sight
    from .visibility import square_px

    lo, hi = rig.kin.limits()
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    iv = rig.intrinsics.vector()
    out: list = []
    rejected = dict.fromkeys(REASONS, 0)
    batch = max(opts.candidates, 200)
    corners = rig.board.object_points(np.array(
        [0, rig.board.cols - 1, rig.board.n_corners - 1, rig.board.n_corners - rig.board.cols]))
    for _ in range(max_tries):
        Q = draw_about(seeds, lo, hi, batch, rng)
        T = rig.camera_T_board(Q)
        for q, Ti in zip(Q, T, strict=True):
            if not visible(Ti, rig.board, iv, rig.intrinsics.image_size, opts.max_tilt_deg,
                           opts.margin_px):
                rejected["board not in view"] += 1
                continue
            if square_px(Ti, rig.board, iv) < opts.min_square_px:
                rejected["board too small"] += 1
                continue
            if safety is not None:
                c = check_pose(safety, q)
                if c.reason:
                    rejected[c.reason] += 1
                    continue
                C = root_T_camera(rig, q)
                pts = corners @ (C @ Ti)[:3, :3].T + (C @ Ti)[:3, 3]
                if line_of_sight(safety, q, C, pts):
                    rejected["board hidden by the robot"] += 1
                    continue
            out.append(q)
            if len(out) >= opts.candidates:
                break
        if len(out) >= opts.candidates:
            break
    return np.array(out[:opts.candidates]).reshape(-1, rig.kin.n), rejected


def information(rig: CalibratedRig, Q: np.ndarray, free: np.ndarray | None = None):
    """(factors S (N, 6, F), free indices, parameter map) of poses Q at the calibration."""
    pm = ParameterMap(rig.kin.joint_names, mount=rig.mount)
    model = CornerModel(rig.nominal, pm, rig.sensor, rig.target, rig.intrinsics)
    x = pm.with_joint_corrections(pm.zeros(), rig.corrections)  # at the calibration
    pts = rig.board.object_points()
    obs = CornerObservations.full_board(Q, pts, np.zeros((len(Q), len(pts), 2)))
    if free is None:
        _, J = model.evaluate(x, obs)
        axes = {c.name: c.axis for c in rig.kin.chain}
        free = analyse(J, pm, None, axes=axes).free
    S, _ = model.image_factors(x, obs, free)
    return S, free, pm


def workspace_weight(rig: CalibratedRig, free: np.ndarray, pm: ParameterMap,
                     Q: np.ndarray) -> np.ndarray:
    """W (F, F) = mean over configurations Q of G_q^T G_q, G_q (3 x F) the tool origin's
    position sensitivity to the identifiable joint parameters (zero for the camera and board):
    trace(W Cov) is the mean predicted squared tool position error over Q."""
    T, J = rig.kin.forward_and_jacobian(Q)
    G = np.zeros((len(Q), 3, pm.size))
    G[:, :, pm.joint_slice] = tool_position_jacobian(T, J)
    G = G[:, :, free]
    return np.einsum("nif,nig->fg", G, G) / len(Q)


def greedy_workspace(S_existing: np.ndarray, S_cand: np.ndarray, W: np.ndarray,
                     n: int) -> list[int]:
    """n candidates, each cutting trace(W A^-1) most (the mean predicted squared tool position
    error): by Woodbury, adding S (6 x F) lowers it by trace((I + S A^-1 S^T)^-1 S A^-1 W A^-1
    S^T)."""
    def gain(Ainv, S):
        P = S @ Ainv  # (M, 6, F)
        M = np.eye(6) + P @ np.transpose(S, (0, 2, 1))
        N = P @ W @ np.transpose(P, (0, 2, 1))
        return np.trace(np.linalg.solve(M, N), axis1=1, axis2=2)

    return greedy(S_existing, S_cand, n, gain)


def predicted_std(rig: CalibratedRig, S: np.ndarray, free: np.ndarray, pm: ParameterMap,
                  Q_eval: np.ndarray) -> np.ndarray:
    """Predicted tool position std [m] at configurations Q_eval from poses with factors S."""
    A = np.einsum("nif,nig->fg", S, S)
    cn = np.sqrt(np.maximum(np.diag(A), 1e-300))
    cov_f = rig.sigma_px ** 2 * np.linalg.pinv(A / np.outer(cn, cn), rcond=1e-12) \
        / np.outer(cn, cn)
    cov = np.zeros((pm.size, pm.size))
    cov[np.ix_(free, free)] = cov_f
    T, J = rig.kin.forward_and_jacobian(Q_eval)
    return tool_position_std(T, J, cov[pm.joint_slice, pm.joint_slice])


def cal_of(report_path):
    """The calibration record of report.json (read once per plan), or the record given."""
    if isinstance(report_path, Calibration):
        return report_path
    key = str(report_path)
    if _CALS.get("key") != key:
        _CALS.update(key=key, cal=Calibration.load(report_path))
    return _CALS["cal"]


_CALS: dict = {}


def _plan_task(rig: CalibratedRig, cal, urdf, task, point, cand, Q0, seeds, rejected,
               opts: PlanOptions, out_csv: Path, safety, srdf, clearance) -> dict:
    """plan --task (:mod:`pincal.plan.task`): the candidates' information on the fit's own
    model, the task's weight, the greedy choice to the target."""
    from ..identify.accuracy import PointSpec, task_weight
    from ..inputs.task import read_task
    from .task import cumulative_mm, greedy_task, limits, pose_mm2_of

    chain = cal.chain(urdf)
    ids, Q_task = read_task(task, chain.kin)
    fm = cal.fit_model(chain)
    spec = PointSpec.parse(point)
    W = task_weight(fm.model, fm.x, fm.free, Q_task, spec, cal.kind, cal.board_centre)
    sigma2 = float(cal.sigma or 0.1) ** 2
    A0 = sigma2 * np.linalg.pinv(fm.covariance, rcond=1e-14, hermitian=True)
    pts = rig.board.object_points()
    obs = CornerObservations.full_board(cand, pts, np.zeros((len(cand), len(pts), 2)))
    S, _ = fm.model.image_factors(fm.x, obs, fm.free)
    pose_mm2 = pose_mm2_of(cal)
    tp = greedy_task(A0, S, W, sigma2, opts.target_mm, opts.n, pose_mm2)
    Q = cand[tp.chosen]
    start = Q0[-1] if len(Q0) else seeds[0]
    order = order_by_travel(Q, start)
    Q, S_in_order = Q[order], S[np.array(tp.chosen, int)[order]] if tp.chosen else S[:0]
    predicted = cumulative_mm(A0, S_in_order, W, sigma2, pose_mm2)
    names = [f"plan_{k:03d}.png" for k in range(len(Q))]
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    write_joints_csv(out_csv, names, rig.kin.joint_names, Q, predicted, rig.kin)
    why = limits(tp, opts.target_mm, opts.n, len(cand), W, A0, S, sigma2,
                 [fm.names[i] for i in fm.free], pose_mm2)
    return {"out": str(out_csv), "n": len(Q), "candidates": len(cand), "urdf": rig.urdf,
            "existing": len(Q0), "n_free": int(len(fm.free)), "strategy": "task",
            "rejected": rejected, "travel_rad": travel(Q, start),
            "travel_unordered_rad": travel(cand[tp.chosen], start) if tp.chosen else 0.0,
            "safety": None if safety is None else {
                "srdf": None if srdf is None else str(srdf), "clearance_m": clearance,
                "obstacles": [o.describe() for o in rig.obstacles],
                "self_pairs": safety.self_pairs, "cell_pairs": safety.cell_pairs},
            "task": {"poses": len(ids), "point": spec.describe(rig.mount, cal.kind),
                     "target_mm": opts.target_mm, "now_mm": tp.now_mm,
                     "predicted_mm": predicted, "floor_mm": tp.floor_mm,
                     "reached": tp.reached, "why_not": why}}


def plan(urdf: str | Path, capture_yaml: str | Path, report_path: str | Path,
         out_csv: str | Path, opts: PlanOptions, existing: str | Path | None = None,
         srdf: str | Path | None = None, package_paths=(), collisions: bool = True,
         task: str | Path | None = None, point: str | None = None) -> dict:
    """Choose opts.n runnable poses and write them to out_csv (image names plan_000.png, ...)
    in an order of short joint travel from the last captured pose; returns a summary with the
    predicted tool position std [m] before and after them, the candidates turned down by
    reason and the travel. ``collisions=False`` leaves the robot's geometry out (a URDF whose
    meshes cannot be had). ``task``: a task.csv: the strategy ``task`` (the default with it,
    :mod:`pincal.plan.task`) chooses as many poses as ``opts.target_mm`` needs, at most
    ``opts.n``, for the tool point ``point`` (``--point``)."""
    urdf, capture_yaml, out_csv = Path(urdf), Path(capture_yaml), Path(out_csv)
    if opts.n < 1:
        raise InputError(f"-n must be at least 1, not {opts.n}", culprit="-n")
    if opts.strategy not in STRATEGIES:
        raise InputError(f"--strategy must be one of {', '.join(STRATEGIES)}, not "
                         f"'{opts.strategy}'", culprit="--strategy")
    strategy = (("task" if task is not None else "d-optimal") if opts.strategy == "auto"
                else opts.strategy)
    if strategy == "task" and task is None:
        raise InputError("--strategy task needs --task task.csv (the poses the robot will work "
                         "at)", culprit="--strategy")
    if strategy == "task" and opts.target_mm <= 0:
        raise InputError(f"--target-mm must be above 0 mm with --task, not {opts.target_mm}",
                         culprit="--target-mm")
    if not capture_yaml.is_file():
        raise InputError(f"{capture_yaml}: no such capture.yaml", culprit=str(capture_yaml))
    existing = Path(existing) if existing else capture_yaml.parent / "joints.csv"
    paths = [capture_yaml, urdf, existing] + ([Path(report_path)] if isinstance(
        report_path, str | Path) else [])
    for p in paths:
        if out_csv.resolve() == p.resolve():
            raise InputError(f"{out_csv}: would overwrite the input {p}; choose another -o",
                             culprit=str(out_csv))
    cal = cal_of(report_path)
    if cal.tree is not None:  # a humanoid's, a dual arm's, a cell's (:mod:`pincal.plan.tree`)
        from .tree import plan_tree

        return plan_tree(urdf, capture_yaml, cal, out_csv, opts, strategy, existing, task,
                         point)
    rig = load_rig(urdf, capture_yaml, cal)
    Q0 = existing_poses(rig, existing)
    rng = np.random.default_rng(opts.seed)
    if len(Q0):
        seeds = Q0
    else:
        seeds = (rig.home if rig.home is not None else np.zeros(rig.kin.n))[None]
    clearance = (opts.clearance if opts.clearance is not None else
                 rig.clearance if rig.clearance is not None else 0.02)
    safety = (safety_model(rig, urdf, clearance, srdf, package_paths) if collisions else None)
    cand, rejected = candidate_poses(rig, seeds, opts, rng, safety)
    if len(cand) < opts.n:
        why = ", ".join(f"{v} {k}" for k, v in rejected.items() if v)
        raise InputError(f"only {len(cand)} runnable poses found where the board is seen well "
                         f"(of {opts.n} asked; turned down: {why or 'none'}); check the "
                         "calibration, capture.yaml and its work cell, or ask fewer",
                         culprit="-n")
    if strategy == "task":
        return _plan_task(rig, cal_of(report_path), urdf, task, point, cand, Q0, seeds,
                          rejected, opts, out_csv, safety, srdf, clearance)
    S_c, free, pm = information(rig, np.vstack([Q0, cand]) if len(Q0) else cand)
    S_0, S_c = S_c[:len(Q0)], S_c[len(Q0):]
    if strategy == "random":
        chosen = [int(i) for i in rng.choice(len(cand), size=opts.n, replace=False)]
    elif strategy == "d-optimal":
        chosen = greedy_d_optimal(S_0, S_c, opts.n)
    else:
        if opts.region == "captured" and len(Q0):
            lo0, hi0 = Q0.min(axis=0), Q0.max(axis=0)
            Q_w = np.random.default_rng([opts.seed, 2]).uniform(lo0, hi0, (500, rig.kin.n))
        else:
            Q_w = cand
        chosen = greedy_workspace(S_0, S_c, workspace_weight(rig, free, pm, Q_w), opts.n)
    Q = cand[chosen]
    start = Q0[-1] if len(Q0) else seeds[0]
    travel_chosen = travel(Q, start)
    Q = Q[order_by_travel(Q, start)]
    names = [f"plan_{k:03d}.png" for k in range(len(Q))]
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    write_joints_csv(out_csv, names, rig.kin.joint_names, Q, kin=rig.kin)
    summary = {"out": str(out_csv), "n": len(Q), "candidates": len(cand), "urdf": rig.urdf,
               "existing": len(Q0), "n_free": int(len(free)), "strategy": strategy,
               "rejected": rejected, "travel_rad": travel(Q, start),
               "travel_unordered_rad": travel_chosen,
               "safety": None if safety is None else {
                   "srdf": None if srdf is None else str(srdf), "clearance_m": clearance,
                   "obstacles": [o.describe() for o in rig.obstacles],
                   "self_pairs": safety.self_pairs, "cell_pairs": safety.cell_pairs}}
    pool = np.vstack([Q0, cand]) if len(Q0) else cand  # the same range for any strategy
    lo, hi = pool.min(axis=0), pool.max(axis=0)
    Q_eval = np.random.default_rng([opts.seed, 1]).uniform(lo, hi, (200, rig.kin.n))
    if len(Q0):
        summary["std_before_m"] = float(predicted_std(rig, S_0, free, pm, Q_eval).mean())
    S_all = np.concatenate([S_0, S_c[chosen]]) if len(Q0) else S_c[chosen]
    summary["std_after_m"] = float(predicted_std(rig, S_all, free, pm, Q_eval).mean())
    return summary
