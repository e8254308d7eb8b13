"""The least-squares compression of a chain model's rows, per image.

Every residual unit of an image moves with that image's camera-frame twist (B, the unit's
derivative by it) and the parameters act on the twist through Xi (6, P): the rows of an image
are B Xi. The normal equations then sum per image, J^T J = sum_i Xi_i^T (B_i^T B_i) Xi_i, and a
fit can solve on a few rows per image (the square root of B_i^T B_i, or the R of B_i's QR)
instead of every corner: the same Levenberg-Marquardt steps on 6 rows an image where there were
108. Direct parameters (the intrinsics, a tracker's marker places) act on the units
themselves, not through the twist; they are folded in as extra columns of B. These are the
helpers :class:`pincal.model.predict.ChainModel` builds its compressed rows, image factors and
chords from.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ModelError


class UnitRows(NamedTuple):
    """What a chain model's rows are (:meth:`pincal.model.predict.ChainModel._rows`): the
    residual units and, with the Jacobian, their factors."""

    r: np.ndarray
    """Residual units (M, k)."""
    B: np.ndarray | None
    """dr/d(xi) (M, k, 6): each unit by its image's camera-frame twist; None without the
    Jacobian."""
    Xi: np.ndarray | None
    """d(xi)/dx (N, 6, P_full) per image; None without the Jacobian."""
    direct: tuple | None
    """The parameters acting on the units directly, not through the twist (the intrinsics, a
    tracker's marker places): (columns (c,) or (M, c) int, values (M, k, c)), or None."""


def scaled_units(units: UnitRows, f: np.ndarray) -> UnitRows:
    """The rows with each unit's rows times f (M,)."""
    r, B, Xi, direct = units
    r = r * f[:, None]
    B = None if B is None else B * f[:, None, None]
    if direct is not None:
        direct = (direct[0], direct[1] * f[:, None, None])
    return UnitRows(r, B, Xi, direct)


def merge_direct_rows(S: np.ndarray) -> np.ndarray:
    """The rows of the image factors S (N, d, P) with the same R^T R, fewer of them: rows 6..d
    of each image's triangular factor act on the direct parameters (the intrinsics) alone, so
    the N (d - 6) of them over those few columns are replaced by the R of their QR (a QR of
    the 6 N + c rows left costs less than one of d N: 525 rows for 1290 on 86 images)."""
    N, d, P = S.shape
    if d <= 6 or N == 0:
        return S.reshape(-1, P)
    tail = S[:, 6:, :].reshape(-1, P)
    cols = np.flatnonzero(np.any(tail != 0, axis=0))
    head = S[:, :6, :].reshape(-1, P)
    if not len(cols):
        return head
    merged = np.zeros((len(cols), P))
    merged[:, cols] = np.linalg.qr(tail[:, cols], mode="r")[:len(cols)]
    return np.vstack([head, merged])


RANK_PIVOT = 1e-10
"""A compression's triangular factor with a unit-column pivot below this times the largest is
rank deficient (some free parameters unseen): its residual head is solved by least norm."""


def unit_rows(units: UnitRows, keep: np.ndarray) -> UnitRows:
    """The rows for the units ``keep`` of the observations they were computed on: the
    per-unit arrays cut, the per-image Xi as it is (a subset keeps its images' indices)."""
    r, B, Xi, direct = units
    if direct is not None:
        cols, vals = direct
        direct = (cols if cols.ndim == 1 else cols[keep], vals[keep])
    return UnitRows(r[keep], None if B is None else B[keep], Xi, direct)


def cholesky_factor(H: np.ndarray, rcond: float = 1e-13) -> np.ndarray | None:
    """Upper-triangular R with R^T R = H (symmetric, F x F), factored on unit columns (the
    columns mix metres, radians and pixels); None when H is not numerically positive definite
    (a smallest pivot below ``rcond`` of the unit diagonal), for the caller's QR."""
    d = np.sqrt(np.diag(H))
    if not np.all(d > 0):
        return None
    try:
        L = np.linalg.cholesky(H / np.outer(d, d))
    except np.linalg.LinAlgError:
        return None
    if np.min(np.diag(L)) ** 2 < rcond:
        return None
    return L.T * d


def fold_direct(B: np.ndarray, Xi: np.ndarray, direct):
    """(B, Xi) with the parameters that act directly on every unit alike (the intrinsics: the
    same c columns for every unit) folded in as c more "twist" components: B (M, k, 6 + c) =
    [dr/dxi, dr/dk] and Xi (N, 6 + c, P) = [dxi/dx; the columns' selector], so that
    B_i Xi_i is still image i's rows of the Jacobian and the per-image compression holds."""
    if direct is None:
        return B, Xi
    vals = direct_values(direct)
    c = vals.shape[2]
    E = np.zeros((Xi.shape[0], c, Xi.shape[2]))
    E[:, np.arange(c), direct_columns(direct)] = 1.0
    return np.concatenate([B, vals], axis=2), np.concatenate([Xi, E], axis=1)


def direct_values(direct) -> np.ndarray:
    """The values (M, k, c) of direct parameters that act alike on every unit (the same c
    columns of x for every unit), which the per-image compression can take."""
    cols, vals = direct
    if cols.ndim > 1 and not np.all(cols == cols[:1]):
        raise ModelError("direct parameters that differ from unit to unit cannot be folded")
    return vals


def direct_columns(direct) -> np.ndarray:
    """The c columns of x that the direct parameters of :func:`direct_values` act on."""
    cols = direct[0]
    return cols if cols.ndim == 1 else cols[0]


def selector(cols: np.ndarray, P: int, free: np.ndarray, G: np.ndarray | None) -> np.ndarray:
    """d(x[cols]) / d(x_F) (c, F): rows of the identity over the full x, through the chain
    G = d(full x)/d(x) of a reparameterisation."""
    E = np.zeros((len(cols), P))
    E[np.arange(len(cols)), cols] = 1.0
    return E @ G[:, free] if G is not None else E[:, free]


def units_per_image(obs, k: int):
    """(the images with a unit, a function laying per-unit rows U (M, k, ...) out per image
    as (n_seen, k K, -1)): zero rows pad an image with fewer units to the most of any image K,
    so that products over images stay batched (a per-unit product and a sum took 10x
    longer); no copy when every image has every unit."""
    N = obs.n_images
    counts, K, _ = obs.unit_slots
    if K * N == len(obs.image_index):
        return np.arange(N), lambda U: U.reshape(N, k * K, -1)
    seen, at = obs.seen_slots
    n = len(seen)

    def per_image(U):
        out = np.zeros((n * K,) + U.shape[1:])
        out[at] = U
        return out.reshape(n, K * k, -1)

    return seen, per_image


def image_normals(B: np.ndarray, r: np.ndarray | None, obs, D: np.ndarray | None = None,
                   normals: bool = True):
    """Per image with a unit: B_i^T B_i (d x d) (None without ``normals``), B_i^T r_i (d,)
    (None without r), the image indices, and B_i^T D_i (d x c) (None without D), from the
    units B (M, k, d), residuals r (M, k) and direct values D (M, k, c) of ``obs``."""
    seen, per_image = units_per_image(obs, B.shape[1])
    Bi = per_image(B)
    Bt = np.transpose(Bi, (0, 2, 1))
    Btr = None if r is None else (Bt @ per_image(r))[:, :, 0]
    BtD = None if D is None else Bt @ per_image(D)
    return Bt @ Bi if normals else None, Btr, seen, BtD


def free_normals(Xf: np.ndarray, seen: np.ndarray, BtB: np.ndarray | None,
                  Btr: np.ndarray | None, BtD: np.ndarray | None):
    """Over the free parameters, from the per-image products of :func:`image_normals` and
    Xi_F (N, 6, F): sum_i Xi_F,i^T B_i^T B_i Xi_F,i (F, F), sum_i Xi_F,i^T B_i^T r_i (F,) and
    sum_i Xi_F,i^T B_i^T D_i (F, c) (None for a missing input)."""
    Xs = Xf if len(seen) == Xf.shape[0] else Xf[seen]
    F = Xs.shape[2]
    Xr = Xs.reshape(-1, F)
    H = None if BtB is None else Xr.T @ (BtB @ Xs).reshape(-1, F)
    g = None if Btr is None else Xr.T @ Btr.reshape(-1)
    C = None if BtD is None else Xr.T @ BtD.reshape(-1, BtD.shape[2])
    return H, g, C


def image_qr(B: np.ndarray, obs) -> tuple[np.ndarray, np.ndarray]:
    """Per image with a unit, the upper-triangular R_i (d x d) of a QR of its units' rows B_i
    (k m_i x d; zero rows pad an image with fewer than d rows), so R_i^T R_i = B_i^T B_i
    without forming it; and the image indices."""
    k, d = B.shape[1], B.shape[2]
    seen, per_image = units_per_image(obs, k)
    Bi = per_image(B)
    if Bi.shape[1] < d:
        Bi = np.concatenate([Bi, np.zeros((len(seen), d - Bi.shape[1], d))], axis=1)
    return np.linalg.qr(Bi, mode="r"), seen


def padded(U: np.ndarray, idx: np.ndarray, slot: np.ndarray, N: int, K: int) -> np.ndarray:
    """Per-unit rows U (M, ...) laid out per image, (N, K, ...), zeros where an image has
    fewer units."""
    out = np.zeros((N, K) + U.shape[1:])
    out[idx, slot] = U
    return out


def sqrt_psd(A: np.ndarray) -> np.ndarray:
    """A factor F with F^T F = A of symmetric PSD matrices A (..., d, d): the transposed
    Cholesky factor (A = L L^T, F = L^T) when every A is positive definite (a board image with
    four corners or more, for the twist alone), else L^(1/2) V^T of A = V L V^T (a degenerate
    view). With the intrinsics folded in, :func:`image_qr` gives the factors instead."""
    try:
        return np.swapaxes(np.linalg.cholesky(A), -1, -2)
    except np.linalg.LinAlgError:
        lam, V = np.linalg.eigh(A)
        return np.sqrt(np.maximum(lam, 0.0))[..., :, None] * np.swapaxes(V, -1, -2)
