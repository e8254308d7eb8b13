"""Re-registration: a calibration's sensor and target placements fitted again to new
observations, the kinematics (and the camera's intrinsics) held, and how far they moved.

This is what ``pincal check`` and ``evaluate --reregister`` do with images taken after a
calibration: a camera knocked or a board re-bolted changes the placements and nothing of the
robot, so the placements are re-fitted before the kinematics are judged. The fit is least
squares over the twists of the two blocks from the calibration's own placements (for tracked
points the tracker's block only: the markers are held with the chain), then
:data:`IRLS_PASSES` passes of Huber's weights (a bad image or corner pulls with a bounded
force), each setting aside the rows :data:`ROW_RATIO` times worse than the median row (a marker
moved for a run of rows: fit names them, and so does evaluate's diagnosis; the totals still
count them). What the new observations
cannot tell apart is held at the calibration's values first (the identifiability analysis by
rank over the placements' twists): with every joint axis parallel, a SCARA's or a gantry's, the
camera and the board slide together along the common axis unseen, and a check had reported
them moved 370 mm where noise alone moves them 0.01 mm. From the fit:

* the residuals with the placements as they were (``held``) and re-registered (``now``), in the
  model's unit: px for corners, mm (position) for poses and points;
* the covariance of the placements' twists, sigma^2 (J^T J)^-1 with sigma Huber's scale of the
  residual components, and through a central-difference Jacobian of the camera's position and
  orientation (in the base frame eye-to-hand, in the tool frame eye-in-hand) and of the board's
  (in the tool frame eye-to-hand, the base frame eye-in-hand), the std of each move: sqrt of
  the trace of the moved quantity's 3x3 covariance, the size a move would have from the noise
  alone [mm, deg].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import invert
from .fine import huber_weights, robust_sigma, solve
from .identifiability import analyse


@dataclass
class Reregistration:
    x: np.ndarray
    """The parameter vector with the placements re-fitted (the chain and intrinsics as held)."""
    sensor: np.ndarray
    target: np.ndarray
    """The re-registered blocks (4, 4) [m]."""
    held: dict
    now: dict
    """errors_by_row totals ({metric: {mean, rms, max}}) before and after re-registration."""
    held_rows: dict
    now_rows: dict
    """Per row, as errors_by_row gives them."""
    moved: dict
    """{camera_mm, camera_deg, board_mm, board_deg}: how far each placement moved."""
    moved_std: dict
    """The same keys: the std of each move (module docstring)."""
    held_unseen: dict
    """{placement parameter: why}: held at the calibration's value, unseen by these rows."""


def _placements(model, x) -> tuple[np.ndarray, np.ndarray]:
    _, S, G, _ = model.state(x)
    return S, G


def _moves(S0, G0, S, G) -> np.ndarray:
    """(6 + 6 T,) camera position (3) [m] and rotation vector from the old orientation (3)
    [rad], then each board's position (3) and rotation vector (3): camera = invert(sensor),
    board = target (a tree has T targets, one otherwise)."""
    from scipy.spatial.transform import Rotation

    C0, C = invert(S0), invert(S)
    rc = Rotation.from_matrix(C[:3, :3] @ C0[:3, :3].T).as_rotvec()
    G, G0 = np.reshape(G, (-1, 4, 4)), np.reshape(G0, (-1, 4, 4))
    rb = Rotation.from_matrix(G[:, :3, :3] @ np.transpose(G0[:, :3, :3], (0, 2, 1))).as_rotvec()
    return np.concatenate([C[:3, 3], rc, np.column_stack([G[:, :3, 3], rb]).ravel()])


IRLS_PASSES = 3
"""Passes of Huber's weights (each from the last one's solution)."""
ROW_RATIO = 5.0
"""A row whose RMS residual is this many times the median row's is set aside (a marker moved
on the first rows of a run, a board knocked): one that is not pulls every placement (six rows
of a 54 with the hand body's origin shifted 90 mm took the others from 0.10 to 2.1 mm)."""


def _kept_rows(r: np.ndarray, obs) -> np.ndarray:
    """(n_units,) bool: the units of the rows kept, all when more than half would go (no
    majority to trust)."""
    d2 = (r.reshape(-1, obs.group) ** 2).sum(axis=1)
    idx = np.asarray(obs.image_index)
    n = int(idx.max()) + 1 if idx.size else 0
    c = np.bincount(idx, minlength=n)
    rms = np.sqrt(np.bincount(idx, weights=d2, minlength=n) / np.maximum(c, 1))
    seen = c > 0
    med = float(np.median(rms[seen])) if seen.any() else 0.0
    bad = seen & (rms > ROW_RATIO * med)
    if med <= 0 or bad.sum() * 2 > seen.sum():
        return np.ones(len(idx), bool)
    return ~bad[idx]


def reregister(model, x0: np.ndarray, obs, free: np.ndarray, opts, errors) -> Reregistration:
    """Re-fit the placements (indices ``free`` of x) of ``model`` (its chain held) on ``obs``
    from ``x0`` (the calibration); ``errors(model, x)`` gives (totals, per row) of a model's
    errors on these rows (:func:`pincal.outputs.report.build.errors_by_row` of the caller's
    rows)."""
    ident = analyse(model.residual_jacobian(x0, obs)[1], model.parameters,
                    np.asarray(free, int), opts.rank_tol, data=obs.data_name)
    free = ident.free
    held, held_rows = errors(model, x0)
    S0, G0 = _placements(model, x0)
    x = solve(model, obs, x0, free, opts).x
    keep = np.ones(obs.n_units, bool)
    for _ in range(IRLS_PASSES):  # Huber's weights, the rows far off the others set aside
        r = model.residuals(x, obs)
        w = huber_weights(r, max(robust_sigma(r[np.repeat(keep, obs.group)]), 1e-12),
                          group=obs.group)
        keep = _kept_rows(r, obs)
        x = solve(model, obs, x, free, opts, weights=w * keep).x
    now, now_rows = errors(model, x)
    S, G = _placements(model, x)
    # covariance of the free placements' twists, on the rows kept
    r = model.residuals(x, obs)
    rows_kept = np.repeat(keep, obs.group)
    J = model.residual_jacobian(x, obs)[1][rows_kept][:, free]
    r = r[rows_kept]
    sigma = robust_sigma(r)
    H = J.T @ J
    cov = sigma ** 2 * np.linalg.pinv(H)
    # the moves and their std: a central-difference Jacobian of the moved quantities
    base = _moves(S0, G0, S, G)
    D = np.zeros((base.size, len(free)))
    for k, i in enumerate(free):
        h = 1e-6
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        D[:, k] = (_moves(S0, G0, *_placements(model, xp)) - _moves(S0, G0, *_placements(model,
                                                                                    xm))) / (2 * h)
    C = D @ cov @ D.T
    old = _moves(S0, G0, S0, G0)  # the positions as they were, no rotation
    # a tree's boards: the one that moved most
    b = 6 + 6 * int(np.argmax([np.linalg.norm(base[a:a + 3] - old[a:a + 3])
                                for a in range(6, base.size, 6)]))
    moved = {"camera_mm": float(np.linalg.norm(base[0:3] - old[0:3]) * 1e3),
             "camera_deg": float(np.degrees(np.linalg.norm(base[3:6]))),
             "board_mm": float(np.linalg.norm(base[b:b + 3] - old[b:b + 3]) * 1e3),
             "board_deg": float(np.degrees(np.linalg.norm(base[b + 3:b + 6])))}

    def std(a, b):
        return float(np.sqrt(max(np.trace(C[a:b, a:b]), 0.0)))
    moved_std = {"camera_mm": std(0, 3) * 1e3, "camera_deg": float(np.degrees(std(3, 6))),
                 "board_mm": std(b, b + 3) * 1e3, "board_deg": float(np.degrees(std(b + 3, b + 6)))}
    return Reregistration(x, S, G, held, now, held_rows, now_rows, moved, moved_std,
                          ident.explanations)
