"""What a URDF cannot hold, handed to the robot: compensation.yaml and the commands that reach a
target.

A fit with ``--model`` has non-geometric terms (:mod:`pincal.model.terms`): the real joint
stands at ``q + d(q)`` when commanded (and read) at ``q``, with ``d(q) = sum_k theta_k
phi_k(q)``, and its geometry is the fit's joint corrections. calibrated.urdf holds the best
geometry without the terms (the geometric fit of the same rows), for a planner that uses it as
it is. A controller that knows only its nominal model (or a planner on calibrated.urdf that
wants the terms too) computes target joint values ``q_t`` from its model; the commands ``q_c``
that put the real tool where that model puts it at ``q_t`` solve

    FK_full(q_c + d(q_c)) = FK_given(q_t)

(:func:`compensate`; ``pincal correct``), the model given being the nominal URDF or
calibrated.urdf.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .exports import dump_yaml

MAX_ITER = 100
TOL = 1e-12


def compensation_entry(rep: dict) -> dict:
    """compensation.yaml's content from report.json's ``model``."""
    m = rep["model"]
    return {"model": m["kind"], "robot": rep["robot"], "tool_frame": rep["tool_frame"],
            "formula": "q_actual = q_command + sum over the terms of value * phi(q_command); "
                       "compliance: phi = the torque gravity exerts about the joint's axis "
                       "[N m] (from the URDF's inertias, or of a 1 N weight at the origin of "
                       "'weight'), with the URDF's nominal kinematics, gravity along 'gravity' "
                       "in the root frame; harmonic sin1, cos1, sin2, cos2: phi = sin q, cos q, "
                       "sin 2q, cos 2q of the joint's own value, clipped to the term's 'range' "
                       "[rad] (the readings the captures covered: beyond it a harmonic holds "
                       "its value at the nearer end). To reach a target q_t (planned "
                       "with calibrated.urdf) command q_c with q_c + d(q_c) = q_t: pincal "
                       "correct, or pincal.compensate"
                       + ("; lat1, lat2 (lateral compliance) change no joint value: the "
                          "joint's frame after its motion turns by value * phi about b1 or b2 "
                          "across its axis (b1 = a x e normalised, e the frame axis least along "
                          "the axis a, b2 = a x b1), phi the gravity moment about that "
                          "direction [N m] (pincal.model.terms); joint commands cannot undo "
                          "it, the tool's pose error it leaves is the fit's to predict"
                          if any(t["kind"] in ("lat1", "lat2") for t in m["terms"]) else ""),
            "gravity": m.get("gravity", [0.0, 0.0, -1.0]),
            "payload_kg": m.get("payload_kg", 0.0), "payload_frame": m.get("payload_frame"),
            "terms": [{**{k: t[k] for k in ("name", "joint", "kind", "weight", "value", "std",
                                            "unit")},
                       **({"range": t["range"]} if t.get("range") is not None else {})}
                      for t in m["terms"]]}


def write_compensation(rep: dict, path: Path) -> Path:
    """OUT/compensation.yaml (a fit with non-geometric terms)."""
    return dump_yaml(compensation_entry(rep), path, "non-geometric terms from pincal: what "
                 "calibrated.urdf cannot hold (docs/method.md, 'Beyond geometry')")


def compensate(report, joint_values, urdf=None) -> tuple[np.ndarray, float]:
    """(commands (N, n) or (n,), residual): the joint commands that put the real arm's tool
    where the URDF ``urdf`` (default the report's ``robot``, the nominal URDF; or its
    calibrated.urdf) puts it at the target ``joint_values`` (the chain's joints, in the
    report's chain order). The real arm is the calibration's full model: its joint corrections
    and its non-geometric terms, at the actual joint values q + d(q) (module docstring).

    Solved by damped Gauss-Newton steps on the tool pose (Levenberg-Marquardt: dq =
    (J^T J + l I)^-1 J^T xi, l shrinking after a step that helps and growing after one that
    does not), J the full model's tool Jacobian at q + d(q), xi the world twist from the tool's
    pose to the target's (for a redundant arm each step of least norm), from
    q_0 = q_t - d(q_t), until |xi| < 1e-12 or :data:`MAX_ITER` steps. ``residual``: the
    largest |xi| left over the rows (metres and radians together). Near a singular pose the
    commands move far along the weak direction: that is what the exact pose takes.
    ``report``: report.json's dict, its path, or a
    :class:`pincal.model.calibration.Calibration`."""
    from ..model.calibration import Calibration
    from ..model.chain import KinematicModel, log6
    from ..model.geometry import invert

    cal = Calibration.of(report, "the report")
    rep, where = cal.report, cal.where
    if any(t["kind"] in ("lat1", "lat2") for t in (rep.get("model") or {}).get("terms", ())):
        raise InputError(f"{where}: a fit with lateral compliance (--model lateral): the "
                         "joints bend across their axes, which joint commands cannot undo; "
                         "correct compensates a fit with --model compliance, harmonic or full",
                         culprit="--calibration")
    q = np.asarray(joint_values, float)
    one = q.ndim == 1
    Q = np.atleast_2d(q)
    chain = cal.chain(urdf or rep["robot"])
    ref = chain.kin
    if Q.shape[1] != ref.n:
        raise InputError(f"{where}: {Q.shape[1]} joint values given, the chain has {ref.n} "
                         f"({', '.join(ref.joint_names)})", culprit="joint_values")
    full = chain.calibrated
    terms = cal.terms(ref)
    theta = cal.term_values()
    # the torques on the nominal chain, as the fit computed them (the URDF given when the
    # report's robot is not where it was)
    nominal = (KinematicModel.from_urdf(rep["robot"], rep["tool_frame"])
               if terms is not None and Path(rep["robot"]).is_file() else ref)

    def actual(c):
        return c if terms is None else c + terms.deltas(nominal, c, theta)

    target = ref.forward(Q)
    cmd = Q if terms is None else Q - terms.deltas(nominal, Q, theta)
    cmd = cmd.copy()

    def errors(c):
        T, J = full.tool_jacobian(actual(c))
        xi = np.array([log6(t @ invert(x)) for t, x in zip(target, T, strict=True)])
        return xi, J

    xi, J = errors(cmd)
    err = np.linalg.norm(xi, axis=1)
    damping = np.full(len(cmd), 1e-9)
    for _ in range(MAX_ITER):
        if not len(err) or err.max() < TOL:
            break
        trial = cmd.copy()
        for k in np.flatnonzero(err >= TOL):
            j, x, c = J[k], xi[k], cmd[k]
            n = len(c)
            # damped least squares (Levenberg-Marquardt on the pose): for a redundant arm the
            # step of least norm, no self-motion
            trial[k] = c + np.linalg.solve(j.T @ j + damping[k] * np.eye(n), j.T @ x)
        xi_t, J_t = errors(trial)
        err_t = np.linalg.norm(xi_t, axis=1)
        better = err_t < err
        cmd[better], xi[better], J[better], err[better] = (trial[better], xi_t[better],
                                                            J_t[better], err_t[better])
        damping = np.where(better, damping * 0.1, damping * 10.0).clip(1e-12, 1e3)
    residual = float(err.max()) if len(err) else 0.0
    return (cmd[0] if one else cmd), residual
