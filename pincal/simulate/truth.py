"""A simulated tree's truth in a fit's own terms: how far each fitted parameter is from the
truth, in its std.

A fit holds the parameters the images cannot see at their start, so its free parameters absorb
the truth's part along them: a joint's fitted offset is the truth's offset plus whatever of the
held parameters merges into it. The truth the fit should reach is therefore not the drawn truth
itself but its equivalent with the same parameters held: x* = argmin over the free parameters
F of |f(x) - f(x_true)|^2 with the held ones at the fit's values, f the model's predicted
corners at the captured rows and x_true the vector that reproduces the renders (the drawn joint
placement errors, the sensor and board placements as twists on the model's references
log(ref^-1 T), the intrinsics less the reference). When the held directions are exact null
spaces, f(x*) = f(x_true) (``residual_px`` ~ 0) and z = (x_fit - x*) / std is N(0, 1) per
parameter for a fit whose covariance is right.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..model.chain import log6
from ..model.geometry import invert
from ..model.terms import LATERAL
from ..options import FitOptions


def truth_vector(model, truth: dict, target: str | None = None) -> np.ndarray:
    """The model's full vector (a tree's :class:`pincal.model.predict.CornerModel`, or its
    ``PointModel`` of a tracker: the markers' truth ``tool_points``) at which it reproduces
    ``truth`` (``OUT/truth/truth.json`` of
    :func:`pincal.simulate.tree.simulate_tree`); ``target``: a one-chain model of that target
    alone (the tree's fixed camera as camera_T_base, its board as tool_T_board)."""
    pm = model.full_parameters
    x = pm.zeros()
    corr = np.array([truth["joint_corrections"][nm] for nm in pm.joint_names], float)
    x = pm.with_joint_corrections(x, corr)
    tree = pm.tree
    carried = tree.carried if tree is not None else False
    S = (invert(np.array(truth["sensor_T_camera"], float)) if carried
         else np.array(truth["camera_T_base"], float))
    by = {t["name"]: np.array(t["frame_T_board"], float) for t in truth["targets"]}
    S_ref = np.asarray(model.sensor_ref, float).reshape(-1, 4, 4)[0]
    G_ref = np.asarray(model.target_ref, float).reshape(-1, 4, 4)
    x[pm.slice(pm.sensor)] = log6(invert(S_ref) @ S)
    names = [t.name for t in tree.targets] if tree is not None else [target]
    if pm.has_tool_points:  # a tracker's: the markers stand in for the targets (blocks at 1)
        ref = np.asarray(model.tool_points_ref, float)
        true = np.array([truth["tool_points"][m] for m in pm.marker_names], float)
        x[pm.slice("tool_points")] = (true - ref).ravel()
        names = []
    for k, nm in enumerate(names):
        x[pm.slice(pm.targets[k])] = log6(invert(G_ref[k]) @ by[nm])
    terms = getattr(pm, "terms", None)
    model_truth = truth.get("model") or {}
    if terms is not None and len(terms):  # the truth's compliance on the inertial terms
        values = np.zeros(len(terms))
        joints = set(model_truth.get("joints", ()))
        for k, t in enumerate(terms.terms):
            if t.weight is not None or t.joint_name not in joints:
                continue
            if t.kind == "compliance":
                values[k] = model_truth.get("compliance", 0.0)
            elif t.kind in LATERAL:
                values[k] = model_truth.get("lateral", 0.0)
        x[pm.term_slice] = values
    if pm.has_intrinsics:
        K, d = np.array(truth["K"], float), np.array(truth["dist"], float)
        iv = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], d[:5]]
        x[pm.slice("intrinsics")] = iv - np.asarray(model._intr_ref, float)
    return x


def parameter_errors(model, x_fit: np.ndarray, free: np.ndarray, cov: np.ndarray, obs,
                     truth: dict, target: str | None = None, prior=None,
                     prior_scale: float | None = None) -> dict:
    """{names, estimate, truth, std, z, residual_px}: per free parameter the fit's value, the
    equivalent truth x* (module docstring), its std and z; ``residual_px`` the RMS of
    f(x*) - f(x_true) (how exactly the held parameters merge: px, or m for points and
    poses).
    ``target``: the model is one chain, to that target of the tree's truth (an arm fitted
    apart, eye-to-hand). ``prior``: the fit's (``FineResult.prior``): a fit with the tolerance
    prior estimates what the images cannot see too, and x* is then the exact data's fit with
    that prior at the fit's own weight (``prior_scale``, ``FineResult.prior_scale``): the
    noise-free data fitted as the fit fitted its data, the directions they cannot see (or see
    weakly) resolved as the fit's prior resolves them, so that x_fit - x* is what the noise
    did. (At a vanishing weight, 1e-6, the solve of a G1's 190 parameters stopped 0.005 px
    short of the exact data.)"""
    x_true = truth_vector(model, truth, target)
    field = _data_field(obs)
    target = _predicted(model, x_true, obs)
    exact = replace(obs, **{field: target})
    from ..identify.fine import solve

    x0 = np.asarray(x_fit, float)
    fit = solve(model, exact, x0, np.asarray(free, int), FitOptions(), prior=prior,
                prior_scale=NULL_WEIGHT if prior_scale is None else prior_scale)
    res = (_predicted(model, fit.x, exact) - target).reshape(len(target), -1)
    if field == "poses":  # the position's part [m]
        res = res.reshape(-1, 4, 4)[:, :3, 3]
    free = np.asarray(free, int)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    names = [model.parameters.names[i] for i in free]
    est, star = x0[free], fit.x[free]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (est - star) / std
    return {"names": names, "estimate": est, "truth": star, "std": std, "z": z,
            "residual_px": float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))}


NULL_WEIGHT = 1e-6
"""The prior's weight [residual units] in the equivalent truth's solve: far below any data
residual, enough to resolve a direction the data cannot see."""


def _data_field(obs) -> str:
    """The observations' measured field: 'pixels', 'points' or 'poses'."""
    return "points" if hasattr(obs, "marker") else "poses" if hasattr(obs, "poses") else "pixels"


def _predicted(model, x: np.ndarray, obs) -> np.ndarray:
    """What the model predicts at ``x``: pixels (M, 2), a tracker's points (M, 3) [m] or the
    sensor_T_target poses (N, 4, 4) [m]."""
    field = _data_field(obs)
    if field == "pixels":
        return model.predict(x, obs)
    if field == "poses":
        return model.sensor_T_target(x, obs.joint_values, obs.session, obs.target)
    r = np.asarray(model.residuals(x, obs), float).reshape(-1, 3)
    return obs.points + r * obs.position_std


def offset_name(kin, k: int) -> str:
    """The parameter name of chain joint k's zero offset: its rotation (revolute) or slide
    (prismatic) about or along its own axis (the axis is one of the joint frame's)."""
    cj = kin.chain[k]
    axis = int(np.argmax(np.abs(cj.axis)))
    return f"{cj.name}.{'r' if cj.kind != 'prismatic' else 't'}{'xyz'[axis]}"

