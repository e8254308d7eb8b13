"""Fine identification (the paper's section 2.3): least squares on the pixel error.

Objective (paper Eqs. 11-12, squared): for the free parameters x_F of the vector x laid out by
:class:`pincal.model.parameters.ParameterMap`,

    min_x  sum_k  rho( |uv_k(x) - uv_k(detected)|^2 / s^2 )

with ``uv_k`` the projection of corner k through camera_T_base, the chain and tool_T_board
(:mod:`pincal.model.predict`). ``rho`` is the identity for the final solve and Huber's loss for
the robust one (Huber's weights with k = ``huber_k`` x ``s``, ``s`` = 1.4826 x the median
absolute residual (MAD), floored at ``scale_floor_px`` for corners or ``scale_floor_noise`` for
residuals in units of a stated noise). Every setting named here is a field of
:class:`pincal.options.FitOptions`.

Solver: Levenberg-Marquardt (``scipy.optimize.least_squares``, MINPACK's ``lm``) with the
analytic Jacobian, on the exact per-image compression of :meth:`CornerModel.compressed` (the
same steps as on every pixel row, at a fraction of MINPACK's cost). Huber's loss is applied by
iteratively reweighted least squares (``irls_passes`` LM
solves with Huber's weights, each warm-started, on ``robust_units_per_image`` corners of each
image spread over the board, to ``coarse_tol``), the final solve is plain LM on every inlier.
Scaling between metres and radians: ``x_scale='jac'`` (each parameter is scaled by its
Jacobian column norm, so a step weighs a millimetre and a milliradian by what they do to the
pixels). Stopping: relative change of the cost below ``ftol``, of x below ``xtol``, or gradient
below ``gtol`` (least_squares' rules), or ``max_nfev`` evaluations; and, tested at every
point evaluated (no lower in cost than the best before it), when the Gauss-Newton step left
is negligible: with r, J the residuals and Jacobian there, the step's predicted decrease
``d = |Q^T r|^2`` (J = QR) is the squared length of the step in the metric of the covariance,
times sigma^2 = |r|^2 / (m - p): the final solve stops at ``d <= step_tol^2 |r|^2 / (m - p)``
(the step left moves every combination a^T x by at most ``step_tol`` of its standard deviation),
a coarse solve at ``d <= coarse_tol |r|^2`` (MINPACK's own tests need one more step to see the
cost stop falling). At a trial point the test is first
made with the last Jacobian J0 (:meth:`ChainModel.chord`: the residuals alone evaluated,
``d ~ |R0^-T J0^T r|^2``; J differs from J0 by the step times the model's curvature, a
second-order change of d), and a step left within ``CHORD_REACH`` of the test is taken with J0
too (at most ``chord_steps`` chord steps, each tested the same way) before a Jacobian is
evaluated there; the covariance then comes from the last Jacobian evaluated.

Outliers: after the robust stage, whole images whose median corner distance is far above the
others' (median + ``image_k`` x 1.4826 MAD over images, at least ``image_floor`` x the
median, and for corners at least ``image_floor_px``) are rejected (a wrong joint reading or
detection moves every corner of an image), then single corners beyond ``corner_k`` x the
robust sigma; after a round that rejects an image the clean data are solved again (robustly)
and the rounds repeat until none changes (at most ``reject_rounds``); a round that rejects
single corners only goes straight to the final solve.

Uncertainty: ``cov = sigma^2 (J_F^T J_F)^-1`` at the solution, ``sigma^2 = SSR / (m - p)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares

from ..model.chain_model import ChainModel
from ..model.observations import CornerObservations
from ..options import FitOptions
from .identifiability import Identifiability, analyse, useful_precision
from .prior import Prior


@dataclass
class SolveResult:
    x: np.ndarray
    cost: float
    """0.5 x sum of squared residuals [px^2] (least_squares' convention)."""
    nfev: int
    njev: int
    status: int
    message: str
    history: list = field(default_factory=list)
    """(evaluation, RMS length of a residual unit: the corner distance [px], or a pose's or
    point's residual in units of its noise) at every residual evaluation; weighted (Huber)
    in the robust solves."""
    information: tuple | None = None
    """(J_c (F + 1, F), |r|^2) of a compressed solve: J_c^T J_c = J_F^T J_F, the Jacobian over
    the free parameters (weighted, without a prior's rows) at x or at the point a settled
    step before it, and the weighted sum of squares at x; None when not kept."""


def solve(model: ChainModel, obs: CornerObservations, x0: np.ndarray, free: np.ndarray,
          opts: FitOptions, weights: np.ndarray | None = None,
          history: list | None = None, compress: bool | None = None,
          tol: float | None = None, prior: Prior | None = None,
          prior_scale: float = 1.0) -> SolveResult:
    """Levenberg-Marquardt over the free indices of x from x0; residuals of corner k are
    multiplied by sqrt(weights[k]) (IRLS for the robust loss).

    ``compress`` (default: whenever the model allows it) hands MINPACK the exact compression of
    :meth:`CornerModel.compressed` (F + 1 rows with the same sum of squares and Gauss-Newton
    model) instead of the 2M pixel residuals: the same steps for a fraction of the cost.
    ``prior`` adds its rows (:class:`Prior`) at ``prior_scale`` [residual units].
    """
    free = np.asarray(free, dtype=int)
    if model.chain_held and np.any(free < model.parameters.joint_slice.stop):
        raise ValueError("the model holds its chain: its corrections cannot be free")
    x_full = np.array(x0, float)
    hist = [] if history is None else history
    sw = None if weights is None else np.repeat(np.sqrt(weights), obs.group)
    compress = model.compressible if compress is None else compress
    m = obs.n_units  # the history is the RMS length of a residual unit (a corner distance)
    cache: dict = {}

    def expand(z):
        x = x_full.copy()
        x[free] = z
        return x

    def evaluate(z):
        key = z.tobytes()
        if cache.get("key") != key:
            if compress:
                r, Jf, rr = model.compressed(expand(z), obs, free, weights)
            else:
                r, J = model.residual_jacobian(expand(z), obs)
                Jf = J[:, free]
                if sw is not None:
                    r, Jf = r * sw, Jf * sw[:, None]
                rr = float(r @ r)
            Jd = Jf
            if prior is not None:
                rp, Jp = prior.rows(expand(z), free, prior_scale)
                r, Jf = np.concatenate([r, rp]), np.vstack([Jf, Jp])
            cache.update(key=key, z=z.copy(), r=r, J=Jf, Jd=Jd, rr=rr)
        return cache["r"], cache["J"]

    def fun(z):
        r = evaluate(z)[0]
        hist.append((len(hist) + 1, float(np.sqrt(cache["rr"] / m))))
        return r

    def jac(z):
        return evaluate(z)[1]

    ftol, xtol = (opts.ftol, opts.xtol) if tol is None else (tol, tol)
    # the settling test: the Gauss-Newton decrease left, relative to |r|^2
    dof = max(m * obs.group - len(free), 1)
    settle = (tol if tol is not None else opts.step_tol ** 2 / dof) if opts.step_tol > 0 else 0
    lowest = [np.inf]
    n_eval = [0]

    def settled():  # at the point just evaluated
        r, J = cache["r"], cache["J"]
        rr = float(r @ r)
        if rr > lowest[0]:  # a trial step MINPACK will refuse: not where to stop
            return False
        lowest[0] = rr
        return _gauss_newton_decrease(r, J, compress) <= settle * rr

    def chord_settled(z):  # at a trial point, before its Jacobian
        # the Gauss-Newton step left at z with the Jacobian of the last point evaluated (see
        # ChainModel.chord); a step left short of a few step_tol is taken with that Jacobian
        # too (a chord step) and tested again, instead of a Jacobian at z. Returns the
        # settled point, or None (then z is evaluated in full)
        R = np.linalg.qr(cache["J"], mode="r")
        best, trail = lowest[0], []
        for step in range(opts.chord_steps + 1):
            g, rr = model.chord(expand(cache["z"]), expand(z), obs, free, weights)
            total = rr
            if prior is not None:
                rp, Jp = prior.rows(expand(z), free, prior_scale)
                g, total = g + Jp.T @ rp, rr + float(rp @ rp)
            if not total <= best:
                return None
            best = total
            trail.append(rr)
            try:
                h = solve_triangular(R, g, trans="T")
            except np.linalg.LinAlgError:
                return None
            d = float(h @ h)
            if d <= settle * total:
                lowest[0] = total
                for rr_k in trail:
                    hist.append((len(hist) + 1, float(np.sqrt(rr_k / m))))
                n_eval[0] += len(trail)
                return z
            if not (step < opts.chord_steps and d <= CHORD_REACH * settle * total):
                return None
            z = z - solve_triangular(R, h)  # the chord step: R^T R dz = -g
        return None

    def fun_settling(z):
        if settle and compress and "z" in cache and cache["key"] != z.tobytes():
            done = chord_settled(z)
            if done is not None:
                raise _Settled(done.copy())
        r = fun(z)
        n_eval[0] += 1
        if settle and settled():
            raise _Settled(z.copy())
        return r

    z0 = x_full[free]
    x_scale = "jac"
    if not np.any(z0):
        # MINPACK bounds its first step by |D z0| x 100 in the scaled units, and by 100 when
        # z0 = 0 (placements starting at their reference: the classic model took 2-3 damped
        # steps to where one Gauss-Newton step lands); the Jacobian's column norms at z0
        # over 100 as a fixed scale lift that bound 100-fold
        x_scale = column_scale(evaluate(z0)[1], FIRST_STEP_SCALE)
    try:
        sol = least_squares(fun_settling, z0, jac=jac, method="lm", x_scale=x_scale,
                            ftol=ftol, xtol=xtol, gtol=opts.gtol, max_nfev=opts.max_nfev)
        z, nfev, njev, status, message = (sol.x, int(sol.nfev), int(sol.njev or 0),
                                          int(sol.status), str(sol.message))
    except _Settled as done:
        z, nfev, njev, status = done.z, n_eval[0], n_eval[0], 2
        message = ("the Gauss-Newton step left is below step_tol standard deviations"
                   if tol is None else "the cost could fall by less than coarse_tol")
    x = expand(z)
    r = model.residuals(x, obs)
    # the covariance needs the Jacobian at x itself: a chord's (the last point evaluated before
    # the chord steps) turns the near-gauge directions the prior alone bounds, and their
    # variance then leaks into what the data do see
    information = None
    if compress and cache.get("key") == z.tobytes():
        information = (cache["Jd"], cache["rr"])
    return SolveResult(x, float(0.5 * r @ r), nfev, njev, status, message, hist, information)


CHORD_REACH = 1e4
"""A chord step is taken when the Gauss-Newton decrease left is within this factor of the
settling test's (the step left within 100 x step_tol standard deviations)."""

WELL_CONDITIONED = 1e-5
"""The covariance comes from the triangular factor when its smallest diagonal entry is above
this times its largest (condition number about 1e5 or less, on unit columns; the pseudo-inverse
of the normal matrix cuts at covariance_rcond = 1e-12, a condition number of 1e6)."""

FIRST_STEP_SCALE = 100.0
"""A solve from x = 0 scales parameter j by this over its Jacobian column norm there."""


MAX_NFEV_MESSAGE = "maximum number of function evaluations"
"""What MINPACK (least_squares' ``lm``) says of a solve stopped at ``max_nfev``."""


def unsettled(solves: list, max_nfev: int) -> list[str]:
    """Report.json ``warnings`` for a fine stage whose final solve stopped at ``max_nfev``
    evaluations before its step settled (``solves``: the stage's [(name, nfev, message)]).
    Its estimates, their std and the predicted errors are then where it stopped, not at the
    least squares (or the MAP): typically a valley the data see weakly, which the solve
    follows a small step at a time."""
    final = [s for s in solves if s[0] == "final"]
    if not final or MAX_NFEV_MESSAGE not in str(final[-1][2]):
        return []
    return [f"the final solve stopped after --max-nfev {max_nfev} residual evaluations, before "
            "its step settled: the estimates may still move along directions the data see "
            "weakly, and their std and the predicted errors are taken where it stopped (a fit "
            "with a larger --max-nfev shows how far they go)"]


def column_scale(J: np.ndarray, factor: float) -> np.ndarray:
    """least_squares' ``x_scale`` for a solve from x = 0: ``factor`` over each column norm of
    the Jacobian J at the start (1 for a column of zeros). Like ``x_scale='jac'`` but fixed,
    and ``factor`` times larger, so that the first trust region holds a Gauss-Newton step
    (from x = 0 MINPACK's is 100 and trf's 1 in the scaled units)."""
    norms = np.linalg.norm(J, axis=0)
    return np.where(norms > 0, factor / np.where(norms > 0, norms, 1.0), 1.0)


class _Settled(Exception):
    """Ends MINPACK's iterations from the residual function at a settled point ``z``."""

    def __init__(self, z: np.ndarray):
        super().__init__()
        self.z = z


def _gauss_newton_decrease(r: np.ndarray, J: np.ndarray, small: bool) -> float:
    """|Q^T r|^2 for J = QR: how much the sum of squares |r|^2 would fall by a Gauss-Newton
    step, by a QR of J when it is small (the compressed problem: F + 1 rows), else through
    the normal equations on unit columns (a stopping test, not a solution)."""
    if small:
        Q = np.linalg.qr(J)[0]
        return float(np.sum((Q.T @ r) ** 2))
    n = np.linalg.norm(J, axis=0)
    n[n == 0] = 1.0
    A = J / n
    g = A.T @ r
    try:
        return float(g @ np.linalg.solve(A.T @ A, g))
    except np.linalg.LinAlgError:
        return float(g @ np.linalg.lstsq(A.T @ A, g, rcond=None)[0])


def spread_units(obs, per_image: int) -> np.ndarray:
    """bool per residual unit: at most ``per_image`` units of each image, spread evenly over its
    units (which are in corner-id order, so over the board's rows): of an image's c units, those
    at slots ceil(j c / per_image), j = 0 .. per_image - 1; images with fewer keep all."""
    counts, _, slot = obs.unit_slots
    c = counts[np.asarray(obs.image_index)]
    # slot s starts one of per_image equal bins of [0, c) when floor(s K / c) > floor((s-1) K / c)
    first = (slot * per_image) // c > ((slot - 1) * per_image) // c
    return (c <= per_image) | first


def fit_placements(model: ChainModel, obs: CornerObservations, x0: np.ndarray,
                   free: np.ndarray, opts: FitOptions, exclude_images=(),
                   per_image: int | None = None) -> SolveResult:
    """Least squares over ``free`` alone, no robust stage, no rejections, no covariance: the
    classic model's fit (nominal chain, best placements), a reference whose residuals are model
    error rather than noise. It stops at ``coarse_tol``. ``exclude_images`` are left out;
    ``per_image`` keeps at most that many units of each image (:func:`spread_units`): with
    millimetres of model error, the placements fitted to 8 well-spread corners of each image
    and to all of them differ by far less than what the comparison shows."""
    keep = ~np.isin(obs.image_index, list(exclude_images))
    if per_image is not None and per_image > 0:
        keep &= spread_units(obs, per_image)
    return solve(model, obs.subset(keep), x0, free, opts, tol=opts.coarse_tol)


def huber_weights(r: np.ndarray, scale: float, k: float = 1.345, group: int = 2) -> np.ndarray:
    """Huber's IRLS weight per unit (corner: group 2) from its residual distance: 1 inside
    k*scale, else k*scale/|r| (a corner far off pulls with a constant force, not a growing
    one)."""
    d = np.linalg.norm(r.reshape(-1, group), axis=1)
    c = k * scale
    return np.where(d <= c, 1.0, c / np.maximum(d, 1e-300))


def robust_sigma(r: np.ndarray) -> float:
    """1.4826 x median |r - median r|: the std of the inliers' residual components [px]."""
    return float(1.4826 * np.median(np.abs(r - np.median(r))))


def per_image_rms(r: np.ndarray, obs: CornerObservations) -> np.ndarray:
    """RMS corner distance [px] per image (nan for an image with no corner); for other
    observations, the RMS length of the residual units."""
    d2 = (r.reshape(-1, obs.group) ** 2).sum(axis=1)
    N = obs.n_images
    s = np.bincount(obs.image_index, weights=d2, minlength=N)
    c = np.bincount(obs.image_index, minlength=N)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(s / c)


def per_image_median(r: np.ndarray, obs: CornerObservations) -> np.ndarray:
    """Median corner distance [px] per image (nan for an image with no corner): a wrong joint
    reading moves every corner of its image, a single bad corner does not move the median."""
    d = np.linalg.norm(r.reshape(-1, obs.group), axis=1)
    idx = np.asarray(obs.image_index)
    out = np.full(obs.n_images, np.nan)
    if not len(d):
        return out
    # each image's distances in a row of its own (inf pads the shorter ones), sorted row by row
    counts, K, slot = obs.unit_slots
    D = np.full((obs.n_images, K), np.inf)
    D[idx, slot] = d
    D.sort(axis=1)
    seen = np.flatnonzero(counts)
    c = counts[seen]
    out[seen] = 0.5 * (D[seen, (c - 1) // 2] + D[seen, c // 2])
    return out


@dataclass
class FineResult:
    x: np.ndarray
    identifiability: Identifiability
    free: np.ndarray
    covariance: np.ndarray
    """Of the free parameters, in x's units."""
    sigma_px: float
    """Residual std of the final fit [px]."""
    rejected_images: dict
    """{image index: RMS [px] at rejection}."""
    rejected_corners: list
    """(image index, corner id, |residual| [px])."""
    history: list
    solves: list
    inliers: np.ndarray
    """bool per corner of the input observations."""
    prior_widths: np.ndarray | None = None
    """Per parameter of the map, its tolerance prior's 1-sigma width (inf: none); None when the
    fit had no tolerance prior."""
    prior: Prior | None = None
    """The prior of the final solve (intrinsics and tolerances), and its scale [residual
    units]: ``prior_scale``."""
    prior_scale: float = 1.0
    pose_noise: object = None
    """Each pose's own error (:class:`pincal.identify.pose_noise.PoseNoise`), set by the
    pipeline."""
    held_intrinsics: tuple | None = None
    """(A (F, 9), C_k (9, 9)) when the fit held intrinsics of known covariance C_k: the free
    parameters follow a change dk of them by -A dk (:func:`pincal.identify.models.
    intrinsics_sensitivity`), and ``covariance`` holds A C_k A^T; set by the pipeline."""

    def data_share(self) -> np.ndarray:
        """Per free parameter, the share of its posterior precision the data give: 1 - its
        posterior variance over its prior's (1 without a prior; 0: bounded only by its
        tolerance)."""
        var = np.maximum(np.diag(self.covariance), 0.0)
        if self.prior_widths is None:
            return np.ones(len(self.free))
        w2 = np.asarray(self.prior_widths, float)[self.free] ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.where(np.isfinite(w2), 1.0 - var / w2, 1.0)
        return np.clip(share, 0.0, 1.0)


WEAK_GAIN = 2.0
"""The weak directions are freed when the structurally identifiable set fits the inliers with a
residual sigma at least this many times below the fit that held them (and below the assumed
noise): the data then see them, whatever the assumed noise said."""


def _sigma(model, clean, x, n_free: int, w) -> float:
    """Residual std of the (weighted) units of ``clean`` at x with ``n_free`` parameters."""
    m = clean.n_units * clean.group
    r = model.residuals(x, clean) * np.repeat(np.sqrt(w), clean.group)
    return float(np.sqrt((r @ r) / max(m - n_free, 1)))


def _data_noise_set(model, clean, x, s_fit, n_fit: int, structural, w, noise, opts, prior,
                    solves, start):
    """(x, sigma) of the structurally identifiable set ``structural`` solved from the fine
    stage's ``start`` on the inliers ``clean`` of the fit ``x`` (``n_fit`` free parameters,
    residual sigma ``s_fit``), when its sigma is below ``noise`` and :data:`WEAK_GAIN` times
    below ``s_fit``; else None. The solve starts from the start, not from x: a fit that held
    the weak directions has bent the others to make up for them (docs/method.md, "Measured
    reasons", says what this was measured to do)."""
    free = structural.free
    if len(free) <= n_fit:
        return None
    # the Gauss-Newton model's least residual with the structural set free, at x: when even it
    # stays WEAK_GAIN times above the assumed noise, or is not WEAK_GAIN times below the fit's,
    # no solve is needed to say no (a tracker's points at 6.5 times their stated noise: the
    # solve had cost a third of the stage; a fit already at the noise: most simulated rigs)
    if model.compressible:
        left = float(model.compressed(x, clean, free, w)[0][-1])
    else:
        r, J = model.residual_jacobian(x, clean)
        sw = np.repeat(np.sqrt(w), clean.group)
        r, Jf = r * sw, J[:, free] * sw[:, None]
        left = float(np.linalg.norm(r - Jf @ np.linalg.lstsq(Jf, r, rcond=None)[0]))
    m = clean.n_units * clean.group
    lin = left / np.sqrt(max(m - len(free), 1))
    if lin >= WEAK_GAIN * noise or lin * WEAK_GAIN >= s_fit:
        return None
    s = solve(model, clean, start, free, opts, weights=w, prior=prior,
              prior_scale=max(s_fit, 1e-12))
    solves.append(("weak directions", s.nfev, s.message))
    s_all = _sigma(model, clean, s.x, len(free), w)
    if s_all < noise and s_all * WEAK_GAIN < s_fit:
        return s.x, s_all
    return None


def _robust_stages(model, obs, subset, x, keep, free, base, rejected_images, opts, corner_ids,
                   min_images, reject, prior, history, solves):
    """The robust passes and the rejection rounds over the free set from x: (x, inlier mask,
    rejected images {index: RMS}, rejected corners)."""
    k_u = obs.group
    rejected_corners: list = []
    floor = opts.scale_floor_px if obs.in_pixels else opts.scale_floor_noise
    # the robust passes set the weights and find the outliers: a well-spread share of each
    # image's corners does that as well as all of them (rejections are judged on every unit
    # at the passes' result, and the final solve uses every inlier)
    spread = (np.ones(obs.n_units, bool) if opts.robust_units_per_image <= 0
              else spread_units(obs, opts.robust_units_per_image))
    if opts.robust:
        for _ in range(opts.irls_passes):  # IRLS with Huber's weights
            cur = subset(keep & spread)
            r = model.residuals(x, cur, with_jacobian=True)  # the solve starts from it
            scale = max(robust_sigma(r), floor)
            s = solve(model, cur, x, free, opts,
                      weights=huber_weights(r, scale, opts.huber_k, k_u) * base[keep & spread],
                      history=history, tol=opts.coarse_tol, prior=prior, prior_scale=scale)
            solves.append(("robust", s.nfev, s.message))
            x = s.x
        for _ in range(opts.reject_rounds if reject else 0):
            # with the Jacobian: when nothing is rejected the final solve starts here
            r = model.residuals(x, obs, with_jacobian=True)
            rms = per_image_rms(r, obs)
            mids = per_image_median(r, obs)
            valid = np.isfinite(mids) & ~np.isin(np.arange(obs.n_images), list(rejected_images))
            # each session's rows against its own (sessions may differ in noise)
            groups = (np.zeros(obs.n_images, int) if obs.session is None
                      else np.asarray(obs.session, int))
            thr = np.full(obs.n_images, np.inf)
            for g in np.unique(groups[valid]):
                sel = valid & (groups == g)
                med = np.median(mids[sel])
                mad = 1.4826 * np.median(np.abs(mids[sel] - med))
                thr[groups == g] = max(med + opts.image_k * mad, opts.image_floor * med,
                                       opts.image_floor_px if obs.in_pixels else 0.0)
            bad_imgs = [int(i) for i in np.flatnonzero(valid & (mids > thr))]
            if valid.sum() - len(bad_imgs) < min_images:
                bad_imgs = []
            for i in bad_imgs:
                rejected_images[i] = float(rms[i])
            new_keep = ~np.isin(obs.image_index, list(rejected_images))
            sig = robust_sigma(r.reshape(-1, k_u)[new_keep].ravel())
            dist = np.linalg.norm(r.reshape(-1, k_u), axis=1)
            bad_c = new_keep & (dist > opts.corner_k * max(sig, opts.corner_sigma_floor)
                                * np.sqrt(k_u))
            new_keep &= ~bad_c
            rejected_corners = [(int(obs.image_index[k]),
                                 int(corner_ids[k]) if corner_ids is not None else int(k),
                                 float(dist[k])) for k in np.flatnonzero(bad_c)]
            if np.array_equal(new_keep, keep):
                break
            keep = new_keep
            if not bad_imgs:
                # single corners only: Huber's weights had already tempered them, and the
                # test at this x would find the same ones again; the final solve moves x
                break
            cur = subset(keep & spread)
            rr = model.residuals(x, cur, with_jacobian=True)
            s = solve(model, cur, x, free, opts,
                      weights=(huber_weights(rr, max(sig, floor), opts.huber_k, k_u)
                               * base[keep & spread]),
                      history=history, tol=opts.coarse_tol, prior=prior,
                      prior_scale=max(sig, floor))
            solves.append(("robust", s.nfev, s.message))
            x = s.x
    return x, keep, rejected_images, rejected_corners


def _prior_stds(widths, earlier: Prior | None, size: int) -> np.ndarray:
    """Per parameter, its prior's 1-sigma width: the tolerance's, or the earlier calibration's
    marginal std where it covers it (inf: no prior)."""
    out = np.full(size, np.inf) if widths is None else np.array(widths, float)
    if earlier is not None:
        out[earlier.cols] = np.sqrt(np.diag(earlier.covariance()))
    return out


def _bounded_words(ident: Identifiability, pm, bounded, widths) -> Identifiability:
    """The analysis' sentences for what the data cannot see, once it is estimated with its
    tolerance prior rather than held: 'bounded only by its tolerance (1 sigma ...)'."""
    from dataclasses import replace as dc_replace

    words = dict(ident.explanations)
    for i in bounded:
        name = pm.names[int(i)]
        if name not in words:
            continue
        label = pm.describe(int(i))[1]
        w = widths[int(i)] if widths is not None else np.inf
        if not np.isfinite(w):
            words[name] = words[name].replace("; kept at its start value", "") + (
                "; bounded by the earlier calibration's posterior (--prior)")
            continue
        width = (f"{w * 1e3:.3g} mrad" if label.startswith("r") else f"{w * 1e3:.3g} mm"
                 if pm.describe(int(i))[0].kind == "joint" else f"{w:.3g}")
        text = words[name].replace("; kept at its start value", "")
        words[name] = f"{text}; bounded only by its tolerance ({width}, 1 sigma)"
    return dc_replace(ident, explanations=words)


def fine_fit(model: ChainModel, obs: CornerObservations, x0: np.ndarray, opts: FitOptions,
             corner_ids: np.ndarray | None = None, candidates: np.ndarray | None = None,
             min_images: int = 3, exclude_images=(), reject: bool = True,
             weights: np.ndarray | None = None, coarse: bool = False,
             prior: Prior | None = None, tolerance: np.ndarray | None = None,
             earlier: Prior | None = None) -> FineResult:
    """The fine stage: identifiable set, robust solve, rejections, final solve, covariance.

    ``exclude_images`` (observation image indices) are left out from the start; ``reject``
    turns the search for bad images and corners on (off for residuals that are model error
    rather than noise; the classic model has its own :func:`fit_placements`). ``weights``
    (per corner) weigh the squared residuals throughout (detection quality). ``coarse``: the
    final solve stops at ``coarse_tol`` too (a reference fit, not the calibration). ``prior``
    (:class:`Prior`) joins every solve at the current robust sigma of the residuals, the
    identifiability analysis at ``identify_noise_px`` and the covariance at the final sigma.

    The directions judged too weak at the assumed noise are then judged at the data's own
    noise: that of the structurally identifiable set when it fits the inliers below the assumed
    noise and at least :data:`WEAK_GAIN` times below the fit's (:func:`_data_noise_set`), else
    the fit's residual sigma when it is below the assumed noise. The analysis is repeated
    at that sigma, and when it keeps more, the fit goes on from there with them (the robust
    stages again when the narrower set had rejected rows).

    ``tolerance`` (per parameter of the map, its prior's 1-sigma width, inf for none:
    :func:`pincal.identify.tolerances.prior_widths`): every candidate with a width is estimated,
    the identifiable set's and the rest alike, with the prior N(0, width^2) joined to
    ``prior`` in every solve and in the covariance (the maximum a posteriori estimate and its
    posterior). The identifiability analysis is still made on the data alone, and says what
    the data cannot see (what is then bounded only by its tolerance). ``earlier`` (an earlier
    calibration's posterior, ``--prior``) takes the place of the tolerance on the parameters
    it covers.
    """
    base = np.ones(obs.n_units) if weights is None else np.asarray(weights, float)
    pm = model.parameters
    axes = {c.name: c.axis for c in model.kinematics.chain}
    history: list = []
    solves: list = []
    x = np.array(x0, float)
    excluded = {int(i): float("nan") for i in exclude_images}
    keep0 = ~np.isin(obs.image_index, list(excluded))
    subsets: dict = {}

    def subset(mask):  # one object per selection: the model keeps its last evaluation by object
        if mask.all():
            return obs
        k = np.packbits(mask).tobytes()
        if k not in subsets:
            subsets[k] = obs.subset(mask)
        return subsets[k]

    noise = opts.identify_noise_px if obs.in_pixels else 1.0
    # chain joints that barely move in the data: their placement is not a candidate
    travel = np.ptp(np.asarray(obs.joint_values, float), axis=0) if obs.n_images else None
    still = [k for k in range(model.kinematics.n) if travel is not None
             and travel[k] < opts.still_joint]
    cand = np.arange(pm.size) if candidates is None else np.asarray(candidates, int)
    for k in still:
        name = model.kinematics.joint_names[k]
        if name in pm.joint_names and pm.block(name).kind in ("joint", "dh"):
            b = pm.block(name)
            cand = np.setdiff1d(cand, np.arange(b.start, b.start + b.size))
    precision = useful_precision(pm, opts.max_param_std_mm, opts.max_param_std_mrad)

    R_data = model.information_factor(x, subset(keep0))  # R^T R = J^T J at the start

    def information(at_noise):  # and the prior's rows at that noise
        if prior is None:
            return R_data
        # what the prior knows, in the analysis' units
        return np.linalg.qr(np.vstack([R_data, prior.rows(x0, np.arange(pm.size),
                                                          at_noise)[1]]), mode="r")

    held = [i for k in still for i in range(pm.size)
            if pm.describe(i)[0].name == model.kinematics.joint_names[k]]

    def identify(R, at_noise):
        ident = analyse(R, pm, cand, opts.rank_tol, axes, data=obs.data_name,
                        thresholds=opts.fix_thresholds, noise=at_noise, precision=precision,
                        unit="px" if obs.in_pixels else "of the stated noise", extra=held)
        for k in still:
            name = model.kinematics.joint_names[k]
            unit = "m" if model.kinematics.chain[k].kind == "prismatic" else "rad"
            for i in range(pm.size):
                if pm.describe(i)[0].name == name:
                    ident.explanations[pm.names[i]] = (
                        f"{name} barely moves in {obs.data_name} ({travel[k]:.2g} {unit} of "
                        f"travel, below {opts.still_joint:g}): its placement stays nominal and "
                        "the next joint's placement carries the difference")
        return ident

    R0 = information(noise)  # R0^T R0 = J^T J: the analysis at P x P
    ident = identify(R0, noise)

    widths = None if tolerance is None else np.asarray(tolerance, float)
    bounded = (np.zeros(0, int) if widths is None else
               np.array([i for i in cand if np.isfinite(widths[i])], int))
    if earlier is not None:
        bounded = np.union1d(bounded, np.intersect1d(earlier.cols, cand)).astype(int)
    if len(bounded) and prior is not None:  # the intrinsics' prior bounds them alike
        bounded = np.union1d(bounded, np.intersect1d(prior.cols, cand)).astype(int)

    def widen(free):  # the data's set and every candidate with a tolerance
        return np.union1d(np.asarray(free, int), bounded).astype(int)

    def prior_of(free):
        if not len(bounded):
            return prior
        kin = earlier
        rest = (np.zeros(0, int) if widths is None else
                np.array([i for i in bounded if np.isfinite(widths[i])], int))
        if earlier is not None:
            rest = np.setdiff1d(rest, earlier.cols)
        if len(rest):  # about the fine stage's start: its rough or given values, or nominal
            tp = Prior(rest, np.diag(1.0 / widths[rest]), np.array(x0, float)[rest])
            kin = tp if kin is None else kin.joined(tp)
        return kin if prior is None else prior.joined(kin)

    solve_prior = prior_of(None)

    def stages(free, x, keep):
        # the robust passes and the rejections on what the data see, with the intrinsics'
        # prior alone: the tolerance prior weighs at the residuals' sigma, and from a rough
        # start (a pixel) it had held a rendered SCARA's weakly seen directions near the start
        # (its fit stuck at 35x the noise, a good image rejected)
        return _robust_stages(model, obs, subset, x, keep, free, base, dict(excluded), opts,
                              corner_ids, min_images, reject, prior, history, solves)

    x, keep, rejected_images, rejected_corners = stages(ident.free, x, keep0)
    if ident.weak:
        clean = subset(keep)
        s_fit = _sigma(model, clean, x, len(ident.free), base[keep])
        # the data's own noise: that of the structural set when it fits far better (the weak
        # directions then matter), else the fit's own sigma when it is below the assumed noise
        trial = _data_noise_set(model, clean, x, s_fit, len(ident.free), identify(R0, None),
                                base[keep], noise, opts, prior, solves, np.array(x0, float))
        if trial is None and s_fit < noise:
            trial = (x, s_fit)
        if trial is not None:
            x_s, sigma_s = trial
            # judged at the start, as the first analysis (on a SCARA the weak directions are
            # the same at the start, at the fit and at the reference's solution)
            wider = identify(information(sigma_s), sigma_s)
            if len(wider.free) > len(ident.free):
                ident = wider
                x = x_s
                # what the narrower set rejected is judged again with the wider one (a set
                # held off the data may have made good rows look bad); with nothing rejected
                # the final solve starts here
                if len(rejected_images) > len(excluded) or rejected_corners:
                    x, keep, rejected_images, rejected_corners = stages(ident.free, x_s,
                                                                        keep0)
    free = widen(ident.free)
    prior = solve_prior
    if len(bounded):
        ident = _bounded_words(ident, pm, bounded, widths)
    k_u = obs.group
    clean = subset(keep)
    # the prior weighs against the residuals' own sigma, not the robust passes' floor: at
    # 0.007 px of noise (simulated corners) the 0.02 px floor had weighed it 9x too much, and
    # the intrinsics it held cost a SCARA's eye-in-hand fit 1.6x in 3-D error
    final_scale = (max(robust_sigma(model.residuals(x, clean, with_jacobian=True)), 1e-6)
                   if prior is not None else 1.0)
    s = solve(model, clean, x, free, opts, history=history,
              weights=None if weights is None else base[keep],
              tol=opts.coarse_tol if coarse else None, prior=prior, prior_scale=final_scale)
    solves.append(("final", s.nfev, s.message))
    x = s.x
    w_clean = None if weights is None else base[keep]
    if s.information is not None:  # the final solve's own: R^T R = J_F^T J_F
        Jf, rr = s.information
    elif model.compressible:  # R^T R = J_F^T J_F: the same covariance from F rows
        _, Jf, rr = model.compressed(x, clean, free, w_clean)
    else:
        r, J = model.residual_jacobian(x, clean)
        sw = np.repeat(np.sqrt(base[keep]), k_u)
        r = r * sw
        Jf = J[:, free] * sw[:, None]
        rr = float(r @ r)
    dof = max(clean.n_units * k_u - len(free), 1)
    sigma2 = rr / dof
    if prior is not None:  # sigma^2 (J^T J + sigma^2 W^T W)^-1 = (J^T J / sigma^2 + C^-1)^-1
        Jf = np.vstack([Jf, prior.rows(x, free, np.sqrt(sigma2))[1]])
    # covariance on unit columns: (A^T A)^-1 = R^-1 R^-T from A's R where A is well
    # conditioned, else a pseudo-inverted normal matrix (robust to near-rank loss)
    cn = np.linalg.norm(Jf, axis=0)
    cn[cn == 0] = 1.0
    A = Jf / cn
    R = np.linalg.qr(A, mode="r")
    d = np.abs(np.diag(R))
    if R.shape[0] == R.shape[1] and d.size and d.min() > WELL_CONDITIONED * d.max():
        Ri = solve_triangular(R, np.eye(len(d)))
        inv = Ri @ Ri.T
    else:
        inv = np.linalg.pinv(A.T @ A, rcond=opts.covariance_rcond)
    cov = sigma2 * inv / np.outer(cn, cn)
    return FineResult(x, ident, free, cov, float(np.sqrt(sigma2)),
                      {k: v for k, v in rejected_images.items() if k not in set(exclude_images)},
                      rejected_corners, history, solves, keep,
                      _prior_stds(widths, earlier, pm.size) if len(bounded) else None, prior,
                      float(np.sqrt(sigma2)))
