"""Sub-pixel board corners by a least-squares fit of the image itself around each corner.

``cornerSubPix`` solves for the point that the image gradients in a window point away from
(sum of g gᵀ (q - p) = 0). Noise enters that equation through the gradients on both sides, so
the estimate is far from the best the pixels allow. Against the truth on rendered rigs of the
offset arm, the Panda and the UR5 (``benchmarks/realism.py``, mean corner error), cornerSubPix
on the 1-px smoothed copy gave 0.025-0.035 px on clean renders and 0.057-0.069 px on realistic
ones (``simulate --realism``: a camera's noise, blur, light gradient, glare, JPEG, a cable);
fitting a model of the grey levels by Levenberg-Marquardt on every pixel of the window gives
0.009-0.013 px and 0.023-0.027 px (those renders point-sampled the squares, whose staircase was
part of the clean figure; with the squares averaged over each pixel: 0.006-0.009 and 0.021-0.025
px, the corners' RMS error then their predicted std). On ChArUco boards, against OpenCV's own
refinement: 0.079 -> 0.021 px.

The model of a corner seen through a blur: two straight lines through the corner c (the board's
row and column lines, straight under any perspective), the four squares between them alternately
dark and light::

    I(x) = m + A tanh(d1 / s1) tanh(d2 / s2) + b . (x - x0),   d_i = n_i . (x - c)

with n_i = (cos θ_i, sin θ_i) the normals of the two lines, s_i their edges' widths [px] (blur,
defocus, motion along one of them), m the mean grey level, A half the contrast (its sign says
which squares are light) and b a linear ramp of the light across the window (x0 the window's
centre). The pattern is point-symmetric about c, so any point-symmetric blur leaves its centre at
the corner whatever the edge profile is: tanh against the true profile costs a little precision,
no bias. Ten parameters a corner, fitted on the pixels of a disc of radius ``half`` (the pixel
(u, v) has its centre at (u, v), OpenCV's convention), all corners of an image at once
(batched normal equations). What is left of the fit (its RMS in grey levels) tells a corner that
the model does not describe: a cable, the arm's edge or a glare across it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

CENTRING_ITERATIONS = 1
"""Levenberg-Marquardt iterations before the window is centred on the fitted corner (started
at cornerSubPix's corners, the steps are about 0.1 and 0.01 px; the window's centre is kept
within 0.5 px of the nearest pixel, so the first step places it: with 1 or 2 of them the
corners' mean error against the truth agreed to 2e-5 px on the sets of ``ITERATIONS``)."""
CENTRING_HALF = 10
"""[px] Those iterations fit the disc of at most this radius: they only place the window,
within a few hundredths of a pixel, and a board close to the camera has windows of 20 px (1,400
pixels a corner against 350); the fit after them is on the whole window."""
ITERATIONS = 2
"""At most this many iterations after it. Against the truth (mean corner error on the close
boards of the eye-in-hand UR5 and Panda sets and the camera-on-the-wrist speed rig, and a far
board's Panda set): 2 and 3 iterations agree to 1e-5 px (0.02188, 0.00834, 0.00858, 0.01289
px; on realistic renders 0.0274 and 0.0223 px either way), 1 is 1% worse on the close boards
(0.02211, 0.00841, 0.00866 px); the third had run on a third of the images, 2.7 ms an image
of a close board."""
TOLERANCE_PX = 2e-3
"""[px] The iterations stop when no corner's step (taken or refused) is longer than this."""


@dataclass(frozen=True)
class Refined:
    pixels: np.ndarray
    """(M, 2) [px]: the fitted corners, the given ones where the fit failed."""
    fitted: np.ndarray
    """bool (M,): the corner's window lies inside the image (the others are given back as
    they came, ``ok`` False)."""
    ok: np.ndarray
    """bool (M,): fitted, and the fit converged inside the window to a corner of plausible
    contrast."""
    rms: np.ndarray
    """(M,) [grey levels]: RMS of the fit's residuals over the window."""
    std: np.ndarray
    """(M,) [px]: the fitted corner's predicted std, sqrt(trace) of σ² ((JᵀJ)⁻¹ over c) with σ²
    the residuals' variance (the expected distance from the truth if the noise is white and the
    model right; NaN where the fit failed)."""


def line_directions(grid: np.ndarray) -> np.ndarray:
    """(rows, cols, 2, 2): unit directions of the board's row line and column line through each
    corner of a grid (rows, cols, 2) [px], NaN for missing corners (a partial ChArUco view):
    central differences, one-sided where a neighbour is missing, NaN where both are or where
    the neighbours coincide (a degenerate grid)."""
    return unit(line_steps(grid))


def unit(d: np.ndarray) -> np.ndarray:
    """Vectors (..., 2) divided by their length, NaN where it is 0."""
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.where(n > 0, n, np.nan)


def line_steps(grid: np.ndarray) -> np.ndarray:
    """(rows, cols, 2, 2) [px]: one square's step along the board's row line and column line at
    each corner of a grid (rows, cols, 2), as :func:`line_directions` but not normalised."""
    def along(axis: int) -> np.ndarray:
        fw = np.full_like(grid, np.nan)
        bw = np.full_like(grid, np.nan)
        if axis == 1:
            fw[:, :-1], bw[:, 1:] = grid[:, 1:], grid[:, :-1]
        else:
            fw[:-1], bw[1:] = grid[1:], grid[:-1]
        d = (fw - bw) / 2.0
        d = np.where(np.isnan(d), fw - grid, d)
        return np.where(np.isnan(d), grid - bw, d)
    return np.stack([along(1), along(0)], axis=2)


def _window(half: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (ox, oy) [px] of the pixels of a disc of radius ``half``."""
    o = np.arange(-half, half + 1)
    oy, ox = np.meshgrid(o, o, indexing="ij")
    disc = ox ** 2 + oy ** 2 <= half * half
    return ox[disc].astype(float), oy[disc].astype(float)


class _Terms(NamedTuple):
    dx: np.ndarray
    dy: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    T1: np.ndarray
    T2: np.ndarray


def _terms(p: np.ndarray, X: np.ndarray, Y: np.ndarray) -> _Terms:
    """What the model and its Jacobian share at parameters p (M, 10), on pixels X, Y (M, P):
    offsets from c, the normals' cos and sin (M, 2), signed distances d_i and tanh(d_i / s_i)."""
    q = p.astype(X.dtype)
    dx = X - q[:, 0:1]
    dy = Y - q[:, 1:2]
    cos, sin = np.cos(q[:, 2:4]), np.sin(q[:, 2:4])
    d1 = cos[:, 0:1] * dx + sin[:, 0:1] * dy
    d2 = cos[:, 1:2] * dx + sin[:, 1:2] * dy
    return _Terms(dx, dy, cos, sin, d1, d2, _tanh(d1 * (1.0 / q[:, 4:5])),
                  _tanh(d2 * (1.0 / q[:, 5:6])))


def _tanh(x: np.ndarray) -> np.ndarray:
    """tanh(x) = (1 - e) / (1 + e), e = exp(-2x), x clipped to +-20 (tanh is 1 there to float
    precision): numpy's float32 exp is vectorised and its tanh is not (300 against 440 us on a
    close board's 75,000 window pixels; within 2e-7 of tanh)."""
    e = np.exp(np.clip(x, -20.0, 20.0) * x.dtype.type(-2.0))
    return (1.0 - e) / (1.0 + e)


def _predict(p: np.ndarray, t: _Terms, ramp: np.ndarray) -> np.ndarray:
    """The model's grey levels (M, P); ``ramp`` (M, P, 2) the pixels' offsets x - x0."""
    q = p.astype(ramp.dtype)
    return (q[:, 6:7] + q[:, 7:8] * t.T1 * t.T2 + q[:, 8:9] * ramp[..., 0]
            + q[:, 9:10] * ramp[..., 1])


def _jacobian(p: np.ndarray, t: _Terms, ramp: np.ndarray, sw: np.ndarray | None = None,
              out: np.ndarray | None = None, constant: bool = True) -> np.ndarray:
    """d(model)/dp as (M, 10, P) (one row of Jᵀ per parameter), each pixel's row multiplied by
    its weight's square root ``sw`` (M, P) if given, in ``out`` if given (``constant`` False:
    the rows of m and b, which do not change with p, are already there). With
    G_i = (1 - T_i²) / s_i: d/dc = -A (G1 T2 n1 + T1 G2 n2); d/dθ_i = A G_i T_j (n_i⊥ . (x - c));
    d/ds_i = -A G_i T_j d_i / s_i; d/dm = 1; d/dA = T1 T2; d/db = x - x0."""
    M, P = t.T1.shape
    J = np.empty((M, 10, P), t.T1.dtype) if out is None else out
    q = p.astype(t.T1.dtype)
    s1, s2, A = q[:, 4:5], q[:, 5:6], q[:, 7:8]
    T12 = t.T1 * t.T2
    if sw is not None:
        T12 *= sw
    AG1T2 = (A / s1) * (t.T2 if sw is None else t.T2 * sw) * (1.0 - t.T1 * t.T1)
    AT1G2 = (A / s2) * (t.T1 if sw is None else t.T1 * sw) * (1.0 - t.T2 * t.T2)
    J[:, 0] = -AG1T2 * t.cos[:, 0:1] - AT1G2 * t.cos[:, 1:2]
    J[:, 1] = -AG1T2 * t.sin[:, 0:1] - AT1G2 * t.sin[:, 1:2]
    J[:, 2] = AG1T2 * (t.cos[:, 0:1] * t.dy - t.sin[:, 0:1] * t.dx)
    J[:, 3] = AT1G2 * (t.cos[:, 1:2] * t.dy - t.sin[:, 1:2] * t.dx)
    J[:, 4] = AG1T2 * t.d1 * (-1.0 / s1)
    J[:, 5] = AT1G2 * t.d2 * (-1.0 / s2)
    J[:, 7] = T12
    if constant:
        J[:, 6] = 1.0 if sw is None else sw
        J[:, 8] = ramp[..., 0] if sw is None else ramp[..., 0] * sw
        J[:, 9] = ramp[..., 1] if sw is None else ramp[..., 1] * sw
    return J


def _solve(p: np.ndarray, I: np.ndarray, X: np.ndarray, Y: np.ndarray, ramp: np.ndarray,
           sw: np.ndarray, half: int, iterations: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt from p (M, 10) on the grey levels I (M, P) weighted by sw² (the
    window); returns p, the weighted sum of squared residuals (M,) and JᵀJ (M, 10, 10) of the
    last iteration (at p, or one step short of it)."""
    M = len(p)
    Iw = I * sw
    cur = _terms(p, X, Y)
    r = Iw - _predict(p, cur, ramp) * sw
    cost = np.einsum("mp,mp->m", r, r).astype(np.float64)
    lam = np.full(M, 1e-3)
    eye = np.eye(10)
    J = np.empty((M, 10, I.shape[1]), I.dtype)
    for k in range(iterations):
        _jacobian(p, cur, ramp, sw, J, constant=k == 0)
        JtJ = (J @ np.swapaxes(J, 1, 2)).astype(np.float64)
        Jtr = (J @ r[..., None]).astype(np.float64)
        diag = np.diagonal(JtJ, axis1=1, axis2=2)
        step = np.linalg.solve(JtJ + lam[:, None, None] * eye * diag[:, None, :] + 1e-12 * eye,
                               Jtr)[..., 0]
        q = p + step
        q[:, 4:6] = np.clip(q[:, 4:6], 0.2, float(half))
        new = _terms(q, X, Y)
        rn = Iw - _predict(q, new, ramp) * sw
        cn = np.einsum("mp,mp->m", rn, rn).astype(np.float64)
        better = cn < cost
        if better.all():
            p, r, cur = q, rn, new
        else:
            p = np.where(better[:, None], q, p)
            r = np.where(better[:, None], rn, r)
            cur = _Terms(*(np.where(better.reshape((M,) + (1,) * (a.ndim - 1)), b, a)
                           for a, b in zip(cur, new, strict=True)))
        cost = np.where(better, cn, cost)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        if np.all(np.hypot(step[:, 0], step[:, 1]) < TOLERANCE_PX):  # taken or not
            break
    return p, cost, JtJ


def _soft_disc(X: np.ndarray, Y: np.ndarray, centre: np.ndarray, half: int) -> np.ndarray:
    """sqrt of the window's weights (M, P): 1 within half - 0.5 px of the centre, 0 beyond
    half + 0.5, linear between (a disc that weighs the pixels alike on either side of a centre
    between them)."""
    d = np.hypot(X - centre[:, 0:1].astype(X.dtype), Y - centre[:, 1:2].astype(X.dtype))
    return np.sqrt(np.clip(half + 0.5 - d, 0.0, 1.0))


STRIP_MARGIN_PX = 1.5
"""[px] Pixels this close to a ChArUco marker's edge are left out of :func:`_strips` as well
(the blur carries the marker's dark into them)."""


def _strips(X: np.ndarray, Y: np.ndarray, centre: np.ndarray, inv_steps: np.ndarray,
            fraction: float) -> np.ndarray:
    """sqrt of the weights (M, P) of the pixels along a corner's two lines (a ChArUco board's
    white margins between the squares' edges and their markers): with (a, b) a pixel's offset
    from the centre in squares (``inv_steps`` (M, 2, 2): the inverse of the matrix whose columns
    are one square's steps along the row and the column line), its distance from the row line
    is |b| / |row 2 of inv_steps| [px], from the column line |a| / |row 1|. A pixel weighs 1
    within ``fraction`` of a square of either line less ``STRIP_MARGIN_PX`` and half a pixel, 0
    beyond half a pixel more, linear between (soft as the disc's rim). Point-symmetric about
    the centre, as the disc is."""
    dx = X - centre[:, 0:1].astype(X.dtype)
    dy = Y - centre[:, 1:2].astype(X.dtype)
    Ai = inv_steps.astype(X.dtype)
    per = 1.0 / np.linalg.norm(Ai, axis=2)  # (M, 2): px per square across the column, row line
    from_row = np.abs(Ai[:, 1, 0:1] * dx + Ai[:, 1, 1:2] * dy) * per[:, 1:2]
    from_col = np.abs(Ai[:, 0, 0:1] * dx + Ai[:, 0, 1:2] * dy) * per[:, 0:1]
    w_row = fraction * per[:, 1:2] - STRIP_MARGIN_PX
    w_col = fraction * per[:, 0:1] - STRIP_MARGIN_PX
    return np.sqrt(np.clip(np.maximum(w_row + 0.5 - from_row, w_col + 0.5 - from_col), 0.0, 1.0))


def refine(gray: np.ndarray, pixels: np.ndarray, directions: np.ndarray, half: int,
           iterations: int = ITERATIONS, steps: np.ndarray | None = None,
           strip: float = 0.0) -> Refined:
    """The corners ``pixels`` (M, 2) [px] of a grey image, refined by fitting the model of the
    module docstring on a disc of radius ``half`` [px] about each; ``directions`` (M, 2, 2) the
    unit directions of the two board lines through each corner (the start of θ_i; s_i starts
    at 1.5 px, m, A and b at their least-squares values given the start's shape). With
    ``steps`` (M, 2, 2) [px] (one square's step along each of the two lines) and ``strip`` > 0
    [squares], only the disc's pixels within ``strip`` of either line (less
    ``STRIP_MARGIN_PX``) are fitted (:func:`_strips`: a ChArUco board's white margins, where the
    squares' edges run but no marker reaches).

    Levenberg-Marquardt with Marquardt's diagonal scaling and a damping per corner, in float32
    (the corners agreed with float64's to 2e-4 px, at less than half the time). The disc (of at
    most ``CENTRING_HALF`` px at first) is centred on the start, then the whole disc once more
    on the fitted corner and the fit resumed: a window off centre by a fraction of a pixel
    weighs one side of the corner more, and the model, not quite the true profile, then leans
    to it (by up to 0.026 px on a test render with a hard disc about the nearest pixel; under
    0.001 px with this one).

    A corner's fit fails (``ok`` False, the given position kept) if the fitted corner moved
    more than half the window, an edge width left (0.2, half) px, the contrast fell under 4
    grey levels or the two lines came within 15° of each other; a corner whose window leaves
    the image is not fitted."""
    img = np.asarray(gray)
    H, W = img.shape[:2]
    c0 = np.asarray(pixels, np.float64)
    M = len(c0)
    if M == 0:
        return Refined(c0.copy(), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0),
                       np.zeros(0))
    reach = int(half) + 1  # the pixels gathered: the disc about any centre within 0.5 px
    ox, oy = _window(reach)
    P = len(ox)
    base = np.round(c0).astype(int)
    inside = ((base[:, 0] >= reach) & (base[:, 0] < W - reach)
              & (base[:, 1] >= reach) & (base[:, 1] < H - reach))
    bu = np.clip(base[:, 0], reach, W - reach - 1)
    bv = np.clip(base[:, 1], reach, H - reach - 1)
    dt = np.float32
    I = img[bv[:, None] + oy.astype(int)[None], bu[:, None] + ox.astype(int)[None]].astype(dt)
    X = (bu[:, None] + ox[None]).astype(dt)  # the pixels' coordinates (M, P) [px]
    Y = (bv[:, None] + oy[None]).astype(dt)
    ramp = np.stack(np.broadcast_arrays(ox[None], oy[None]), axis=-1).astype(dt)
    ramp = np.broadcast_to(ramp, (M, P, 2))

    d = np.asarray(directions, np.float64)
    p = np.zeros((M, 10))
    p[:, 0:2] = c0
    p[:, 2:4] = np.arctan2(d[..., 1], d[..., 0]) + np.pi / 2  # normals of the lines
    p[:, 4:6] = 1.5
    # the centring iterations on the disc of radius hc <= half (its pixels among those gathered)
    hc = min(int(half), CENTRING_HALF)
    near = ox ** 2 + oy ** 2 <= (hc + 1) ** 2 if hc < half else slice(None)
    Ic, Xc, Yc, rc = I[:, near], X[:, near], Y[:, near], ramp[:, near]
    inv_steps = None
    if steps is not None and strip > 0:  # (M, 2, 2): rows of the inverse of [e_row e_col]
        E = np.swapaxes(np.asarray(steps, np.float64), 1, 2)
        inv_steps = np.linalg.inv(np.where(np.isfinite(E), E, 0.0) + 1e-9 * np.eye(2))
    sw = _soft_disc(Xc, Yc, c0, hc)
    if inv_steps is not None:
        sw = sw * _strips(Xc, Yc, c0, inv_steps, strip)
    t = _terms(p, Xc, Yc)
    L = np.stack([np.ones(Ic.shape, dt), t.T1 * t.T2, rc[..., 0], rc[..., 1]],
                 axis=-1) * sw[..., None]
    LtL = (np.swapaxes(L, 1, 2) @ L).astype(np.float64) + 1e-9 * np.eye(4)
    Lty = (np.swapaxes(L, 1, 2) @ (Ic * sw)[..., None]).astype(np.float64)
    p[:, 6:10] = np.linalg.solve(LtL, Lty)[..., 0]
    p = _solve(p, Ic, Xc, Yc, rc, sw, hc, CENTRING_ITERATIONS)[0]
    # the disc once more about the fitted corner (kept where the gathered pixels hold it)
    centre = base + np.clip(p[:, 0:2] - base, -0.5, 0.5)
    sw = _soft_disc(X, Y, centre, half)
    if inv_steps is not None:
        sw = sw * _strips(X, Y, centre, inv_steps, strip)
    p, cost, JtJ = _solve(p, I, X, Y, ramp, sw, half, max(iterations, 1))
    c = p[:, 0:2]
    crossing = np.abs(np.sin(p[:, 3] - p[:, 2]))
    ok = (inside & np.all(np.isfinite(p), axis=1)
          & (np.hypot(*(c - c0).T) < half / 2.0)
          & np.all((p[:, 4:6] > 0.2) & (p[:, 4:6] < half), axis=1)
          & (np.abs(p[:, 7]) > 2.0) & (crossing > np.sin(np.radians(15.0))))
    n = np.einsum("mp,mp->m", sw, sw).astype(np.float64)
    rms = np.sqrt(cost / np.maximum(n, 1.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        # (JᵀJ)⁻¹ over c: the first two columns of the inverse of the Jacobi-scaled JᵀJ (unit
        # diagonal; the ridge keeps a degenerate window's solve finite, its std is NaN below)
        d = 1.0 / np.sqrt(np.diagonal(JtJ, axis1=1, axis2=2))
        d = np.where(np.isfinite(d), d, 0.0)
        S = JtJ * d[:, :, None] * d[:, None, :] + 1e-10 * np.eye(10)
        cov_c = (np.linalg.solve(S, np.broadcast_to(np.eye(10)[:, 0:2], (M, 10, 2)))[:, 0:2]
                 * d[:, 0:2, None] * d[:, None, 0:2])
        std = np.sqrt(cost / np.maximum(n - 10.0, 1.0) * np.trace(cov_c, axis1=1, axis2=2))
    return Refined(np.where(ok[:, None], c, c0), inside, ok, rms, np.where(ok, std, np.nan))
