"""The start of a fit's fine stage (:class:`Start`): the rough identification from
single-joint sweeps (:mod:`pincal.identify.rough`), capture.yaml's ``initial_guess``, or the
nominal kinematics with a closed-form hand-eye solution (:mod:`pincal.identify.start`); for
several sessions, each one's start and the placements re-fitted where their kinematics differ;
for a tree, the start from every target's rows at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.chain import KinematicModel
from ..model.geometry import invert
from ..model.parameters import ParameterMap
from ..model.placement import Mount
from ..model.predict import chain_model
from ..observe.record import ChainData, Observations
from ..options import FitOptions
from .fine import (
    fit_placements,
)
from .rough import (
    RoughModel,
    corner_tracks,
    find_sweeps,
    frame_references,
    measure_axes,
    rough_model,
    rough_records,
    tool_points_from,
)
from .start import HandEyeStart, hand_eye_start, rigid_start, rotation_problem


@dataclass
class Start:
    """Where the fine stage starts: joint corrections (n, 6), the sensor and target blocks
    (4, 4) [m], the classic model's fixed side, and how they were found."""

    used: str
    """'sweeps', 'initial_guess', 'hand_eye' or 'previous' (an earlier fit's solution)
    (:attr:`pincal.pipeline.FitOutcome.start`)."""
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


def session_starts(kin: KinematicModel, obs: Observations, Q: np.ndarray,
                   opts: FitOptions) -> Start:
    """Several sessions: each one's start (:func:`find_start` on its rows). The kinematics start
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
        starts.append((find_start(kin, sub, dk, Qk, opts), sub, dk))
    chosen = next((st for st, _, _ in starts if st.used == "sweeps"), None)
    corr = chosen.corrections if chosen is not None else np.zeros((kin.n, 6))
    S, G, fixed = [], [], []
    for st, sub, dk in starts:
        S_k, G_k = st.sensor, st.target
        if not np.array_equal(st.corrections, corr):
            S_k, G_k = placements_at(kin, sub, dk, corr, st, opts)
        S.append(S_k)
        G.append(G_k)
        fixed.append(S_k if obs.tree is not None else
                     invert(G_k) if Mount(obs.mount).in_hand else S_k)
    if obs.tree is not None and obs.row_target is not None:
        # a target a session never sees (the other arm's day) starts, and stays, where a
        # session that sees it put it: no row of this session holds it
        seen = [{int(t) for t in np.asarray(sub.row_target)} for _, sub, _ in starts]
        for k in range(len(G)):
            for j in range(len(obs.tree.targets)):
                donor = next((i for i, s_i in enumerate(seen) if j in s_i), None)
                if j not in seen[k] and donor is not None:
                    G[k] = np.array(G[k], float)
                    G[k][j] = G[donor][j]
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


def placements_at(kin, sub: Observations, dk: ChainData, corr: np.ndarray, st: Start,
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


def find_start(kin: KinematicModel, obs: Observations, data: ChainData, Q: np.ndarray,
           opts: FitOptions) -> Start:
    """Rough identification from sweeps (the paper's protocol), else capture.yaml's
    initial_guess, else the start from any poses (:mod:`pincal.identify.start`); a tree's:
    its targets' hand-eye solutions (:func:`pincal.identify.start.tree_start`)."""
    if obs.tree is not None:
        return start_of_tree(kin, obs, data, opts)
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
    return hand_eye_of(kin, obs, data, opts, mount)


def start_of_tree(kin: KinematicModel, obs: Observations, data: ChainData,
                opts: FitOptions) -> Start:
    """A tree's start: the nominal kinematics and each target's hand-eye solution."""
    from .start import tree_rigid_start, tree_start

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


def hand_eye_of(kin: KinematicModel, obs: Observations, data: ChainData, opts: FitOptions,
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
