"""The chain models a fit solves: the fine stage's (the chain, the sensor and target
placements, the intrinsics where they are refined, the non-geometric terms), the classic model
(the nominal kinematics with its best placements: the "before"), the intrinsics' prior and the
share of their uncertainty a fit that holds them carries.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError, JointNameError
from ..model.chain import KinematicModel
from ..model.paper_params import PaperParameterMap
from ..model.parameters import ParameterMap
from ..model.placement import Mount
from ..model.predict import chain_model
from ..model.terms import term_set
from ..observe.record import ChainData, Observations
from ..options import FitOptions
from .fine import spread_units
from .prior import Prior
from .rough import (
    tool_points_from,
)
from .selection import candidates as select_candidates
from .stages import Start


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


def per_session_joints(kin, obs: Observations, opts: FitOptions) -> dict | None:
    """``--per-session`` as {joint name: its components (TWIST_LABELS)} for
    :class:`pincal.model.parameters.ParameterMap`, or None: JOINT (or JOINT.*) takes all six,
    JOINT.rz that one. Bad input: one session, a tree, terms, the kinematics held or replaced,
    an unknown joint or component (``auto`` is resolved by the pipeline before it comes
    here)."""
    from ..model.parameters import TWIST_LABELS

    if not opts.per_session:
        return None
    names = [n for n in opts.per_session if n != "auto"]
    why = ("it needs several capture folders (sessions)" if not obs.sessions else
           "a tree's sessions share their kinematics" if obs.tree is not None else
           f"it is for the geometric model, not --model {opts.model}"
           if opts.model != "geometric" else
           f"--params {opts.params} " + ("holds the kinematics" if opts.params == "placements"
                                         else "is the paper's set of one session")
           if opts.params in ("placements", "paper") else None)
    if why:
        raise InputError(f"--per-session {' '.join(opts.per_session)}: {why}",
                         culprit="--per-session")
    if not names:
        return None
    out: dict = {}
    for name in names:
        joint, _, comp = name.partition(".")
        comp = "" if comp == "*" else comp  # JOINT.*: all six, as JOINT
        if joint not in kin.joint_names:
            raise JointNameError(joint, kin.joint_names, "--per-session")
        if comp and comp not in TWIST_LABELS:
            raise InputError(f"--per-session {name}: no component '{comp}' (give one of "
                             f"{', '.join(TWIST_LABELS)}, or the joint alone for all six)",
                             culprit=name)
        have = out.setdefault(joint, set())
        have.update([comp] if comp else TWIST_LABELS)
    return {j: tuple(c for c in TWIST_LABELS if c in have) for j, have in out.items()}


def fine_model(kin, obs: Observations, data: ChainData, opts: FitOptions, st: Start, Q):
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
                      terms=terms, tree=obs.tree,
                      per_session=per_session_joints(kin, obs, opts))
    table = None
    cand = None
    if obs.kind == "points":
        if st.tool_points is not None:
            table = np.asarray(st.tool_points, float)
        else:
            o = data.observations
            table = tool_points_from(kin.with_corrections(corr), per_row(S_ref, obs), Q,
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


def classic_model_of(kin, obs: Observations, data: ChainData, st: Start, Q):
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
        table = tool_points_from(kin, per_row(S_ref, obs), Q, o.image_index, o.marker,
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


def per_row(blocks: np.ndarray, obs: Observations) -> np.ndarray:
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


def tolerance_widths(kin: KinematicModel, obs: Observations, model,
                     opts: FitOptions) -> np.ndarray | None:
    """The kinematic prior's widths of the fit's parameter map
    (:func:`pincal.identify.tolerances.prior_widths`), from capture.yaml's ``tolerances`` and
    ``--tolerance-mm``/``--tolerance-mrad``; None with ``--no-tolerance-prior``, for the
    paper's D-H set, or for a model that holds its chain."""
    from .tolerances import Tolerances, prior_widths

    pm = model.parameters
    if (not opts.tolerance_prior or opts.params == "paper" or model.chain_held
            or not isinstance(pm, ParameterMap)):
        return None
    tol = Tolerances.parse(obs.tolerances, "capture.yaml").with_command_line(
        opts.tolerance_mm, opts.tolerance_mrad)
    return prior_widths(pm, kin, tol)


def intrinsics_sensitivity(model, fine, observations, units_per_image: int = 0) -> np.ndarray:
    """A (F, 9) with dx_F = -A dk: how the fit's free parameters follow a change dk of the
    intrinsics it holds (fx, fy, cx, cy, k1, k2, p1, p2, k3). Held at calibrateCamera's
    estimate of covariance C_k, the fit's covariance grows by A C_k A^T (the focal lengths
    correlate at 0.99, so the diagonal alone would overstate it), and what an image shows of
    it by (J_u,k - J_u A) C_k (...)^T (:func:`pincal.identify.accuracy.task_accuracy`). The
    fit minimises |r(x, k)|^2 + s^2 |W (x - c)|^2 (the tolerance prior's rows at its scale s,
    none without one), so A = (J_F^T J_F + s^2 Lambda)^-1 J_F^T J_k with J_F, J_k the corner
    Jacobian over the free parameters and over the intrinsics at the solution: without the
    prior's part a regression on J_F^T J_F alone has no answer along what only the prior
    bounds. A is the same from every well-spread share of the corners: it is computed on
    ``units_per_image`` of each image's inliers (0: all), the prior's part scaled to that
    share."""
    keep = fine.inliers.copy()
    inliers = int(observations.subset(keep).n_units)
    if units_per_image > 0:
        keep[keep] = spread_units(observations.subset(keep), units_per_image)
    clean = observations.subset(keep)
    H, C = model.intrinsics_information(fine.x, clean, fine.free)
    if fine.prior is not None:
        Lam = fine.prior.precision(model.parameters.size)[np.ix_(fine.free, fine.free)]
        H = H + (clean.n_units / max(inliers, 1)) * fine.prior_scale ** 2 * Lam
    # on unit columns (the normal matrix of a few tens of columns)
    cn = np.sqrt(np.maximum(np.diag(H), 0.0))
    cn[cn == 0] = 1.0
    return np.linalg.lstsq(H / np.outer(cn, cn), C / cn[:, None], rcond=None)[0] / cn[:, None]
