"""A Gaussian prior on some parameters of a fit's vector, as rows of its least squares (the
intrinsics' calibrateCamera covariance, the robot's tolerances, an earlier calibration's
posterior)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior on some parameters of x: x[cols] ~ N(mean, C) (the parameters are
    offsets from their reference, e.g. the intrinsics from calibrateCamera's estimate, C its
    covariance; mean 0 unless given: an earlier calibration's estimate). In the least squares
    it is the rows ``s W (x[cols] - mean)`` with W^T W = C^-1 and s the corner noise [px] (the
    pixel rows count |r|^2 = s^2 |r / s|^2, so the prior weighs as the term
    |W (x[cols] - mean)|^2 of the objective |r / s|^2 + |W (x[cols] - mean)|^2)."""

    cols: np.ndarray
    """Indices in x (c,)."""
    W: np.ndarray
    """(c, c) with W^T W = C^-1."""
    mean: np.ndarray | None = None
    """(c,) the prior's centre (None: 0)."""

    @classmethod
    def from_covariance(cls, cols, C: np.ndarray, mean=None) -> Prior:
        L = np.linalg.cholesky(np.asarray(C, float))
        return cls(np.asarray(cols, int), np.linalg.inv(L),  # (L^-1)^T L^-1 = C^-1
                   None if mean is None else np.asarray(mean, float))

    @classmethod
    def from_widths(cls, cols, widths: np.ndarray) -> Prior:
        """Independent x[cols[k]] ~ N(0, widths[k]^2)."""
        return cls(np.asarray(cols, int), np.diag(1.0 / np.asarray(widths, float)))

    def centre(self) -> np.ndarray:
        return np.zeros(len(self.cols)) if self.mean is None else self.mean

    def joined(self, other: Prior | None) -> Prior:
        """This prior and another on other parameters (independent of these): one prior,
        block-diagonal W; the other's rows on parameters this one has are dropped."""
        if other is None:
            return self
        keep = ~np.isin(other.cols, self.cols)
        cols = np.r_[self.cols, other.cols[keep]]
        W = np.zeros((len(cols), len(cols)))
        c = len(self.cols)
        W[:c, :c] = self.W
        W[c:, c:] = other.W[np.ix_(keep, keep)]
        mean = (None if self.mean is None and other.mean is None
                else np.r_[self.centre(), other.centre()[keep]])
        return Prior(cols, W, mean)

    def covariance(self) -> np.ndarray:
        """C (c, c) = W^-1 W^-T."""
        Wi = np.linalg.inv(self.W)
        return Wi @ Wi.T

    def precision(self, size: int) -> np.ndarray:
        """W^T W laid out over a vector of ``size`` parameters (P, P) [1 / unit^2]."""
        out = np.zeros((size, size))
        out[np.ix_(self.cols, self.cols)] = self.W.T @ self.W
        return out

    def rows(self, x: np.ndarray, free: np.ndarray, scale: float):
        """(residual rows (c,), their Jacobian over x[free] (c, F)) at x, times ``scale``."""
        r = scale * (self.W @ (np.asarray(x, float)[self.cols] - self.centre()))
        J = np.zeros((len(self.cols), len(free)))
        free = np.asarray(free, int)
        k, j = np.nonzero(free[:, None] == self.cols[None, :])  # free[k] is cols[j]
        J[:, k] = scale * self.W[:, j]
        return r, J
