"""The stages of a fit in order, data handed forward only (:func:`fit_outcome`; the fit
command's order of work, validation and the other commands: :mod:`pincal.commands`).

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

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .errors import InputError, JointNameError
from .identify.auto import AUTO_MODELS, choose_model, pick
from .identify.earlier import earlier_prior, earlier_sigma, release_moved
from .identify.fine import (
    FineResult,
    SolveResult,
    fine_fit,
    fit_placements,
)
from .identify.models import (
    classic_model_of,
    fine_model,
    intrinsics_prior,
    intrinsics_sensitivity,
    per_session_joints,
    tolerance_widths,
)
from .identify.pose_noise import estimate as estimate_pose_noise
from .identify.pose_noise import pose_error_covariance, sandwich
from .identify.reidentified import ROUNDS as REID_ROUNDS
from .identify.reidentified import clusters, corrected, refreshed
from .identify.reidentified import entries as reid_entries
from .identify.rough import (
    RoughModel,
)
from .identify.row_noise import row_scales
from .identify.selection import PARAMS
from .identify.stages import Start, check_tree, find_start, session_starts
from .identify.start import HandEyeStart
from .identify.variance import SessionNoise, fit_by_session
from .inputs.captures import Capture, read_capture
from .inputs.limits import check_joint_limits
from .inputs.offpath import filled, need_posture
from .model.chain import KinematicModel
from .model.geometry import invert
from .model.placement import Mount
from .observe.detection import keep_heap
from .observe.record import ChainData, Observations, observe
from .observe.recovery import candidates, recover_boards
from .observe.sessions import observe_sessions
from .options import FitOptions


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
    earlier: dict | None = None
    """``--prior``: report.json ``prior`` (:func:`release_moved`)."""
    per_session: dict | None = None
    """``--per-session``: report.json ``per_session`` (:func:`_per_session_fit`)."""
    row_noise: object = None
    """poses.csv's own standard deviations and the weights they gave
    (:class:`pincal.identify.row_noise.RowNoise`), or None."""
    reidentified: list | None = None
    """Rows whose target was measured re-identified: report.json ``reidentified``
    (:func:`reidentify`)."""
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
    if opts.per_session and opts.model != "geometric":
        raise InputError(f"--per-session frees joints of the geometric model per session, and "
                         f"--model {opts.model} adds terms shared by the sessions: give one",
                         culprit="--per-session")
    least = {"irls_passes": 0, "reject_rounds": 0, "max_nfev": 1, "min_images": 1,
             "min_sweep_images": 3}
    for name, low in least.items():
        if getattr(opts, name) < low:
            flag = "--" + name.replace("_", "-")
            raise InputError(f"{flag} must be at least {low}, not {getattr(opts, name)}",
                             culprit=flag)


# ------------------------------------------------------------------------------ the stages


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
    written. ``seconds`` may carry the observation stage's time ('detect'). BLAS runs on one
    thread here (the matrices have tens of columns; docs/method.md, "Measured reasons"), and
    freed blocks are kept in the heap for reuse (:func:`pincal.observe.detection.keep_heap`)."""
    keep_heap()
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_fit(kin, obs, opts, progress_factory, seconds, start=start)


def _fine_with_terms(kin, obs: Observations, data: ChainData, opts: FitOptions, st: Start, Q,
                     model, x_rough: np.ndarray, cand, weights) -> FineResult:
    """(FineResult, (geometric model, its FineResult), SessionNoise or None): the fine stage
    with non-geometric terms (sessions weighed by the geometric fit's noise of each):
    the outliers are the geometric fit's (rows and
    corners it rejects), and the terms are fitted on the rest, robust (Huber) but with no
    rejection of their own: a model with more freedom judging its own outliers trims the
    rows it fits worst and bends to the rest (docs/method.md, "Measured reasons")."""
    geo_model, x_geo, cand_geo = fine_model(kin, obs, data, replace(opts, model="geometric"),
                                             st, Q)

    def geo_fit(x0):
        return fine_fit(geo_model, data.observations, x_geo if x0 is None else x0, opts,
                        corner_ids=data.unit_ids, candidates=cand_geo,
                        min_images=opts.min_images, weights=weights,
                        prior=intrinsics_prior(obs, geo_model, opts),
                        tolerance=tolerance_widths(kin, obs, geo_model, opts))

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
                        prior=intrinsics_prior(obs, model, opts),
                        tolerance=tolerance_widths(kin, obs, model, opts))
    finally:
        model.session_scale = None
    fine.rejected_images = dict(geo.rejected_images)
    fine.rejected_corners = list(geo.rejected_corners)
    fine.inliers = fine.inliers & geo.inliers
    return fine, (geo_model, geo), noise


def ignored_columns(kin: KinematicModel, captures) -> tuple[str, ...]:
    """A warning per capture whose joint table has columns that name no joint of the URDF
    (ignored: a temperature, a timestamp)."""
    out = []
    for c in captures:
        for nm in getattr(c, "held_joints", ()):  # named in capture.yaml: no joint is an error
            if nm not in kin.all_movable_joints:
                raise JointNameError(nm, kin.all_movable_joints, f"{c.yaml_path} held_joints")
        extra = kin.unknown_columns(c.joint_header)
        if extra:
            out.append(f"{c.csv_path}: the column{'s' if len(extra) > 1 else ''} "
                       f"{', '.join(repr(e) for e in extra)} name{'' if len(extra) > 1 else 's'}"
                       f" no joint of {Path(str(kin.source)).name}: ignored")
    return tuple(out)


def gate_reasons(fo: FitOutcome, opts: FitOptions) -> list[str]:
    """The quality gates' reasons a fit fails (report.json ``verdict.reasons``, from the
    report built in memory; nothing is written)."""
    from .outputs.report.build import build_report

    return list(build_report(fo, opts, Path(str(fo.kin.source)))["verdict"]["reasons"])


def differing(noise: SessionNoise | None) -> list[str]:
    """The joints a fit's sessions' per-joint tests reject at
    :data:`pincal.identify.variance.SELECT_P` (those at the report's level are report.json
    ``sessions[k].noise.differing_joints``), strongest first, each once."""
    if noise is None:
        return []
    found = sorted((d for per in noise.selectable for d in per), key=lambda d: -d[1])
    return list(dict.fromkeys(d[0] for d in found))


PER_SESSION_ROUNDS = 6
"""``--per-session auto``: most joints freed per session, one a round."""


def _per_session_fit(kin, obs: Observations, opts: FitOptions, progress_factory, seconds,
                     start: Start | None) -> FitOutcome:
    """``--per-session auto``: forward selection from a fit with the kinematics shared by the
    sessions (but for the joints named beside ``auto``): while the per-joint F tests of the
    sessions (:func:`pincal.identify.variance.differing_joints`, p < ``SELECT_P``) name a joint,
    the one with the largest F takes blocks of its own per session and the fit is solved again,
    at most :data:`PER_SESSION_ROUNDS` joints; all from one start. One joint a round: a
    joint's change shows in its neighbours' tests too (offset7, joint4 turned 3 mrad: joints 3
    to 7 were all named at once). The per-joint tests, not the session's own (which also asks
    its fit alone to remove a fifth of its residual), decide the stop: on the Motoman's two
    tracker sessions the session test was content after one joint, the joint tests after four
    (docs/method.md)."""
    chosen = [n for n in opts.per_session if n != "auto"]
    per_session_joints(kin, obs, opts)  # bad input refused before the first fit
    Q = obs.joint_values(kin)
    check_joint_limits(kin, Q, obs.names, obs.table_of)
    st = start or (session_starts(kin, obs, Q, opts) if obs.sessions
                   else find_start(kin, obs, obs.chain_data(Q), Q, opts))
    rounds = []
    while True:
        fo = _run_fit(kin, obs, replace(opts, per_session=tuple(chosen)), progress_factory,
                      seconds, start=st)
        noise = fo.session_noise
        disagree = noise is not None and bool(np.any(noise.disagrees))
        names = [j for j in differing(noise) if j not in {c.split(".")[0] for c in chosen}]
        rounds.append({"joints": list(chosen), "disagree": disagree, "differing": names})
        if not names or len(rounds) > PER_SESSION_ROUNDS:
            break
        chosen.append(names[0])
    fo.per_session = {"asked": list(opts.per_session),
                      "from_diagnosis": [c for c in chosen if c not in opts.per_session],
                      "joints": dict(fo.model.full_parameters.per_session), "rounds": rounds}
    return fo


def _run_fit(kin: KinematicModel, obs: Observations, opts: FitOptions,
             progress_factory=None, seconds: dict | None = None,
             judge_hand_eye: bool = True, start: Start | None = None) -> FitOutcome:
    if "auto" in opts.per_session:
        check_options(obs.kind, obs.mount, opts, obs.source)
        return _per_session_fit(kin, obs, opts, progress_factory, seconds, start)
    if opts.model == "auto":
        check_options(obs.kind, obs.mount, opts, obs.source)
        t0 = time.perf_counter()
        Q = obs.joint_values(kin)
        check_joint_limits(kin, Q, obs.names, obs.table_of)
        # the start found once on all the rows, for every fold and the final fit
        t_st = time.perf_counter()
        st = start or (session_starts(kin, obs, Q, opts) if obs.sessions
                       else find_start(kin, obs, obs.chain_data(Q), Q, opts))
        t_st = time.perf_counter() - t_st
        choice = choose_model(kin, obs, Q, opts,
                              lambda k, o, op: _run_fit(k, o, op, start=st))
        t_auto = time.perf_counter() - t0
        fo = _run_fit(kin, obs, replace(opts, model=choice["chosen"]), progress_factory,
                      seconds, start=st)
        # a richer model is taken only when its fit passes the gates (--max-std-mm, ...): one
        # that fails gives way to the next the rule keeps; when none passes (the geometric
        # one neither) the first choice stands, the gates' failure the data's, not the model's
        first, failed = fo, {}
        reasons = [] if choice["chosen"] == "geometric" else gate_reasons(fo, opts)
        while reasons:
            failed[choice["chosen"]] = reasons
            if choice["chosen"] == "geometric":
                break
            choice["chosen"] = pick(choice, AUTO_MODELS, tuple(failed))
            fo = _run_fit(kin, obs, replace(opts, model=choice["chosen"]), progress_factory,
                          seconds, start=st)
            reasons = gate_reasons(fo, opts)
        if failed:
            choice["failed_gates"] = failed
            if choice["chosen"] in failed:  # none passed
                fo = first
                choice["chosen"] = next(iter(failed))
        fo.model_choice = choice
        fo.seconds["rough"] += t_st  # the start, found once before the folds
        fo.seconds["auto"] = t_auto - t_st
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
    check_joint_limits(kin, Q, obs.names, obs.table_of)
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
          session_starts(kin, obs, Q, opts) if obs.sessions
          else find_start(kin, obs, data, Q, opts))
    secs["rough"] = time.perf_counter() - t0
    if bar:
        bar.update()
    t1 = time.perf_counter()
    model, x_rough, cand = fine_model(kin, obs, data, opts, st, Q)
    weights = None
    if opts.detection_weights:
        rms = np.array([obs.images[i].rms_px for i in data.rows])
        s0 = float(np.median(rms))
        weights = ((s0 / np.maximum(rms, s0)) ** 2)[data.observations.image_index]
    row_noise = None
    stds = getattr(obs.table, "stds", None) if obs.kind != "images" else None
    if stds is not None and opts.row_std:  # each row's own std, beside each pose's own error
        first = fine_fit(model, data.observations, x_rough, opts, corner_ids=data.unit_ids,
                         candidates=cand, min_images=opts.min_images,
                         prior=intrinsics_prior(obs, model, opts),
                         tolerance=tolerance_widths(kin, obs, model, opts))
        poses = obs.kind == "poses"  # a row each (the used ones), else a measured point each
        row_noise = row_scales(model, first, data.observations,
                               np.asarray(stds)[data.rows] if poses else np.asarray(stds),
                               obs.position_std)
        data = replace(data, observations=replace(
            data.observations, **({"row_scale": row_noise.scale} if poses
                                  else {"unit_scale": row_noise.scale})))
    terms = getattr(model.full_parameters, "terms", None)
    geometric = None
    earlier_info = None
    if opts.prior and (terms is not None or opts.params in ("paper", "placements")):
        raise InputError("--prior updates an earlier calibration's kinematics: it takes "
                         "--model geometric and --params full or offsets", culprit="--prior")
    if terms is not None:
        fine, geometric, noise = _fine_with_terms(kin, obs, data, opts, st, Q, model, x_rough,
                                                  cand, weights)
    else:
        widths = tolerance_widths(kin, obs, model, opts)
        earlier = (None if not opts.prior else
                   earlier_prior(opts.prior, model.parameters, widths))
        if earlier is not None:  # the fit starts at the earlier calibration
            x_rough = np.array(x_rough, float)
            x_rough[earlier.cols] = earlier.centre()

        def one_fit(x0, earlier=earlier):
            return fine_fit(model, data.observations, x_rough if x0 is None else x0, opts,
                            corner_ids=data.unit_ids, candidates=cand,
                            min_images=opts.min_images, weights=weights,
                            prior=intrinsics_prior(obs, model, opts),
                            tolerance=widths, earlier=earlier)

        fine, noise = (fit_by_session(one_fit, model, data.observations)
                       if opts.session_noise else (one_fit(None), None))
        if earlier is not None:
            fine, earlier_info = release_moved(fine, earlier, one_fit, model,
                                               data.observations, earlier_sigma(opts.prior),
                                               widths, opts.prior)
    if (obs.kind == "images" and not model.full_parameters.has_intrinsics
            and obs.camera.covariance is not None and len(obs.camera_names) == 1):
        A = intrinsics_sensitivity(model, fine, data.observations,
                                   opts.intrinsics_units_per_image)
        C_k = np.asarray(obs.camera.covariance, float)
        fine.covariance = fine.covariance + A @ C_k @ A.T
        fine.held_intrinsics = (A, C_k)
    if bar:
        bar.update()
    # the classic model: nominal kinematics, best placements, on the same rows (those with a
    # wrong joint reading left out)
    classic_model, cc = classic_model_of(kin, obs, data, st, Q)
    classic = fit_placements(classic_model, data.observations, classic_model.parameters.zeros(),
                             cc, opts, exclude_images=list(fine.rejected_images),
                             per_image=opts.classic_units_per_image)
    secs["fine"] = time.perf_counter() - t1
    if bar:
        bar.update()
        bar.close()
    fo = FitOutcome(kin, obs, data, st.rough, st.used, model, x_rough, fine, classic_model,
                    classic, secs, st.tracks, st.hand_eye, st.sessions,
                    geometric=geometric, session_noise=noise, earlier=earlier_info)
    if model.full_parameters.per_session:
        fo.per_session = {"asked": list(opts.per_session), "from_diagnosis": [],
                          "joints": dict(model.full_parameters.per_session)}
    fo.row_noise = row_noise
    fine.pose_noise = pose_noise_of(obs, model, data, fine)
    if obs.kind == "images" and fine.pose_noise is not None:
        # each image's own error counted: its corners are not independent of one another (with
        # the kinematics held the residual is the robot's own pose error, one per image)
        fine.covariance = sandwich(model, data.observations, fine, fine.pose_noise, fine.prior,
                                   fine.prior_scale)
    elif opts.params == "placements" and judge_hand_eye:
        fine.covariance = pose_error_covariance(model, data.observations, fine)
    if opts.params == "placements" and judge_hand_eye:
        fo.hand_eye_budget = hand_eye_budget(fo, opts)
    secs["total"] = before + time.perf_counter() - t0
    return fo


def pose_noise_of(obs: Observations, model, data: ChainData, fine: FineResult):
    """Each pose's own error of a fit (:func:`pincal.identify.pose_noise.estimate`), at the
    board's centre (a tree's: each target's) or the target point."""
    centre = None
    if obs.kind == "images":
        centre = (np.array([b.centre() for b in obs.boards]) if obs.tree is not None
                  else obs.board.centre())
    return estimate_pose_noise(model, data.observations, fine, obs.kind, centre,
                               None if obs.tree is not None else Mount(obs.mount),
                               obs.detection_var(data.rows) if obs.kind == "images" else None)



def hand_eye_budget(fo: FitOutcome, opts: FitOptions) -> dict:
    """What the residual of a fit with its kinematics held is made of
    (:mod:`pincal.identify.handeye_check`): detection, the lens (the same fit with the
    intrinsics refined, when they were held), the robot's own error."""
    from .identify.handeye_check import image_budget, measured_budget
    from .identify.robot_error import tolerance_error
    from .inputs.toolposes import POSE_JOINTS

    o, tree = fo.data.observations, fo.observations.tree
    own = None  # tool poses (--hand-eye): no kinematics whose tolerances could say
    if tuple(fo.observations.joint_header) != tuple(POSE_JOINTS):
        own = tolerance_error(fo.kin, o.joint_values, fo.observations.tolerances, opts,
                              None if tree is None or o.target is None
                              else [tree.targets[int(k)].frame for k in o.target])
    if fo.observations.kind != "images":
        return {**measured_budget(fo), "tolerance": own}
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
    return {**image_budget(fo, intr, board_pose, refined), "tolerance": own}


# ------------------------------------------------------------------------------ fit


def chain_of(urdf, tool_frame: str, tree=None) -> KinematicModel:
    """The chain a fit runs on: to the tool frame, or a tree's to every target's frame and the
    sensor's."""
    if tree is None:
        return KinematicModel.from_urdf(urdf, tool_frame)
    frames = tree.frames
    return KinematicModel.from_urdf(urdf, frames[0], frames=frames[1:])


def prepared(kin: KinematicModel, captures: list, opts: FitOptions) -> list:
    """The capture folders ready for their chain: a tree's empty cells off their rows' paths
    filled (:func:`pincal.inputs.offpath.filled`), a gravity model refused on joints not
    recorded, and the joint names checked, before any image is decoded."""
    out = [filled(c, kin) for c in captures]
    need_posture(out, opts.model)
    for c in out:
        c.joint_values(kin)
    return out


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
        capture, = prepared(kin, [capture], opts)
        rec = observe(capture, progress_factory, opts.intrinsics_robot_images,
                      max_views=opts.intrinsics_max_views, chain_joints=kin.joint_names,
                      search=search)
        rec = replace(rec, warnings=rec.warnings + ignored_columns(kin, [capture]))
    detect = time.perf_counter() - t0
    fo = reidentify(kin, rec, opts, progress_factory, {"detect": detect},
                    run_fit(kin, rec, opts, progress_factory, {"detect": detect}))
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
    folders = prepared(kin, folders, opts)
    rec = observe_sessions(folders, progress_factory,
                           robot_images_join=opts.intrinsics_robot_images,
                           max_views=opts.intrinsics_max_views, chain_joints=kin.joint_names)
    rec = replace(rec, warnings=rec.warnings + ignored_columns(kin, folders))
    secs = {"detect": time.perf_counter() - t0}
    return reidentify(kin, rec, opts, progress_factory, secs,
                      run_fit(kin, rec, opts, progress_factory, secs))


def reidentify(kin, rec: Observations, opts: FitOptions, progress_factory, seconds,
               fo: FitOutcome) -> FitOutcome:
    """A fit of measured poses again, with the rows whose target was measured re-identified (a
    marker body's axes permuted: :mod:`pincal.identify.reidentified`) taken back to the
    body's first identification, each cluster's motion found again on every refit; ``fo``
    when there is none. The time of every fit counts."""
    if rec.kind != "poses" or not opts.reidentify:
        return fo
    found = clusters(fo.model, fo.fine.x, fo.data.observations, fo.data.rows)
    if not found:
        return fo
    spent = fo.seconds["total"] - seconds.get("detect", 0.0)
    rough = fo.seconds.get("rough", 0.0)
    measured = np.asarray(rec.table.poses, float)
    for k in range(REID_ROUNDS):
        if k:
            found = refreshed(found, fo.model, fo.fine.x, fo.data.observations, fo.data.rows,
                              measured)
        fixed = replace(rec, table=corrected(rec.table, found))
        # --model auto chooses once more at the last fit, the others fit its first choice
        chosen = (opts if opts.model != "auto" or k == REID_ROUNDS - 1 else
                  replace(opts, model=(fo.model_choice or {}).get("chosen", "geometric")))
        fo = run_fit(kin, fixed, chosen, progress_factory, seconds,
                     start=None if rec.sessions else warm_start(fo))
        spent += fo.seconds["total"] - seconds.get("detect", 0.0)
    fo.reidentified = reid_entries(found, rec.names, None if rec.tree is None else
                                   [t.name for t in rec.tree.targets])
    fo.seconds["total"] = seconds.get("detect", 0.0) + spent
    fo.seconds["rough"] = max(fo.seconds.get("rough", 0.0), rough)
    return fo
