"""fit(): the stages in order, data handed forward only (the other commands:
:mod:`pincal.commands`).

captures (:mod:`pincal.inputs.captures`: the folder read and validated) -> observe
(:mod:`pincal.observe.record`: one observations record: corners from images, measured poses or
points, with the joint readings; observations.json) -> rough identification
(:mod:`pincal.identify.rough`: joint axes from single-joint sweeps, or capture.yaml's
``initial_guess``) -> fine identification (:mod:`pincal.identify.fine`: the identifiable set,
robust Levenberg-Marquardt, rejections, covariance) -> the classic model (nominal kinematics with
its best sensor and target placements: the paper's "classic D-H", the "before") -> outputs
(:mod:`pincal.outputs.urdf` and :mod:`pincal.outputs.report`: calibrated.urdf, report.json,
observations.json, figures, report.html).

Every kind of observation and both mounts take this one path; what differs between them is in
the observations record (which rows, which residual) and the chain model it is handed to
(:func:`pincal.model.predict.chain_model`).
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .errors import InputError, JointNameError
from .identify.fine import (
    FineResult,
    Prior,
    SolveResult,
    fine_fit,
    fit_placements,
    pose_error_covariance,
    spread_units,
)
from .identify.rough import (
    RoughModel,
    corner_tracks,
    find_sweeps,
    frame_references,
    measure_axes,
    rough_model,
    rough_records,
    tool_points_from,
)
from .identify.selection import PARAMS
from .identify.selection import candidates as select_candidates
from .identify.start import HandEyeStart, hand_eye_start, rigid_start, rotation_problem
from .identify.variance import SessionNoise, fit_by_session
from .inputs.captures import Capture, read_capture
from .inputs.limits import check_joint_limits
from .model.calibration import Calibration
from .model.chain import KinematicModel
from .model.geometry import invert
from .model.paper_params import PaperParameterMap
from .model.parameters import ParameterMap
from .model.placement import Mount
from .model.predict import chain_model
from .model.terms import term_set
from .observe.detection import keep_heap
from .observe.record import ChainData, Observations, observe
from .observe.recovery import candidates, recover_boards
from .observe.sessions import observe_sessions
from .options import FitOptions
from .outputs.compensation import write_compensation
from .outputs.exports import handeye as write_handeye
from .outputs.exports import write_exports
from .outputs.folder import OWN_FILES, check_out_folder
from .outputs.report.build import build_report, errors_by_row, write_json
from .outputs.urdf import write_corrected_urdf


@dataclass
class FitOutcome:
    """Everything the stages produced; nothing is written yet."""

    kin: KinematicModel
    """The nominal chain."""
    observations: Observations
    data: ChainData
    """The rows the fit used, as the chain model's observations."""
    rough: RoughModel | None
    """None when the fit did not start from sweeps."""
    start: str
    """'sweeps' (rough identification), 'initial_guess' (capture.yaml's) or 'hand_eye' (the
    nominal kinematics and a closed-form hand-eye solution: any poses)."""
    model: object
    """The chain model of the fit (CornerModel, PoseModel or PointModel)."""
    x_rough: np.ndarray
    """The start of the fine stage (rough model or initial guess)."""
    fine: FineResult
    classic_model: object
    classic: SolveResult
    seconds: dict = field(default_factory=dict)
    """{detect, rough, fine, total} wall time [s]."""
    rough_tracks: list = field(default_factory=list)
    """Per chain joint, {point id: (N, 3) positions [m] over its sweep} the rough stage fitted
    its circles to (None for a joint without a measured axis): for the report's figures."""
    hand_eye: HandEyeStart | None = None
    """The hand-eye start's choice and its candidates (start 'hand_eye' only)."""
    session_starts: tuple = ()
    """Several sessions: each one's own start (:class:`Start`)."""
    model_choice: dict | None = None
    """``--model auto``: the cross-validation and its choice (:func:`choose_model`)."""
    geometric: tuple | None = None
    """With non-geometric terms: (chain model, FineResult) of the geometric fit of the same
    rows, what calibrated.urdf holds (the best geometry for a planner without the terms)."""
    session_noise: SessionNoise | None = None
    """Several sessions: each one's own noise, by which the fit weighed it
    (:mod:`pincal.identify.variance`)."""
    hand_eye_budget: dict | None = None
    """A fit with its kinematics held (``--params placements``): its residual's budget
    (:func:`hand_eye_budget`)."""


def check_options(kind: str, mount: str, opts: FitOptions, where) -> None:
    """Refuse option conflicts before anything is decoded."""
    if opts.params not in PARAMS:
        raise InputError(f"--params must be one of {', '.join(PARAMS)}, not '{opts.params}'",
                         culprit="--params")
    if opts.params == "paper" and (opts.fix or opts.free):
        raise InputError("--fix and --free name parameters of the full set (report.json's "
                         "names); the paper's 36 are a set of their own: drop --params paper",
                         culprit="--fix" if opts.fix else "--free")
    if kind != "images" and (opts.params == "paper" or opts.refine_intrinsics
                             or opts.detection_weights):
        flag = ("--params" if opts.params == "paper" else "--refine-intrinsics"
                if opts.refine_intrinsics else "--detection-weights")
        raise InputError(f"{where}: {flag} is for images, and these are observations: {kind}",
                         culprit=flag)
    if mount == "tree" and opts.params == "paper":
        raise InputError(f"{where}: --params paper is the paper's chain; a tree's capture takes "
                         "--params full, offsets or placements", culprit="--params")
    if opts.params == "paper" and mount != "eye-to-hand":
        raise InputError("--params paper is the paper's eye-to-hand parameter set; use --params "
                         "full for an eye-in-hand rig", culprit="--params")
    if opts.params == "paper" and opts.refine_intrinsics:
        raise InputError("--params paper keeps the camera's intrinsics fixed, as the paper "
                         "does; drop --refine-intrinsics", culprit="--refine-intrinsics")
    if opts.refine_intrinsics and opts.hold_intrinsics:
        raise InputError("--refine-intrinsics and --hold-intrinsics ask for opposite things; "
                         "give one", culprit="--hold-intrinsics")
    least = {"irls_passes": 0, "reject_rounds": 0, "max_nfev": 1, "min_images": 1,
             "min_sweep_images": 3}
    for name, low in least.items():
        if getattr(opts, name) < low:
            flag = "--" + name.replace("_", "-")
            raise InputError(f"{flag} must be at least {low}, not {getattr(opts, name)}",
                             culprit=flag)


def provenance(source: str) -> str:
    """The comment calibrated.urdf carries: pincal, its version, the capture and the date of
    the fit (UTC; SOURCE_DATE_EPOCH, the reproducible-builds variable, fixes it)."""
    import datetime

    from .version import __version__

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc) if epoch
            else datetime.datetime.now(datetime.timezone.utc))
    return (f"calibrated by pincal {__version__} from {source} on {when:%Y-%m-%d} (UTC): the "
            "chain joints' <origin> corrected, everything else as in the input")


# ------------------------------------------------------------------------------ the stages
@dataclass
class Start:
    """Where the fine stage starts: joint corrections (n, 6), the sensor and target blocks
    (4, 4) [m], the classic model's fixed side, and how they were found."""

    used: str
    """'sweeps', 'initial_guess', 'hand_eye' or 'previous' (an earlier fit's solution)
    (:attr:`FitOutcome.start`)."""
    corrections: np.ndarray
    sensor: np.ndarray
    target: np.ndarray
    fixed: np.ndarray
    """camera_T_base eye-to-hand, board_T_base eye-in-hand."""
    rough: RoughModel | None = None
    tracks: list = field(default_factory=list)
    tool_points: np.ndarray | None = None
    """Points: the markers' offsets (M, 3) [m] on the tool, when not from sweeps."""
    hand_eye: HandEyeStart | None = None
    sessions: tuple = ()
    """Several sessions: each one's own :class:`Start` (the fields above then hold the fit's:
    the kinematics' corrections, and the sensor, target and fixed blocks (K, 4, 4), one per
    session)."""


def _starts(kin: KinematicModel, obs: Observations, Q: np.ndarray, opts: FitOptions) -> Start:
    """Several sessions: each one's start (:func:`_start` on its rows). The kinematics start
    from the first session with sweeps (its rough model), else nominal; a session whose own
    start had other kinematics has its placements re-fitted with the chain held at those
    (the classic fit, :func:`pincal.identify.fine.fit_placements`)."""
    ses = obs.session_of_row
    starts = []
    for k in range(obs.n_sessions):
        sub = obs.session_record(k)
        Qk = Q[ses == k]
        dk = sub.chain_data(Qk)
        if len(dk.rows) == 0:
            raise InputError(f"{sub.source}: the board was found in none of its "
                             f"{sub.n_rows} robot images (a session of this fit)",
                             culprit=sub.source)
        starts.append((_start(kin, sub, dk, Qk, opts), sub, dk))
    chosen = next((st for st, _, _ in starts if st.used == "sweeps"), None)
    corr = chosen.corrections if chosen is not None else np.zeros((kin.n, 6))
    S, G, fixed = [], [], []
    for st, sub, dk in starts:
        S_k, G_k = st.sensor, st.target
        if not np.array_equal(st.corrections, corr):
            S_k, G_k = _placements_at(kin, sub, dk, corr, st, opts)
        S.append(S_k)
        G.append(G_k)
        fixed.append(S_k if obs.tree is not None else
                     invert(G_k) if Mount(obs.mount).in_hand else S_k)
    used = (chosen.used if chosen is not None else
            "initial_guess" if all(st.used == "initial_guess" for st, _, _ in starts)
            else "hand_eye")
    tool_points = next((st.tool_points for st, _, _ in starts if st.tool_points is not None),
                       None)
    return Start(used, corr, np.array(S), np.array(G), np.array(fixed),
                 chosen.rough if chosen is not None else None,
                 chosen.tracks if chosen is not None else [], tool_points,
                 next((st.hand_eye for st, _, _ in starts if st.hand_eye is not None), None),
                 tuple(st for st, _, _ in starts))


def _placements_at(kin, sub: Observations, dk: ChainData, corr: np.ndarray, st: Start,
                   opts: FitOptions):
    """A session's sensor and target blocks re-fitted with the chain held at ``corr``, from
    its own start's (kinematics corrected by ``corr``)."""
    pm = ParameterMap(kin.joint_names, mount=sub.mount, tool_points=sub.markers)
    intr = sub.camera.intrinsics if sub.kind == "images" else None
    table = None
    free = pm.frame_indices()
    if sub.kind == "points":
        table = (st.tool_points if st.tool_points is not None
                 else tool_points_from(kin.with_corrections(st.corrections), st.sensor,
                                       dk.observations.joint_values, dk.observations.image_index,
                                       dk.observations.marker, dk.observations.points,
                                       len(sub.markers)))
        sb = pm.block(pm.sensor)
        free = np.arange(sb.start, sb.start + 6)
    model = chain_model(kin, pm, st.sensor, st.target, intr, table).hold_chain()
    x0 = pm.with_joint_corrections(pm.zeros(), corr)
    fit = fit_placements(model, dk.observations, x0, free, opts,
                         per_image=opts.classic_units_per_image)
    _, S, G, _ = model.state(fit.x)
    return S, G


def _start(kin: KinematicModel, obs: Observations, data: ChainData, Q: np.ndarray,
           opts: FitOptions) -> Start:
    """Rough identification from sweeps (the paper's protocol), else capture.yaml's
    initial_guess, else the start from any poses (:mod:`pincal.identify.start`); a tree's:
    its targets' hand-eye solutions (:func:`pincal.identify.start.tree_start`)."""
    if obs.tree is not None:
        return _tree_start(kin, obs, data, opts)
    mount = Mount(obs.mount)
    sweeps = find_sweeps(Q, opts.sweep_tol)
    records, moving = rough_records(obs)
    axes, problems = measure_axes(kin, sweeps, Q, records, moving, opts.min_sweep_images)
    if sum(a is not None for a in axes) >= 2 and not kin.mimics:  # a coupled joint: no sweep
        rough = rough_model(kin, sweeps, axes, Q, records, prior_m=opts.rough_prior_m,
                            prior_rad=np.radians(opts.rough_prior_deg),
                            problems=tuple(problems))
        corr, S_ref, G_ref = frame_references(rough, kin, mount.name)
        tracks = [None if a is None else corner_tracks(records, a.images, moving)
                  for a in rough.axes]
        return Start("sweeps", corr, S_ref, G_ref, rough.camera_T_base, rough, tracks)
    points = obs.kind == "points"
    guess = obs.initial_guess or {}
    S_ref, G_ref = mount.from_guess(guess)
    have_target = "tool_points" in guess if points else G_ref is not None
    if S_ref is not None and have_target:
        tool_points = None
        if points:
            G_ref = np.eye(4)  # markers stand in for the target frame
            tool_points = np.array([guess["tool_points"][m] for m in obs.markers])
        fixed = invert(G_ref) if mount.in_hand else S_ref  # camera_T_base, or board_T_base
        return Start("initial_guess", np.zeros((kin.n, 6)), S_ref, G_ref, fixed,
                     tool_points=tool_points)
    return _hand_eye(kin, obs, data, opts, mount)


def _tree_start(kin: KinematicModel, obs: Observations, data: ChainData,
                opts: FitOptions) -> Start:
    """A tree's start: the nominal kinematics and each target's hand-eye solution."""
    from .identify.start import tree_rigid_start, tree_start

    if obs.kind == "points":  # a tracker's: the nominal chain, the markers' starts
        he = tree_rigid_start(kin, obs.tree, data.observations, obs.markers)
        return Start("hand_eye", np.zeros((kin.n, 6)), he.sensor, he.target, he.sensor,
                     tool_points=he.tool_points, hand_eye=he)
    try:
        he = tree_start(kin, obs.tree, data.observations, data.rows,
                        obs.measured_sensor_T_target(),
                        obs.camera.intrinsics if obs.kind == "images" else None, opts)
    except ValueError as exc:
        raise InputError(f"{obs.source}: no start could be found from these poses ({exc}); "
                         "add poses that turn each target about different axes",
                         culprit=obs.source) from None
    return Start("hand_eye", np.zeros((kin.n, 6)), he.sensor, he.target, he.sensor,
                 hand_eye=he)


def check_tree(kin: KinematicModel, tree, where) -> None:
    """A tree's targets must each move relative to the sensor: a target whose frame and the
    sensor's hang from the same joints shows no joint at all (bad input naming it)."""
    if tree is None:
        return
    s = kin.supports(tree.sensor_frame) if tree.carried else np.zeros(kin.n, bool)
    for t in tree.targets:
        if not np.any(kin.supports(t.frame) ^ s):
            between = f"'{tree.sensor_frame}'" if tree.carried else "the root"
            raise InputError(f"{where}: target '{t.name}' ({t.frame}) moves with {between}: no "
                             "movable joint lies between it and the sensor, so its images "
                             "show none", culprit=t.name)


def _hand_eye(kin: KinematicModel, obs: Observations, data: ChainData, opts: FitOptions,
              mount: Mount) -> Start:
    """The start from any poses: nominal kinematics, a closed-form hand-eye solution."""
    o = data.observations
    try:
        if obs.kind == "points":
            he = rigid_start(kin, o.joint_values, o.image_index, o.marker, o.points,
                             len(obs.markers))
        else:
            missing = rotation_problem(kin, o.joint_values, mount.name)
            if missing:
                raise InputError(f"{obs.source}: {missing}", culprit=obs.source)
            intr = obs.camera.intrinsics if obs.kind == "images" else None
            he = hand_eye_start(kin, mount.name, o, data.rows, obs.measured_sensor_T_target(),
                                intr, opts)
    except ValueError as exc:
        raise InputError(f"{obs.source}: no start could be found from these poses ({exc}); "
                         "add poses that turn the tool about different axes, sweeps, or "
                         "capture.yaml's initial_guess", culprit=obs.source) from None
    fixed = invert(he.target) if mount.in_hand else he.sensor
    return Start("hand_eye", np.zeros((kin.n, 6)), he.sensor, he.target, fixed,
                 tool_points=he.tool_points, hand_eye=he)


def camera_intrinsics(obs: Observations):
    """(intrinsics for :func:`pincal.model.predict.chain_model`, camera_of_session or None):
    None for observations other than images, one camera's Intrinsics, or with sessions of
    several cameras a list of them and each session's camera."""
    if obs.kind != "images":
        return None, None
    cams = obs.cameras
    if len(cams) == 1:
        return cams[0].intrinsics, None
    return [c.intrinsics for c in cams], obs.camera_of_session


def refines_intrinsics(obs: Observations, opts: FitOptions) -> bool:
    """Whether the fit refines K and dist with the kinematics: asked for
    (``--refine-intrinsics``), or by default when they were calibrated from the images (their
    covariance known, so :func:`intrinsics_prior` holds them near calibrateCamera's estimate)
    and not held (``--hold-intrinsics``). Given intrinsics (capture.yaml, camera_info) are held
    by default: without a covariance, the weakly seen ones would be fixed and the rest could
    take up kinematic error. The paper's parameter set holds them, as the paper does."""
    if (obs.kind != "images" or opts.params == "paper" or opts.hold_intrinsics
            or "intrinsics" in opts.fix or len(getattr(obs, "camera_names", (None,))) > 1):
        return False
    if opts.refine_intrinsics:
        return True
    return opts.intrinsics_prior and obs.camera.covariance is not None


def _fine_model(kin, obs: Observations, data: ChainData, opts: FitOptions, st: Start, Q):
    """(chain model of the fit, its start x, candidate parameters or None). With --params
    offsets or placements the chain starts at the URDF's own kinematics (the rough stage's
    corrections would otherwise stay in the parameters these sets hold)."""
    corr, S_ref, G_ref = st.corrections, st.sensor, st.target
    if opts.params in ("offsets", "placements"):
        corr = np.zeros_like(corr)
    intr, cam_of = camera_intrinsics(obs)
    if opts.params == "paper":
        pm = PaperParameterMap(kin, G_ref)
        return (chain_model(kin, pm, S_ref, G_ref, intr), pm.from_full_start(kin, corr), None)
    terms = model_terms(kin, data, opts)
    pm = ParameterMap(kin.joint_names, intrinsics=refines_intrinsics(obs, opts),
                      mount=obs.mount, tool_points=obs.markers, sessions=obs.session_labels,
                      terms=terms, tree=obs.tree)
    table = None
    cand = None
    if obs.kind == "points":
        if st.tool_points is not None:
            table = np.asarray(st.tool_points, float)
        else:
            o = data.observations
            table = tool_points_from(kin.with_corrections(corr), _per_row(S_ref, obs), Q,
                                     o.image_index, o.marker, o.points, len(obs.markers))
        # the markers stand in for the target blocks
        cand = np.setdiff1d(np.arange(pm.size), pm.target_indices())
    model = chain_model(kin, pm, S_ref, G_ref, intr, table, cam_of)
    chosen = select_candidates(pm, kin, opts.params, opts.fix, opts.free)
    if chosen is not None:
        cand = chosen if cand is None else np.intersect1d(chosen, cand)
    return model, pm.with_joint_corrections(pm.zeros(), corr), cand


def model_terms(kin: KinematicModel, data: ChainData, opts: FitOptions):
    """The non-geometric terms of ``--model`` (:func:`pincal.model.terms.term_set`) on the
    fit's rows, or None for the geometric model; ``--model-joints`` and ``--weights`` named
    (bad input naming an unknown joint or frame)."""
    if opts.model in ("geometric", "auto"):
        return None
    joints = None
    if opts.model_joints:
        names = list(kin.joint_names)
        for nm in opts.model_joints:
            if nm not in names:
                raise JointNameError(nm, names, "--model-joints")
        joints = [names.index(nm) for nm in opts.model_joints]
    for frame in opts.weights:
        if not kin.has_frame(frame):
            raise InputError(f"--weights {frame}: no such frame in {kin.source}",
                             culprit=frame)
    if opts.payload < 0:
        raise InputError(f"--payload must be a mass of at least 0 kg, not {opts.payload}",
                         culprit="--payload")
    terms = term_set(kin, data.observations.joint_values, opts.model, joints,
                     opts.weights or None, payload=opts.payload)
    return terms if len(terms) else None


def _classic_model(kin, obs: Observations, data: ChainData, st: Start, Q):
    """The classic model (nominal chain, placements to be fitted) and its free parameters.
    It starts from the hand-eye start's placements when there is one (found on the rows that
    agree), else from the fixed side and the chordal mean of what the chain leaves."""
    fixed, S_ref = st.fixed, st.sensor
    pm = ParameterMap(kin.joint_names, mount=obs.mount, tool_points=obs.markers,
                      sessions=obs.session_labels, tree=obs.tree)
    if obs.tree is not None:  # the start's placements, found with the nominal chain
        intr, cam_of = camera_intrinsics(obs)
        table = st.tool_points if obs.kind == "points" else None
        model = chain_model(kin, pm, st.sensor, st.target, intr, table, cam_of).hold_chain()
        if obs.kind == "points":  # the tracker and the markers (they stand in for targets)
            sensors = np.setdiff1d(pm.frame_indices(), pm.target_indices())
            return model, np.r_[sensors, np.arange(pm.block("tool_points").start, pm.size)]
        return model, pm.frame_indices()
    if obs.kind == "points":
        o = data.observations
        table = tool_points_from(kin, _per_row(S_ref, obs), Q, o.image_index, o.marker,
                                 o.points, len(obs.markers))
        model = chain_model(kin, pm, S_ref, np.eye(4), None, table).hold_chain()
        sensors = np.setdiff1d(pm.frame_indices(), pm.target_indices())
        return model, np.r_[sensors, np.arange(pm.block("tool_points").start, pm.size)]
    measured = obs.measured_sensor_T_target()
    rows = data.rows
    intr, cam_of = camera_intrinsics(obs)
    # placements alone are fitted: the chain is held (no regressor), and its forward
    # kinematics at the rows, computed once here, serve every evaluation of the fit
    model = chain_model(kin, pm, np.eye(4), np.eye(4), intr, None, cam_of).hold_chain()
    F = model.chain_forward(pm.joint_corrections(pm.zeros()), data.observations.joint_values)
    mount = Mount(obs.mount)
    if st.hand_eye is not None and not st.sessions:
        model.sensor_ref, model.target_ref = st.sensor, st.target
    elif not st.sessions:
        model.sensor_ref, model.target_ref = mount.moving_block(fixed, F,
                                                                [measured[i] for i in rows])
    else:  # per session: its hand-eye start's placements, or its fixed side and the mean
        ses = data.observations.session
        S, G = [], []
        for k, sk in enumerate(st.sessions):
            if sk.hand_eye is not None:  # found with the nominal chain: the classic's start
                S.append(sk.sensor)
                G.append(sk.target)
                continue
            sel = np.flatnonzero(ses == k)
            S_k, G_k = mount.moving_block(sk.fixed, F[sel], [measured[rows[i]] for i in sel])
            S.append(S_k)
            G.append(G_k)
        model.sensor_ref, model.target_ref = np.array(S), np.array(G)
    return model, pm.frame_indices()


def _per_row(blocks: np.ndarray, obs: Observations) -> np.ndarray:
    """A block per record row: (4, 4) as it is for one session, else (K, 4, 4) by session."""
    blocks = np.asarray(blocks, float)
    return blocks[obs.session_of_row] if blocks.ndim == 3 else blocks


def intrinsics_prior(obs: Observations, model, opts: FitOptions) -> Prior | None:
    """With the intrinsics refined and calibrated from the images (a covariance known): the
    prior N(calibrateCamera's estimate, its covariance) on them. The robot images are in both
    the calibration and the fit, so their share of what the prior knows counts twice; with
    calibrateCamera's stds about ten times the fit's (the chain ties the views together) that
    is about 1% of the fit's information."""
    pm = model.parameters
    if (not opts.intrinsics_prior or obs.kind != "images" or obs.camera.covariance is None
            or not getattr(pm, "has_intrinsics", False)):
        return None
    sl = pm.slice("intrinsics")
    try:
        return Prior.from_covariance(np.arange(sl.start, sl.stop), obs.camera.covariance)
    except np.linalg.LinAlgError:  # a covariance that is not positive definite: no prior
        return None


def intrinsics_covariance(kin, obs: Observations, data: ChainData, model, fine,
                          opts: FitOptions) -> np.ndarray:
    """What the intrinsics' own uncertainty adds to the covariance of the free parameters.

    The fit holds K and dist at calibrateCamera's estimate k; to first order the solution moves
    by dx = -A dk, A = (J_F^T J_F)^-1 J_F^T J_k, with J_F, J_k the corner Jacobian over the
    free parameters and over the intrinsics at the solution, so the covariance grows by
    A C_k A^T, C_k the intrinsics' covariance (:func:`pincal.vision.intrinsics.calibrate`;
    the focal lengths correlate at 0.99, so the diagonal alone would overstate it). A is a
    regression of the intrinsics' columns on the free ones, the same from every well-spread
    share of the corners: it is computed on ``intrinsics_units_per_image`` of each image's
    inliers."""
    keep = fine.inliers.copy()
    if opts.intrinsics_units_per_image > 0:
        keep[keep] = spread_units(data.observations.subset(keep),
                                  opts.intrinsics_units_per_image)
    clean = data.observations.subset(keep)
    H, C = model.intrinsics_information(fine.x, clean, fine.free)
    # A = (J_F^T J_F)^-1 J_F^T J_k on unit columns (the normal matrix of a few tens of columns)
    cn = np.sqrt(np.maximum(np.diag(H), 0.0))
    cn[cn == 0] = 1.0
    A = np.linalg.lstsq(H / np.outer(cn, cn), C / cn[:, None], rcond=None)[0] / cn[:, None]
    return A @ obs.camera.covariance @ A.T


def warm_start(prev: FitOutcome) -> Start:
    """A start at an earlier fit's solution (``watch``: the fit restarts from the last one as
    images come in): its joint corrections and placements (one session)."""
    fm = prev.model.full_parameters
    corr = fm.joint_corrections(prev.model.full_vector(prev.fine.x))
    _, S, G, extra = prev.model.state(prev.fine.x)
    points = prev.observations.kind == "points"
    if prev.observations.tree is not None:  # a tree's: the sensor is its fixed side
        fixed = S
    else:
        fixed = invert(G) if Mount(prev.observations.mount).in_hand else S
    return Start("previous", corr, S,
                 np.eye(4) if points and prev.observations.tree is None else G, fixed,
                 tool_points=np.asarray(extra, float) if points else None)


def run_fit(kin: KinematicModel, obs: Observations, opts: FitOptions,
            progress_factory=None, seconds: dict | None = None,
            start: Start | None = None) -> FitOutcome:
    """Rough (or initial guess) -> fine -> classic on an observations record; nothing is
    written. ``seconds`` may carry the observation stage's time ('detect').

    BLAS runs on one thread here: the matrices are small (tens of columns), and a thread pool
    spinning on them doubled the fine stage's time beside one busy process (0.41 s on one
    thread, quiet or loaded, against 0.52 s quiet and 0.9-1.1 s loaded on two). Freed blocks
    are kept in the heap for reuse (:func:`pincal.observe.detection.keep_heap`)."""
    keep_heap()
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_fit(kin, obs, opts, progress_factory, seconds, start=start)


def _fine_with_terms(kin, obs: Observations, data: ChainData, opts: FitOptions, st: Start, Q,
                     model, x_rough: np.ndarray, cand, weights) -> FineResult:
    """(FineResult, (geometric model, its FineResult), SessionNoise or None): the fine stage
    with non-geometric terms (sessions weighed by the geometric fit's noise of each):
    the outliers are the geometric fit's (rows and
    corners it rejects), and the terms are fitted on the rest, robust (Huber) but with no
    rejection of their own. A model with more freedom judging its own outliers trims the
    rows it fits worst and bends to the rest: on the Motoman's tracker data, 13% of the rows
    went that way and the held-out error grew from 1.75 to 2.27 mm."""
    geo_model, x_geo, cand_geo = _fine_model(kin, obs, data, replace(opts, model="geometric"),
                                             st, Q)

    def geo_fit(x0):
        return fine_fit(geo_model, data.observations, x_geo if x0 is None else x0, opts,
                        corner_ids=data.unit_ids, candidates=cand_geo,
                        min_images=opts.min_images, weights=weights,
                        prior=intrinsics_prior(obs, geo_model, opts))

    geo, noise = (fit_by_session(geo_fit, geo_model, data.observations) if opts.session_noise
                  else (geo_fit(None), None))
    x0 = np.array(x_rough, float)
    x0[:geo_model.parameters.size] = geo.x  # the terms' blocks come last, from zero
    w = None if weights is None else np.asarray(weights, float).copy()
    if geo.rejected_corners:  # the corners the geometric fit rejected weigh nothing
        w = np.ones(data.observations.n_units) if w is None else w
        w[~geo.inliers & ~np.isin(data.observations.image_index, list(geo.rejected_images))] = 0.0
    model.session_scale = None if noise is None else noise.scale  # the geometric fit's
    try:
        fine = fine_fit(model, data.observations, x0, opts, corner_ids=data.unit_ids,
                        candidates=cand, min_images=opts.min_images,
                        exclude_images=list(geo.rejected_images), reject=False, weights=w,
                        prior=intrinsics_prior(obs, model, opts))
    finally:
        model.session_scale = None
    fine.rejected_images = dict(geo.rejected_images)
    fine.rejected_corners = list(geo.rejected_corners)
    fine.inliers = fine.inliers & geo.inliers
    return fine, (geo_model, geo), noise


AUTO_MODELS = ("geometric", "compliance", "harmonic", "full")
"""What ``--model auto`` chooses from, simplest first (a tree's: :data:`TREE_AUTO_MODELS`)."""
TREE_AUTO_MODELS = ("geometric", "compliance", "lateral", "harmonic", "full")
"""A tree's ``--model auto`` candidates: lateral compliance beside the others."""
AUTO_TIE = 0.005
"""``--model auto`` keeps the simpler model unless a richer one predicts better by this share."""


def choose_model(kin: KinematicModel, obs: Observations, Q: np.ndarray,
                 opts: FitOptions) -> dict:
    """``--model auto``: k-fold cross-validation (``--folds``, rows assigned to folds by a
    seeded permutation) of each of :data:`AUTO_MODELS` (a tree's :data:`TREE_AUTO_MODELS`) on
    the fit's own used rows: each fold
    fitted on the others (the whole fit: start, fine stage, rejections) and scored on its own
    rows (RMS of their residuals: px, or mm); the model with the least pooled held-out RMS,
    the simpler one unless a richer one is better by :data:`AUTO_TIE`. Returns report.json's
    ``model.auto``: {chosen, folds, unit, candidates: {model: {rms, per_fold}}}."""
    rows = np.flatnonzero(obs.used)
    k = max(2, min(int(opts.folds), len(rows) // max(opts.min_images, 2)))
    fold_of = np.empty(len(rows), int)
    fold_of[np.random.default_rng(0).permutation(len(rows))] = np.arange(len(rows)) % k
    metric = "px" if obs.kind == "images" else "position_mm"
    out = {"folds": k, "unit": "px" if obs.kind == "images" else "mm", "candidates": {}}
    models = TREE_AUTO_MODELS if kin.is_tree else AUTO_MODELS
    for cand in models:
        per_fold, sq, n = [], 0.0, 0
        for f in range(k):
            train, test = rows[fold_of != f], rows[fold_of == f]
            fo = _run_fit(kin, obs.subset(train), replace(opts, model=cand))
            sub = obs.subset(test)
            data = sub.chain_data(Q[test])
            if fo.model.n_sessions > 1 and data.observations.session is None:
                raise InputError("a fold lost its sessions", culprit="--model")
            totals, _ = errors_by_row(fo.model, fo.fine.x, data)
            units = data.observations.n_units
            per_fold.append(totals[metric]["rms"])
            sq += totals[metric]["rms"] ** 2 * units
            n += units
        out["candidates"][cand] = {"rms": float(np.sqrt(sq / max(n, 1))),
                                   "per_fold": [float(v) for v in per_fold]}
    best = models[0]
    for cand in models[1:]:
        if out["candidates"][cand]["rms"] < (1 - AUTO_TIE) * out["candidates"][best]["rms"]:
            best = cand
    out["chosen"] = best
    return out


def _run_fit(kin: KinematicModel, obs: Observations, opts: FitOptions,
             progress_factory=None, seconds: dict | None = None,
             judge_hand_eye: bool = True, start: Start | None = None) -> FitOutcome:
    if opts.model == "auto":
        check_options(obs.kind, obs.mount, opts, obs.source)
        t0 = time.perf_counter()
        Q = obs.joint_values(kin)
        check_joint_limits(kin, Q, obs.names, obs.table_path)
        choice = choose_model(kin, obs, Q, opts)
        t_auto = time.perf_counter() - t0
        fo = _run_fit(kin, obs, replace(opts, model=choice["chosen"]), progress_factory,
                      seconds)
        fo.model_choice = choice
        fo.seconds["auto"] = t_auto
        fo.seconds["total"] += t_auto
        return fo
    secs = {"detect": 0.0, "rough": 0.0, "fine": 0.0, "total": 0.0, **(seconds or {})}
    before = secs["detect"] + secs.get("recover", 0.0)
    t0 = time.perf_counter()
    check_options(obs.kind, obs.mount, opts, obs.source)
    if opts.model != "geometric" and opts.params in ("paper", "placements"):
        raise InputError(f"--model {opts.model} adds terms to the kinematics, which --params "
                         f"{opts.params} " + ("replaces by the paper's D-H set" if
                                              opts.params == "paper" else "holds")
                         + ": give --params full or offsets", culprit="--model")
    if obs.sessions and opts.params == "paper":
        raise InputError("--params paper is the paper's parameter set of one session; give "
                         "--params full for several capture folders", culprit="--params")
    bar = progress_factory(3, "fitting") if progress_factory else None
    Q = obs.joint_values(kin)
    check_joint_limits(kin, Q, obs.names, obs.table_path)
    data = obs.chain_data(Q)
    n_used = len(data.rows)
    if obs.kind == "images" and n_used == 0:
        raise InputError(f"{obs.source}: the board was found in none of the {obs.n_rows} robot "
                         "images; check the board description in capture.yaml against the "
                         "printed board", culprit=obs.source)
    if n_used < opts.min_images:
        seen = ("the board was found in " if obs.kind == "images" else "") + str(n_used)
        raise InputError(f"{obs.source}: {seen} {obs.what}; at least {opts.min_images} are "
                         "needed (the paper's protocol takes 10 per joint)", culprit=obs.source)
    st = (start if start is not None else
          _starts(kin, obs, Q, opts) if obs.sessions else _start(kin, obs, data, Q, opts))
    secs["rough"] = time.perf_counter() - t0
    if bar:
        bar.update()
    t1 = time.perf_counter()
    model, x_rough, cand = _fine_model(kin, obs, data, opts, st, Q)
    weights = None
    if opts.detection_weights:
        rms = np.array([obs.images[i].rms_px for i in data.rows])
        s0 = float(np.median(rms))
        weights = ((s0 / np.maximum(rms, s0)) ** 2)[data.observations.image_index]
    terms = getattr(model.full_parameters, "terms", None)
    geometric = None
    if terms is not None:
        fine, geometric, noise = _fine_with_terms(kin, obs, data, opts, st, Q, model, x_rough,
                                                  cand, weights)
    else:
        def one_fit(x0):
            return fine_fit(model, data.observations, x_rough if x0 is None else x0, opts,
                            corner_ids=data.unit_ids, candidates=cand,
                            min_images=opts.min_images, weights=weights,
                            prior=intrinsics_prior(obs, model, opts))

        fine, noise = (fit_by_session(one_fit, model, data.observations)
                       if opts.session_noise else (one_fit(None), None))
    if (obs.kind == "images" and not model.full_parameters.has_intrinsics
            and obs.camera.covariance is not None and len(obs.camera_names) == 1):
        fine.covariance = fine.covariance + intrinsics_covariance(kin, obs, data, model, fine, opts)
    if bar:
        bar.update()
    # the classic model: nominal kinematics, best placements, on the same rows (those with a
    # wrong joint reading left out)
    classic_model, cc = _classic_model(kin, obs, data, st, Q)
    classic = fit_placements(classic_model, data.observations, classic_model.parameters.zeros(),
                             cc, opts, exclude_images=list(fine.rejected_images),
                             per_image=opts.classic_units_per_image)
    secs["fine"] = time.perf_counter() - t1
    if bar:
        bar.update()
        bar.close()
    fo = FitOutcome(kin, obs, data, st.rough, st.used, model, x_rough, fine, classic_model,
                    classic, secs, st.tracks, st.hand_eye, st.sessions,
                    geometric=geometric, session_noise=noise)
    if opts.params == "placements" and judge_hand_eye:
        # the residual is the robot's pose error, one per image: the stds say so
        fine.covariance = pose_error_covariance(model, data.observations, fine)
        fo.hand_eye_budget = hand_eye_budget(fo, opts)
    secs["total"] = before + time.perf_counter() - t0
    return fo


def hand_eye_budget(fo: FitOutcome, opts: FitOptions) -> dict:
    """What the residual of a fit with its kinematics held is made of
    (:mod:`pincal.identify.handeye_check`): detection, the lens (the same fit with the
    intrinsics refined, when they were held), the robot's own error."""
    from .identify.handeye_check import image_budget, measured_budget

    if fo.observations.kind != "images":
        return measured_budget(fo)
    from .model.camera import Intrinsics
    from .vision.pnp import board_pose

    _, _, _, extra = fo.model.state(fo.fine.x)
    size = fo.observations.camera.image_size
    refined = None
    if fo.model.full_parameters.has_intrinsics:
        intr = Intrinsics.from_vector(extra, size)
    else:
        intr = fo.observations.camera.intrinsics
        if len(fo.observations.camera_names) == 1:
            other = _run_fit(fo.kin, fo.observations,
                             replace(opts, refine_intrinsics=True, hold_intrinsics=False,
                                     fix=tuple(f for f in opts.fix if f != "intrinsics")),
                             judge_hand_eye=False)
            r = other.model.residuals(other.fine.x, other.data.observations).reshape(-1, 2)
            d = np.linalg.norm(r[other.fine.inliers], axis=1)
            refined = float(np.sqrt(np.mean(d ** 2))) if d.size else None
    return image_budget(fo, intr, board_pose, refined)


# ------------------------------------------------------------------------------ fit
def write_outputs(fo: FitOutcome, opts: FitOptions, urdf: Path, out: Path,
                  figures: bool = True, report: dict | None = None, painter=None,
                  png: bool = False) -> dict:
    """The model (calibrated.urdf, or suspect.urdf when a quality gate failed),
    observations.json, report.json and (``figures``) view3d.html and report.html (and with
    ``png`` the figures as PNG files, drawn in ``painter``'s processes if given) under ``out``;
    returns the report.

    Everything is written into a temporary folder inside ``out`` first and moved into place
    when complete (the model last), so an interrupted fit never leaves a half-written file;
    pincal's own files of an earlier fit are removed, so a stale calibrated.urdf never stays
    beside a suspect one."""
    out.mkdir(parents=True, exist_ok=True)
    report = report or build_report(fo, opts, urdf)
    model_file = "calibrated.urdf" if report["verdict"]["ok"] else "suspect.urdf"
    report["model_file"] = model_file
    fm = fo.model.full_parameters
    with tempfile.TemporaryDirectory(dir=out, prefix=".pincal-") as tmp:
        stage = Path(tmp)
        corrections = fm.joint_corrections_by_name(fo.model.full_vector(fo.fine.x))
        if fo.geometric is not None:  # the URDF holds the best geometry without the terms
            g_model, g_fine = fo.geometric
            corrections = g_model.full_parameters.joint_corrections_by_name(
                g_model.full_vector(g_fine.x))
        write_corrected_urdf(urdf, stage / model_file, corrections,
                             note=provenance(fo.observations.source))
        if report["verdict"]["ok"]:  # a suspect model leaves nothing a driver would read
            written = write_exports(urdf, corrections, fo.kin.joint_names, report, stage)
            if opts.params == "placements":
                written["handeye"] = write_handeye(report, fo.kin.root_frame, stage /
                                                   "handeye.yaml")
            if report["model"]["terms"]:
                written["compensation"] = write_compensation(report, stage /
                                                             "compensation.yaml")
            report["exports"] = sorted(p.name for p in written.values())
        else:
            report["exports"] = []
            if opts.params == "placements":  # the result, named as suspect
                report["exports"] = [write_handeye(report, fo.kin.root_frame, stage /
                                                   "suspect.handeye.yaml").name]
        fo.observations.write(stage / "observations.json")
        write_json(report, stage / "report.json")
        if figures:  # matplotlib is imported only when PNG figures are drawn
            from .outputs.report.painter import write_figures

            write_figures(fo, report, stage, painter, png=png)
        for name in OWN_FILES:
            (out / name).unlink(missing_ok=True)
        for p in sorted(stage.iterdir(), key=lambda p: p.name == model_file):
            os.replace(p, out / p.name)
    return report


def chain_of(urdf, tool_frame: str, tree=None) -> KinematicModel:
    """The chain a fit runs on: to the tool frame, or a tree's to every target's frame and the
    sensor's."""
    if tree is None:
        return KinematicModel.from_urdf(urdf, tool_frame)
    frames = tree.frames
    return KinematicModel.from_urdf(urdf, frames[0], frames=frames[1:])


def fit_outcome(urdf: str | Path, captures: str | Path | None = None,
                opts: FitOptions | None = None, progress_factory=None,
                observations: str | Path | None = None, search=None) -> FitOutcome:
    """Every stage from a capture folder (a path, or a :class:`pincal.inputs.captures.Capture`
    already read), or from an observations.json; nothing is written. ``search``: the capture's
    corner search, started before (:func:`pincal.observe.detection.capture_search`); the detection
    time then counts from its start."""
    opts = opts or FitOptions()
    t0 = time.perf_counter() if search is None else search.started
    if isinstance(captures, list | tuple) and len(captures) == 1:
        captures = captures[0]
    if isinstance(captures, list | tuple) and observations is None:
        return _sessions_outcome(urdf, captures, opts, progress_factory, t0)
    if observations is not None:
        rec = Observations.read(observations)
        check_options(rec.kind, rec.mount, opts, observations)
        kin = chain_of(urdf, rec.tool_frame, rec.tree)
    else:
        if captures is None:
            raise InputError("fit needs a capture folder or --observations FILE",
                             culprit="captures")
        capture = captures if isinstance(captures, Capture) else read_capture(captures)
        check_options(capture.observations, capture.mount, opts, capture.yaml_path)
        kin = chain_of(urdf, capture.tool_frame, capture.tree)
        check_tree(kin, capture.tree, capture.yaml_path)
        capture.joint_values(kin)  # joint names checked before any image is decoded
        rec = observe(capture, progress_factory, opts.intrinsics_robot_images,
                      max_views=opts.intrinsics_max_views, chain_joints=kin.joint_names,
                      search=search)
    detect = time.perf_counter() - t0
    fo = run_fit(kin, rec, opts, progress_factory, {"detect": detect})
    if observations is None and opts.recover_boards and candidates(rec):
        t1 = time.perf_counter()
        more, names = recover_boards(capture, fo)
        if names:  # the fit again, with the boards found where the first one put them
            recover = fo.seconds["total"] - detect + time.perf_counter() - t1
            fo = run_fit(kin, more, opts, progress_factory,
                         {"detect": detect, "recover": recover})
        else:
            fo.seconds["recover"] = time.perf_counter() - t1
            fo.seconds["total"] += fo.seconds["recover"]
    return fo


def _sessions_outcome(urdf, captures, opts: FitOptions, progress_factory, t0) -> FitOutcome:
    """:func:`fit_outcome` of several capture folders (:mod:`pincal.observe.sessions`). The
    boards missed by detection are not searched for again here (one folder's fit does)."""
    folders = [c if isinstance(c, Capture) else read_capture(c) for c in captures]
    for c in folders:
        check_options(c.observations, c.mount, opts, c.yaml_path)
    kin = chain_of(urdf, folders[0].tool_frame, folders[0].tree)
    check_tree(kin, folders[0].tree, folders[0].yaml_path)
    for c in folders:
        c.joint_values(kin)  # joint names checked before any image is decoded
    rec = observe_sessions(folders, progress_factory,
                           robot_images_join=opts.intrinsics_robot_images,
                           max_views=opts.intrinsics_max_views, chain_joints=kin.joint_names)
    return run_fit(kin, rec, opts, progress_factory, {"detect": time.perf_counter() - t0})


def fit(urdf: str | Path, captures: str | Path | None, out: str | Path,
        opts: FitOptions | None = None, progress_factory=None,
        observations: str | Path | None = None, validate: str | Path | None = None,
        overwrite: bool = False, painter=None, png: bool = False, search=None,
        task: str | Path | None = None, point: str | None = None) -> dict:
    """Calibrate: write OUT/calibrated.urdf (OUT/suspect.urdf when a quality gate fails),
    OUT/report.json, OUT/observations.json, figures and report.html; returns the report.

    ``observations``: an observations.json of an earlier fit; the capture folder (images or
    CSVs) is then not read. ``validate``: a capture folder of other poses, evaluated with the
    calibration (report.json ``accuracy.validation``). ``overwrite``: an OUT that holds files
    is accepted, and pincal's own files there replaced. ``png``: the figures as PNG files too
    (matplotlib), drawn by ``painter``, a :class:`pincal.outputs.report.painter.Painter` already
    started (the command line starts one before the solver's libraries load), or by one
    started here. ``search``: the capture's corner search, already started (the command line
    starts it as soon as capture.yaml is read). ``task``: a task.csv whose poses' predicted
    accuracy goes into report.json ``accuracy.task``; ``point``: ``--point`` (the tool point of
    the accuracy figures: 'target' or 'x,y,z' [m] in the tool frame)."""
    from .identify.accuracy import PointSpec
    from .inputs.task import read_task

    opts = opts or FitOptions()
    urdf, out = Path(urdf), Path(out)
    spec = PointSpec.parse(point)
    folders = list(captures) if isinstance(captures, list | tuple) else [captures]
    roots = [c.root if isinstance(c, Capture) else c for c in folders]
    inputs = [urdf] + [Path(p) for p in (*roots, observations, validate, task)
                       if p is not None]
    check_out_folder(out, inputs, overwrite)
    if validate is not None:
        read_capture(validate)  # bad input named before the fit runs
    task_rows = None
    if task is not None:  # read before the fit: bad input named at once
        first = folders[0]
        tool = (Observations.read(observations).tool_frame if first is None
                else first.tool_frame if isinstance(first, Capture)
                else read_capture(first).tool_frame)
        task_rows = read_task(task, KinematicModel.from_urdf(urdf, tool))
    from .outputs.report.painter import Painter

    # the drawing processes (PNG figures only) start now: their matplotlib import runs beside
    # the fit
    with Painter(processes=0 if painter or not png else min(2, os.cpu_count() or 1)) as own:
        painter = painter or own
        fo = fit_outcome(urdf, captures, opts, progress_factory, observations, search)
        report = build_report(fo, opts, urdf, task_rows, spec)
        if validate is not None:
            from .commands.evaluate import evaluate, validation_entry

            ev = evaluate(urdf, validate, Calibration(report, "the calibration"),
                          progress_factory)
            report["accuracy"]["validation"] = validation_entry(ev)
        return write_outputs(fo, opts, urdf, out, report=report, painter=painter, png=png)
