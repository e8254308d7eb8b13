"""``--model auto``: the model a fit uses chosen by cross-validation among the geometric model
and the non-geometric ones (:func:`choose_model`).

Two kinds of folds score each candidate, each fold fitted on the other rows (the whole fine
stage and its rejections, from the start found once on all the rows) and scored on its own:

* **random rows** (``--folds`` k, a seeded permutation): how well a model predicts poses
  among those captured;
* **regions** (when one session): for each moving joint, the :data:`REGION_SHARE` of the rows
  at each end of its range held out in turn (those above its 75th percentile of readings,
  then those below its 25th): how well a model predicts a part of the joint space it has not
  seen. A term fitted on one part of a joint's range and carried into another can be far
  worse there than the geometry alone (a UR10's harmonics fitted on one day's poses left
  6.4 mm at another day's, where the geometric fit left 0.9 and nominal 1.1), which random
  rows never show: on that UR10's 2,773 poses the random rows put the harmonics 3% ahead of
  the geometry, its ends of the joints' ranges 20% behind. (Regions by k-means of the
  readings, tried first, lie inside the range and put the harmonics ahead as well.)

A richer model replaces the one kept only when it predicts the random rows better by more
than :data:`AUTO_TIE` and by more than the standard error of the folds' paired differences
(the one-standard-error rule), and the regions no worse.

The folds' fits are independent: they run in forked processes, one per core
(:func:`pincal.cores.processes`), each returning its held-out RMS and unit count alone (the same
numbers as in one process: every fit is deterministic).
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import replace

import numpy as np

from ..cores import processes
from ..errors import InputError
from ..model.chain import KinematicModel
from ..observe.record import Observations
from ..options import FitOptions

AUTO_MODELS = ("geometric", "compliance", "lateral", "harmonic", "full")
"""What ``--model auto`` chooses from, simplest first."""
TREE_AUTO_MODELS = AUTO_MODELS
"""A tree's: the same (lateral compliance was a tree's alone before)."""


AUTO_TIE = 0.01
"""``--model auto`` keeps the simpler model unless a richer one predicts better by this share
(0.5% before the tolerance prior: on 60 tracked poses of an offset7 with no term in its truth,
compliance then won by 0.56%, every fold alike, taking up what the prior left of the weakly
seen geometry)."""


REGION_SHARE = 0.25
"""The share of the rows at one end of a joint's range that a region fold holds out."""
REGION_JOINTS = 6
"""Region folds for this many joints at most: those whose readings spread the widest (a
humanoid's 17 would take 34 folds a model)."""


def region_folds(Q: np.ndarray, min_rows: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(train, test)] index arrays into Q (N, n): per moving joint (readings spread over more
    than :data:`pincal.model.terms.MOVING_RAD`; the :data:`REGION_JOINTS` widest, in chain
    order), its rows above the (1 - REGION_SHARE) quantile, then those below the REGION_SHARE
    quantile, held out; a split with fewer than ``min_rows`` rows to train on, or none to test,
    is left out."""
    from ..model.terms import MOVING_RAD

    Q = np.asarray(Q, float)
    out = []
    spread = np.ptp(Q, axis=0) if Q.ndim == 2 and len(Q) else np.zeros(0)
    widest = sorted(np.argsort(-spread, kind="stable")[:REGION_JOINTS])
    for j in widest:
        if spread[j] <= MOVING_RAD:
            continue
        hi, lo = np.quantile(Q[:, j], [1 - REGION_SHARE, REGION_SHARE])
        for test in (Q[:, j] > hi, Q[:, j] < lo):
            if test.any() and (~test).sum() >= min_rows:
                out.append((np.flatnonzero(~test), np.flatnonzero(test)))
    return out


def choose_model(kin: KinematicModel, obs: Observations, Q: np.ndarray,
                 opts: FitOptions, fit) -> dict:
    """``--model auto`` (module docstring) among :data:`AUTO_MODELS` on the fit's own used
    rows. Returns report.json's ``model.auto``: {chosen, folds, region_folds, unit,
    candidates: {model: {rms, per_fold, region_rms, region_per_fold}}} (RMS of the held-out
    rows' residuals: px, or mm). ``fit``: ``fit(kin, observations, opts) -> FitOutcome``, the
    whole fit of a fold's rows from the one start.

    The random-row folds are fitted for every model; a model's region folds only when the rule
    asks for them: the kept model's and a richer one's, once the richer one wins the random rows
    (a model that loses there is never judged on the regions, so the choice is the one all
    folds would give; a candidate without ``region_rms`` lost on the random rows). On a
    two-arm tree of 250 tracker poses that is 49 fits instead of 85."""
    rows = np.flatnonzero(obs.used)
    k = max(2, min(int(opts.folds), len(rows) // max(opts.min_images, 2)))
    fold_of = np.empty(len(rows), int)
    fold_of[np.random.default_rng(0).permutation(len(rows))] = np.arange(len(rows)) % k
    random = [(rows[fold_of != f], rows[fold_of == f]) for f in range(k)]
    regions = ([] if obs.sessions else
               [(rows[tr], rows[te]) for tr, te in region_folds(Q[rows],
                                                                max(opts.min_images, 2))])
    out = {"folds": k, "region_folds": len(regions),
           "unit": "px" if obs.kind == "images" else "mm", "candidates": {}}
    models = TREE_AUTO_MODELS if kin.is_tree else AUTO_MODELS

    def scored(jobs) -> list:
        """(held-out RMS, units) of each (model, train, test) job, in forked processes."""
        _JOB[:] = [(kin, obs, Q, opts, fit, jobs)]
        try:
            workers = min(len(jobs), _cores())
            if workers > 1 and "fork" in mp.get_all_start_methods():
                with mp.get_context("fork").Pool(workers) as pool:
                    return pool.map(_score, range(len(jobs)), chunksize=1)
            return [_score(i) for i in range(len(jobs))]
        finally:
            _JOB.clear()

    def pooled(got) -> tuple[float, list]:
        sq = sum(rms ** 2 * units for rms, units in got)
        n = sum(units for _, units in got)
        return float(np.sqrt(sq / max(n, 1))), [float(rms) for rms, _ in got]

    def with_regions(*names) -> None:
        need = [m for m in names if "region_rms" not in out["candidates"][m]]
        if not regions or not need:
            return
        got = scored([(m, tr, te) for m in need for tr, te in regions])
        for i, m in enumerate(need):
            entry = out["candidates"][m]
            entry["region_rms"], entry["region_per_fold"] = pooled(
                got[i * len(regions):(i + 1) * len(regions)])

    got = scored([(m, tr, te) for m in models for tr, te in random])
    for i, m in enumerate(models):
        rms, per_fold = pooled(got[i * k:(i + 1) * k])
        out["candidates"][m] = {"rms": rms, "per_fold": per_fold}
    best = models[0]
    for cand in models[1:]:
        if _wins_random(out["candidates"][cand], out["candidates"][best]):
            with_regions(best, cand)
            if _better(out["candidates"][cand], out["candidates"][best]):
                best = cand
    out["chosen"] = best
    return out


def pick(choice: dict, models=AUTO_MODELS, without=()) -> str:
    """The model the rule of the module docstring keeps among ``models`` (simplest first)
    but those ``without`` (a model whose final fit failed the gates), from a cross-validation's
    scores (:func:`choose_model`'s ``candidates``); the first model when every other is
    left out. A candidate never judged on the regions (it lost the random rows to a model left
    out now) is not taken where there were region folds: nothing showed it holds there."""
    cands = [m for m in models if m in choice["candidates"] and m not in without]
    best = cands[0] if cands else models[0]
    for cand in cands[1:]:
        c = choice["candidates"][cand]
        if choice.get("region_folds") and "region_rms" not in c:
            continue
        if _better(c, choice["candidates"][best]):
            best = cand
    return best


_JOB: list = []
"""The folds' shared inputs, set before the processes fork (nothing of them is pickled)."""


def _cores() -> int:
    return processes()


def _score(i: int) -> tuple[float, int]:
    """(held-out RMS, units) of fold job ``i`` of :data:`_JOB`: its model fitted on the train
    rows (the one start), scored on the test rows."""
    kin, obs, Q, opts, fit, jobs = _JOB[0]
    cand, train, test = jobs[i]
    fo = fit(kin, obs.subset(train), replace(opts, model=cand))
    data = obs.subset(test).chain_data(Q[test])
    if fo.model.n_sessions > 1 and data.observations.session is None:
        raise InputError("a fold lost its sessions", culprit="--model")
    return _rms(fo.model, fo.fine.x, data.observations), int(data.observations.n_units)


def _wins_random(cand: dict, best: dict) -> bool:
    """Whether a richer model beats the one kept on the random rows: by more than
    :data:`AUTO_TIE` of its held-out RMS and by more than one standard error of the folds'
    paired differences (the one-standard-error rule, paired by fold: the folds share their
    rows, so their spread is the models' own difference, not the rows')."""
    d = np.asarray(best["per_fold"], float) - np.asarray(cand["per_fold"], float)
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    gain = best["rms"] - cand["rms"]
    return gain > AUTO_TIE * best["rms"] and gain > se


def _better(cand: dict, best: dict) -> bool:
    """:func:`_wins_random`, and on the regions no worse (where both were judged there)."""
    regions = ("region_rms" not in cand or "region_rms" not in best
               or cand["region_rms"] <= best["region_rms"])
    return _wins_random(cand, best) and regions


def _rms(model, x: np.ndarray, obs) -> float:
    """RMS of the units' errors [px, or mm for poses and points] of a model at x."""
    units = obs.unit_errors(model.residuals(x, obs))
    v = units["px"] if "px" in units else units["position_m"] * 1e3
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else 0.0
