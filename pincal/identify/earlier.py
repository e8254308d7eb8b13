"""``fit --prior OUT/report.json``: an earlier calibration's estimate and posterior as the prior
of the kinematics (:func:`earlier_prior`, its noise :func:`earlier_sigma`), and what the new rows
moved, released to its tolerance and named (:func:`release_moved`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from .prior import Prior


def earlier_prior(path, pm, widths: np.ndarray | None) -> Prior:
    """``--prior OUT/report.json``: N(its estimate, its posterior covariance) over the
    kinematic parameters (joint corrections and terms) this fit shares with it, by name; bad
    input naming the file when it is not a report of this robot's parameters."""
    p = Path(path)
    try:
        rep = json.loads(p.read_text())
        params = {q["name"]: q for q in rep["parameters"]}
        names, C = rep["covariance"]["names"], np.asarray(rep["covariance"]["matrix"], float)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--prior {p}: not a pincal report.json with a covariance ({exc})",
                         culprit=str(p)) from None
    kinematic = {pm.names[i] for i in range(pm.size)
                 if pm.describe(i)[0].kind == "joint"
                 or (getattr(pm, "terms", None) is not None
                     and pm.term_slice.start <= i < pm.term_slice.stop)}
    pos = {n: k for k, n in enumerate(names)}
    shared = [n for n in pm.names if n in kinematic and n in pos]
    if not shared:
        raise InputError(f"--prior {p}: none of its parameters is a kinematic parameter of "
                         "this fit (another robot's calibration, or one with its kinematics "
                         "held)", culprit=str(p))
    k = [pos[n] for n in shared]
    cols = np.array([pm.index(n) for n in shared], int)
    mean = np.array([float(params[n]["estimate"]) for n in shared])
    Ck = C[np.ix_(k, k)]
    # a posterior at its numerical floor in some direction (an exact merge): no tighter than a
    # millionth of the tolerance there
    floor = (np.full(len(cols), 1e-9) if widths is None else
             np.where(np.isfinite(widths[cols]), (1e-6 * widths[cols]) ** 2, 1e-18))
    Ck = 0.5 * (Ck + Ck.T) + np.diag(floor)
    try:
        return Prior.from_covariance(cols, Ck, mean)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(Ck)
        return Prior.from_covariance(cols, (V * np.maximum(w, floor.min())) @ V.T, mean)


def earlier_sigma(path) -> float:
    """An earlier calibration's own residual noise: its sigma [px] (images), else its residual
    in units of the stated noise (report.json ``residuals_px.sigma_px`` or
    ``errors.sigma_normalised``)."""
    rep = json.loads(Path(path).read_text())
    v = ((rep.get("residuals_px") or {}).get("sigma_px")
         or (rep.get("errors") or {}).get("sigma_normalised"))
    if not v or not np.isfinite(float(v)):
        raise InputError(f"--prior {path}: it gives no residual noise (residuals_px.sigma_px "
                         "or errors.sigma_normalised)", culprit=str(path))
    return float(v)


RELEASE_SIGMA = 4.0
"""``--prior``: a parameter is released to its tolerance when freeing it lowers the cost by more
than this squared (a score of this many standard deviations) at the earlier calibration's noise."""


def _release_scores(model, obs, fine, earlier, released, sigma0: float, widths) -> dict:
    """{vector index: score}: for each parameter of the earlier prior not yet released, how
    far the new rows pull it (in standard deviations): the fall of the linearised cost

        Phi(d) = |r + J d|^2 / s0^2 + (x + d - m)^T L (x + d - m)

    (s0 the earlier calibration's own noise, L the prior's precision) when its part of the
    earlier posterior is dropped (the others' marginal kept) and its tolerance takes over:
    sqrt(min Phi - min Phi_i), a chi-square of one degree of freedom where the robot did not
    change."""
    clean = obs.subset(fine.inliers) if not np.all(fine.inliers) else obs
    r, J = model.residual_jacobian(fine.x, clean)
    free = np.asarray(fine.free, int)
    pos = {int(i): k for k, i in enumerate(free)}
    Jf = J[:, free] / sigma0
    r = r / sigma0
    size = model.parameters.size
    prior = fine.prior
    total = prior.precision(size)
    mean = np.zeros(size)
    mean[prior.cols] = prior.centre()
    C = earlier.covariance()
    e_cols = np.asarray(earlier.cols, int)
    other = total.copy()
    other[np.ix_(e_cols, e_cols)] -= earlier.W.T @ earlier.W
    x = np.asarray(fine.x, float)

    def best(Lam):
        L = Lam[np.ix_(free, free)]
        dx = (x - mean)[free]
        N = Jf.T @ Jf + L
        b = Jf.T @ r + L @ dx
        phi0 = float(r @ r + dx @ L @ dx)
        return phi0 - float(b @ np.linalg.lstsq(N, b, rcond=None)[0])

    base = best(total)
    out = {}
    for j, i in enumerate(e_cols):
        if int(i) in released or int(i) not in pos:
            continue
        keep = np.ones(len(e_cols), bool)
        keep[j] = False
        Lam = other.copy()
        if keep.any():
            kc = e_cols[keep]
            Lam[np.ix_(kc, kc)] += np.linalg.inv(C[np.ix_(keep, keep)])
        if widths is not None and np.isfinite(widths[i]):
            Lam[i, i] += 1.0 / widths[i] ** 2
        out[int(i)] = float(np.sqrt(max(base - best(Lam), 0.0)))
    return out


def release_moved(fine, earlier, refit, model, obs, sigma0: float, widths,
                  source) -> tuple:
    """(FineResult, report.json ``prior``): the fit with an earlier calibration's posterior as
    prior N(m, P) (``--prior``), and what moved released: the parameter whose release explains
    the new rows best (:func:`_release_scores`) when its score is above
    :data:`RELEASE_SIGMA`, its part of the prior dropped (the tolerance bounds it) and the fit
    made again from its solution; one at a time, at most three."""
    P = earlier.covariance()
    mean = earlier.centre()
    cols = np.asarray(earlier.cols, int)
    released: list = []
    scores: dict = {}
    cur = earlier
    for _ in range(3):
        sc = _release_scores(model, obs, fine, cur, released, sigma0, widths)
        if not sc:
            break
        i = max(sc, key=sc.get)
        if sc[i] <= RELEASE_SIGMA:
            break
        released.append(i)
        scores[i] = sc[i]
        keep = ~np.isin(cols, released)
        cur = (Prior.from_covariance(cols[keep], P[np.ix_(keep, keep)], mean[keep])
               if keep.any() else None)
        fine = refit(fine.x, earlier=cur)
        if cur is None:
            break
    pos = {int(i): k for k, i in enumerate(fine.free)}
    post = np.sqrt(np.maximum(np.diag(fine.covariance), 0.0))
    std = np.sqrt(np.maximum(np.diag(P), 0.0))

    def entry(i):
        j = int(np.flatnonzero(cols == i)[0])
        rot = model.parameters.describe(i)[1].startswith("r")
        d = float(fine.x[i] - mean[j])
        return {"parameter": model.parameters.names[i], "moved": d,
                "moved_in": f"{np.degrees(d):.3g} deg" if rot else f"{d * 1e3:.3g} mm",
                "prior_std": float(std[j]),
                "std": float(post[pos[i]]) if i in pos else None, "sigma": scores[i]}

    info = {"source": str(source), "released": [entry(i) for i in released],
            "note": "the earlier calibration's estimate and posterior covariance were this "
                    "fit's prior; released: the parameters the new rows pulled away from it "
                    f"by more than {RELEASE_SIGMA:g} sigma (sigma: the fall of the cost at the "
                    "earlier calibration's noise when the parameter is freed), estimated "
                    "anew within their tolerance"}
    return fine, info
