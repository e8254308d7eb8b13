"""``--model auto``: the model a fit uses chosen by cross-validation among the geometric model
and the non-geometric ones (:func:`choose_model`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..model.chain import KinematicModel
from ..observe.record import Observations
from ..options import FitOptions

AUTO_MODELS = ("geometric", "compliance", "harmonic", "full")
"""What ``--model auto`` chooses from, simplest first (a tree's: :data:`TREE_AUTO_MODELS`)."""


TREE_AUTO_MODELS = ("geometric", "compliance", "lateral", "harmonic", "full")
"""A tree's ``--model auto`` candidates: lateral compliance beside the others."""


AUTO_TIE = 0.01
"""``--model auto`` keeps the simpler model unless a richer one predicts better by this share
(0.5% before the tolerance prior: on 60 tracked poses of an offset7 with no term in its truth,
compliance then won by 0.56%, every fold alike, taking up what the prior left of the weakly
seen geometry)."""


def choose_model(kin: KinematicModel, obs: Observations, Q: np.ndarray,
                 opts: FitOptions, fit) -> dict:
    """``--model auto``: k-fold cross-validation (``--folds``, rows assigned to folds by a
    seeded permutation) of each of :data:`AUTO_MODELS` (a tree's :data:`TREE_AUTO_MODELS`) on
    the fit's own used rows: each fold
    fitted on the others (the whole fit: start, fine stage, rejections) and scored on its own
    rows (RMS of their residuals: px, or mm); the model with the least pooled held-out RMS,
    the simpler one unless a richer one is better by :data:`AUTO_TIE`. Returns report.json's
    ``model.auto``: {chosen, folds, unit, candidates: {model: {rms, per_fold}}}. ``fit``:
    ``fit(kin, observations, opts) -> FitOutcome``, the whole fit of a fold's rows
    (:func:`pincal.pipeline.run_fit`'s own)."""
    rows = np.flatnonzero(obs.used)
    k = max(2, min(int(opts.folds), len(rows) // max(opts.min_images, 2)))
    fold_of = np.empty(len(rows), int)
    fold_of[np.random.default_rng(0).permutation(len(rows))] = np.arange(len(rows)) % k
    out = {"folds": k, "unit": "px" if obs.kind == "images" else "mm", "candidates": {}}
    models = TREE_AUTO_MODELS if kin.is_tree else AUTO_MODELS
    for cand in models:
        per_fold, sq, n = [], 0.0, 0
        for f in range(k):
            train, test = rows[fold_of != f], rows[fold_of == f]
            fo = fit(kin, obs.subset(train), replace(opts, model=cand))
            sub = obs.subset(test)
            data = sub.chain_data(Q[test])
            if fo.model.n_sessions > 1 and data.observations.session is None:
                raise InputError("a fold lost its sessions", culprit="--model")
            units = data.observations.n_units
            rms = _rms(fo.model, fo.fine.x, data.observations)
            per_fold.append(rms)
            sq += rms ** 2 * units
            n += units
        out["candidates"][cand] = {"rms": float(np.sqrt(sq / max(n, 1))),
                                   "per_fold": [float(v) for v in per_fold]}
    best = models[0]
    for cand in models[1:]:
        if _better(out["candidates"][cand], out["candidates"][best]):
            best = cand
    out["chosen"] = best
    return out


def _better(cand: dict, best: dict) -> bool:
    """Whether a richer model beats the one kept: by more than :data:`AUTO_TIE` of its held-out
    RMS and by more than one standard error of the folds' paired differences (the one-standard-
    error rule, paired by fold: the folds share their rows, so their spread is the models' own
    difference, not the rows')."""
    d = np.asarray(best["per_fold"], float) - np.asarray(cand["per_fold"], float)
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    gain = best["rms"] - cand["rms"]
    return gain > AUTO_TIE * best["rms"] and gain > se


def _rms(model, x: np.ndarray, obs) -> float:
    """RMS of the units' errors [px, or mm for poses and points] of a model at x."""
    units = obs.unit_errors(model.residuals(x, obs))
    v = units["px"] if "px" in units else units["position_m"] * 1e3
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else 0.0
