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
than :data:`AUTO_TIE`, by more than the standard error of the folds' paired differences
(the one-standard-error rule) and by :data:`AUTO_Z` standard errors of the rows' paired
differences (each row's held-out squared error under the one model less under the other), and
no worse than it on more than half of the region folds. The rows' test is what tells a small
gain the data hold from a chance one: on the UR10's 2,773 poses compliance predicts 0.8%
better than the geometry, every fold alike, 5.6 standard errors of the rows; on 60 simulated
poses of an offset7 without terms (seeds 3-10) no richer model is more than 1.1 of them
ahead, most are behind.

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


AUTO_TIE = 0.005
"""``--model auto`` keeps the simpler model unless a richer one predicts better by this share
of the held-out RMS (and by :data:`AUTO_Z` standard errors of the rows)."""
AUTO_Z = 2.0
"""... and by this many standard errors of the rows' paired differences of held-out squared
error (:func:`_paired_z`): the rows of one cross-validation share their training rows, so
their differences are not quite independent; the other tests (the margin, the folds' spread,
the regions) stand beside it. 3 was tried and cost the Motoman tracker set its best model:
lateral compliance predicts 5-6% better than compliance there, ahead on 4 of 5 folds, at
2.4-4.1 standard errors of its 234 rows (5-fold held out: 1.546 mm with 2, 1.627 with 3)."""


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
    candidates: {model: {rms, per_fold, z, region_rms, region_per_fold}}, steps} (RMS of the
    held-out rows' residuals: px, or mm; ``z``: {simpler model: :func:`_paired_z` of this one
    against it} over the random folds' rows; ``steps``: each richer model against the one kept
    at its turn, :func:`compare`'s figures with ``candidate`` and ``kept``). ``fit``:
    ``fit(kin, observations, opts) -> FitOutcome``, the whole fit of a fold's rows from the one
    start.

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
        """(held-out RMS, units, per-row squared error) of each (model, train, test) job, in
        forked processes."""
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
        sq = sum(rms ** 2 * units for rms, units, _ in got)
        n = sum(units for _, units, _ in got)
        return float(np.sqrt(sq / max(n, 1))), [float(rms) for rms, _, _ in got]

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
    per_row = {}
    for i, m in enumerate(models):
        rms, per_fold = pooled(got[i * k:(i + 1) * k])
        out["candidates"][m] = {"rms": rms, "per_fold": per_fold}
        per_row[m] = np.concatenate([sq for _, _, sq in got[i * k:(i + 1) * k]])
    for i, m in enumerate(models):
        out["candidates"][m]["z"] = {s: _paired_z(per_row[s], per_row[m]) for s in models[:i]}
    best, out["steps"] = models[0], []
    for cand in models[1:]:
        if _wins_random(out["candidates"][cand], out["candidates"][best], best):
            with_regions(best, cand)
        step = compare(out["candidates"][cand], out["candidates"][best], best)
        out["steps"].append({"candidate": cand, "kept": best, **step})
        if step["taken"]:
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
        if _better(c, choice["candidates"][best], best):
            best = cand
    return best


_JOB: list = []
"""The folds' shared inputs, set before the processes fork (nothing of them is pickled)."""


def _cores() -> int:
    return processes()


def _score(i: int) -> tuple[float, int, np.ndarray]:
    """(held-out RMS, units, each test row's sum of squared unit errors) of fold job ``i`` of
    :data:`_JOB`: its model fitted on the train rows (the one start), scored on the test
    rows (px^2, or mm^2; the rows in the order of ``test``)."""
    kin, obs, Q, opts, fit, jobs = _JOB[0]
    cand, train, test = jobs[i]
    fo = fit(kin, obs.subset(train), replace(opts, model=cand))
    data = obs.subset(test).chain_data(Q[test])
    if fo.model.n_sessions > 1 and data.observations.session is None:
        raise InputError("a fold lost its sessions", culprit="--model")
    return _errors(fo.model, fo.fine.x, data.observations)


def _paired_z(kept: np.ndarray, cand: np.ndarray) -> float:
    """How many standard errors a candidate's held-out squared error per row lies below the
    kept model's: mean(d) / (std(d) / sqrt(n)), d the rows' paired differences."""
    d = np.asarray(kept, float) - np.asarray(cand, float)
    if len(d) < 2:
        return 0.0
    se = float(np.std(d, ddof=1)) / np.sqrt(len(d))
    return float(np.mean(d) / se) if se > 0 else 0.0


def compare(cand: dict, best: dict, best_name: str) -> dict:
    """The rule's tests of a richer model against the one kept (``best_name``), as report.json
    ``model.auto.steps`` gives them: {taken, gain (share of the kept model's held-out RMS),
    fold_se (the folds' paired standard error, same share), z (:func:`_paired_z` over the rows),
    regions_ahead, regions (region folds where its RMS is at most the kept one's, of how many;
    absent when the regions were not judged), failed (the first test it failed, in words;
    absent when taken)}."""
    d = np.asarray(best["per_fold"], float) - np.asarray(cand["per_fold"], float)
    se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    rms = max(best["rms"], 1e-300)
    out = {"gain": (best["rms"] - cand["rms"]) / rms, "fold_se": se / rms,
           "z": float(cand["z"].get(best_name, 0.0))}
    if "region_per_fold" in cand and "region_per_fold" in best:
        ahead = np.asarray(cand["region_per_fold"]) <= np.asarray(best["region_per_fold"])
        out["regions_ahead"], out["regions"] = int(ahead.sum()), len(ahead)
    gain = f"{100 * out['gain']:+.1f}% held out"
    if out["gain"] <= AUTO_TIE:
        out["failed"] = f"{gain}, more than {100 * AUTO_TIE:+.1f}% needed"
    elif out["gain"] * rms <= se:
        out["failed"] = (f"{gain}, within the folds' standard error "
                         f"({100 * out['fold_se']:.1f}%)")
    elif out["z"] <= AUTO_Z:
        out["failed"] = (f"{gain} but {out['z']:.1f} standard errors of the rows, more than "
                         f"{AUTO_Z:g} needed")
    elif "regions" in out and 2 * out["regions_ahead"] <= out["regions"]:
        out["failed"] = (f"{gain} but ahead on {out['regions_ahead']} of {out['regions']} "
                         f"held-out regions, more than half needed")
    out["taken"] = "failed" not in out
    return out


def _wins_random(cand: dict, best: dict, best_name: str) -> bool:
    """Whether a richer model beats the one kept (``best_name``) on the random rows: by more
    than :data:`AUTO_TIE` of its held-out RMS, by more than one standard error of the folds'
    paired differences (the one-standard-error rule, paired by fold: the folds share their
    rows, so their spread is the models' own difference, not the rows') and by
    :data:`AUTO_Z` standard errors of the rows' (``cand['z']``, :func:`_paired_z`)."""
    return compare({k: cand[k] for k in ("rms", "per_fold", "z")}, best, best_name)["taken"]


def _better(cand: dict, best: dict, best_name: str) -> bool:
    """:func:`_wins_random`, and on the regions no worse (where both were judged there): on
    more than half of the region folds its held-out RMS at most the kept model's (a sign
    test's majority, not the pooled RMS, which one region can carry: on the UR10's series C
    compliance is ahead of the geometry on 11 of 12 regions and 22% behind on the twelfth, the
    shoulder lift's top quarter, 1.2% behind pooled; on series B it is 33% ahead)."""
    return compare(cand, best, best_name)["taken"]


def _errors(model, x: np.ndarray, obs) -> tuple[float, int, np.ndarray]:
    """(RMS of the units' errors [px, or mm for poses and points], units, each row's sum of
    its units' squared errors) of a model at x."""
    units = obs.unit_errors(model.residuals(x, obs))
    v = units["px"] if "px" in units else units["position_m"] * 1e3
    idx = np.asarray(obs.image_index)
    per_row = np.bincount(idx, weights=np.square(v), minlength=obs.n_images)
    rms = float(np.sqrt(np.mean(np.square(v)))) if len(v) else 0.0
    return rms, len(v), per_row
