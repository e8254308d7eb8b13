"""report.json ``covariance``: the tangent the placements' covariance is given in, and the
response of the free parameters to intrinsics the fit held."""

from __future__ import annotations

import numpy as np

from ...model.camera import INTRINSIC_NAMES
from ...model.chain import jexp6


def at_calibration(pm, fine) -> np.ndarray:
    """The covariance of the free parameters with each sensor and target block in the tangent
    at its calibrated value (what report.json's placements are): the fit's blocks are twists x
    on a reference, ref . exp(x), and exp(x + d) = exp(x) exp(J_r(x) d)
    (:func:`pincal.model.chain.jexp6`), so the covariance there is A C A^T with A = J_r(x) on
    each block (its free components). ``predict`` takes it back to the fit's own tangent
    (:meth:`pincal.model.calibration.Calibration.fit_model`, with the estimates x of
    report.json's parameters): where a block has a component held, the calibrated tangent's
    held component moves with the free ones, which no model holding it at zero follows."""
    A = calibrated_tangent(pm, fine)
    return A @ fine.covariance @ A.T


def calibrated_tangent(pm, fine) -> np.ndarray:
    """T (F, F): a change of the free parameters in the fit's own tangent, carried into the
    calibrated one (:func:`at_calibration`): J_r(x) on each sensor and target block's free
    components, 1 elsewhere."""
    free = np.asarray(fine.free, int)
    A = np.eye(len(free))
    pos = {int(i): k for k, i in enumerate(free)}
    for nm in (*getattr(pm, "sensors", (pm.sensor,)), *getattr(pm, "targets", (pm.target,))):
        b = pm.block(nm)
        idx = [i for i in range(b.start, b.start + 6) if i in pos]
        if not idx or b.size != 6:  # the paper's board block has two components
            continue
        Jr = jexp6(np.asarray(fine.x, float)[b.start:b.start + 6])
        k = [pos[i] for i in idx]
        A[np.ix_(k, k)] = Jr[np.ix_([i - b.start for i in idx], [i - b.start for i in idx])]
    return A


def held_intrinsics_entry(pm, fine) -> dict | None:
    """report.json ``covariance.held_intrinsics``: the held intrinsics' covariance and the
    free parameters' response to them (in the calibrated tangent, as the covariance), for
    predict's image error; None when the fit refined them or knew no covariance."""
    if fine.held_intrinsics is None:
        return None
    A, C_k = fine.held_intrinsics
    return {"order": list(INTRINSIC_NAMES),
            "sensitivity": (calibrated_tangent(pm, fine) @ A).tolist(),
            "covariance": np.asarray(C_k, float).tolist(),
            "note": "the fit held the intrinsics k at calibrateCamera's estimate of covariance "
                    "'covariance'; its free parameters (covariance.names) follow a change dk "
                    "by -sensitivity dk, and the matrix above holds sensitivity covariance "
                    "sensitivity^T"}
