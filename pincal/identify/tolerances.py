"""The robot's tolerances: a Gaussian prior on every kinematic parameter of a fit.

Each joint-origin component x_i (the twist of ``parent_M_j = nominal . exp(x_j)``, see
:mod:`pincal.model.parameters`) has the prior x_i ~ N(x0_i, t_i^2): its value at the fine stage's
start within t_i at one sigma (the URDF's value, the drawing the tolerance is of, unless the
rough stage's sweeps or capture.yaml's initial guess moved it; centred at nominal instead, a
rough start's corrections along directions only the prior decides had to be carried back
through an ill-conditioned valley: a rendered SCARA's fit had stopped at 35x its noise). The
fit is then the maximum a posteriori estimate,

    min_x  |r(x) / s|^2 + sum_i ((x_i - x0_i) / t_i)^2,

and its covariance the posterior (J^T J / s^2 + T^-1)^-1 (:mod:`pincal.identify.fine`): what the
data cannot see keeps its tolerance instead of being held at its start as exactly known, and it
counts in every predicted figure.

Widths (1 sigma), by kind:

* ``translation_mm`` (default 2.0): a joint origin's translation. The source is what our own
  fit of a real industrial arm against a laser tracker found: on the Motoman MA1400 of
  the laser-tracker set motoman-leica-right-A (one 5-fold training set, 234 poses) the nine
  translations the data see were corrected by a median 0.44 mm and an RMS of 2.2 mm (the
  largest 4.9 mm).
* ``rotation_mrad`` (default 3.0): a joint origin's rotation across its axis: the same fit's
  nine rotations, median 0.75 mrad, RMS 4.6 mrad (two of them above 8 mrad).
* ``offset_mrad`` (default 10.0): a revolute joint's zero, the rotation about its own axis
  (the same fit's largest rotations, 8.6 and 10.8 mrad, are of this size; a zero is what a
  robot loses to a motor change or a remastering); for a prismatic joint its zero is a
  translation along the axis, ``translation_mm``.
* the non-geometric terms (``--model``): each coefficient within what moves its joint by
  ``offset_mrad`` at the largest value its regressor takes over the captures.
* a joint's change in an earlier session (``--per-session``): the joint's own widths, centred
  at no change;
* the sensor and target placements, the tool points: no prior (unconstrained); the intrinsics
  keep calibrateCamera's covariance as their prior when they are refined
  (:func:`pincal.identify.models.intrinsics_prior`).

capture.yaml ``tolerances:`` overrides these by kind, by joint (``joints: {NAME:
{translation_mm, rotation_mrad, offset_mrad}}``) or by parameter (``parameters: {NAME: std}``
in the parameter's report unit: mm, mrad, or the term's own); ``--tolerance-mm`` and
``--tolerance-mrad`` on the command line set the kinds' translation and rotation (and the
zero, unless it is given) over capture.yaml's. ``--no-tolerance-prior`` turns the prior off
(the older rule: what the data see too weakly is held at its start).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..inputs.tolerances import DEFAULTS, KINDS, Tolerances  # noqa: F401 - the names of this door


def prior_widths(pm, kin, tol: Tolerances) -> np.ndarray:
    """Per parameter of the map, its prior's 1-sigma width in the vector's units (m, rad, the
    terms' own); inf where there is none (placements, tool points, intrinsics)."""
    from .selection import offset_index

    out = np.full(pm.size, np.inf)
    zero = {}
    for k, c in enumerate(kin.chain):
        try:
            zero[offset_index(pm, kin, k)[0]] = c
        except InputError:  # an axis along no frame axis: its zero is a mix, no special width
            pass
    for i in range(pm.size):
        block, label = pm.describe(i)
        if block.kind in ("joint", "session_joint"):
            # a session's own change of a joint (--per-session): the joint's own width, the
            # change a repair or a re-mastering between the sessions may make
            joint = block.name if block.kind == "joint" else pm.session_joint_of(block.name)[0]
            at = i if block.kind == "joint" else pm.index(f"{joint}.{label}")
            w = dict(translation_mm=tol.translation_mm, rotation_mrad=tol.rotation_mrad,
                     offset_mrad=tol.offset_mrad)
            w.update(tol.joints.get(joint, {}))
            if at in zero and zero[at].kind != "prismatic":
                out[i] = w["offset_mrad"] * 1e-3
            elif label.startswith("t"):
                out[i] = w["translation_mm"] * 1e-3
            else:
                out[i] = w["rotation_mrad"] * 1e-3
        elif (getattr(pm, "terms", None) is not None
              and pm.term_slice.start <= i < pm.term_slice.stop):
            scale = pm.terms.scales[i - pm.term_slice.start] if pm.terms.scales else 1.0
            out[i] = tol.offset_mrad * 1e-3 / max(float(scale), 1e-12)
        name = pm.names[i]
        if name in tol.parameters:
            unit = 1e-3 if block.kind in ("joint", "session_joint") else 1.0  # mm, mrad: m, rad
            out[i] = tol.parameters[name] * unit
    from ..model.terms import BLOCKS

    # a term's name is checked where the terms are (the geometric fit of the same rows, which
    # a fit with terms runs first, has none)
    terms_here = getattr(pm, "terms", None) is not None
    unknown = [nm for nm in tol.parameters if nm not in pm.names
               and (terms_here or nm.split(".")[0] not in BLOCKS)]
    if unknown:
        import difflib

        near = difflib.get_close_matches(unknown[0], list(pm.names), n=3, cutoff=0.5)
        raise InputError(f"tolerances.parameters.{unknown[0]}: no such parameter"
                         + (f"; nearest: {', '.join(near)}" if near else ""),
                         culprit=unknown[0])
    bad = [nm for nm in tol.joints if nm not in kin.joint_names]
    if bad:
        from ..errors import JointNameError

        raise JointNameError(bad[0], list(kin.joint_names), "tolerances.joints")
    return out
