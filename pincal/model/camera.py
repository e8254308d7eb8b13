"""Pinhole camera with OpenCV's distortion model (k1, k2, p1, p2, k3), and its derivatives.

For a point ``P = (X, Y, Z)`` in the camera frame [m] (Z > 0 in front of the camera)::

    x = X / Z,  y = Y / Z,  r2 = x^2 + y^2
    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x'' = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y'' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x'' + cx,  v = fy y'' + cy                                    [px]

exactly as ``cv2.projectPoints`` (the tests check both values and Jacobians against it). The
intrinsics vector is ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)``: focal lengths and principal point in
px, distortion coefficients unitless. Pure numpy, vectorised over points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Intrinsics:
    """A camera's intrinsics."""

    K: np.ndarray
    """Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] [px]. Shape (3, 3)."""
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """OpenCV distortion (k1, k2, p1, p2, k3). Shape (5,)."""
    image_size: tuple[int, int] = (1920, 1080)
    """(width, height) [px]."""

    def vector(self) -> np.ndarray:
        """(fx, fy, cx, cy, k1, k2, p1, p2, k3)."""
        K = np.asarray(self.K, dtype=float)
        return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
                               np.asarray(self.dist, dtype=float).ravel()[:5]])

    def scaled(self, s: float) -> Intrinsics:
        """The same lens on a sensor of ``s`` times the pixels along each axis (the image
        ``s`` times as wide and high): fx and fy times s, and the principal point where the
        pixel centres put it, c' = s (c + 0.5) - 0.5 (pixel (u, v) is centred at (u, v)); the
        distortion, a function of normalised coordinates, unchanged."""
        if s == 1.0:
            return self
        K = np.asarray(self.K, float).copy()
        K[0, 0] *= s
        K[1, 1] *= s
        K[:2, 2] = s * (K[:2, 2] + 0.5) - 0.5
        w, h = self.image_size
        return Intrinsics(K, np.asarray(self.dist, float).copy(),
                          (int(round(w * s)), int(round(h * s))))

    @classmethod
    def from_vector(cls, v: np.ndarray, image_size: tuple[int, int]) -> Intrinsics:
        v = np.asarray(v, dtype=float)
        K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
        return cls(K, v[4:9].copy(), tuple(int(s) for s in image_size))


def project(points: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3) [m] for intrinsics (9,)."""
    return project_with_jacobians(points, intrinsics, jacobians=False)[0]


def distort(x: np.ndarray, y: np.ndarray, dist: np.ndarray, jacobian: bool = True):
    """Distorted normalised coordinates (x'', y'') of normalised (x, y), and if asked the 2x2
    derivative d(x'', y'')/d(x, y) as four arrays (dxd_dx, dxd_dy, dyd_dx, dyd_dy)."""
    k1, k2, p1, p2, k3 = np.asarray(dist, dtype=float)[:5]
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
    yd = y * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
    if not jacobian:
        return xd, yd, None
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    jac = (radial + 2.0 * x2 * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
           2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
           2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y,
           radial + 2.0 * y2 * dradial + 6.0 * p1 * y + 2.0 * p2 * x)
    return xd, yd, jac


def project_with_jacobians(points: np.ndarray, intrinsics: np.ndarray, jacobians: bool = True,
                           with_intrinsics: bool = True):
    """Pixels (N, 2), d(u, v)/d(X, Y, Z) (N, 2, 3) [px/m] and d(u, v)/d(intrinsics) (N, 2, 9)
    (None unless ``with_intrinsics``)."""
    P = np.asarray(points, dtype=float)
    intr = np.asarray(intrinsics, dtype=float)
    fx, fy, cx, cy = intr[:4]
    X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
    iz = 1.0 / Z
    x, y = X * iz, Y * iz
    xd, yd, jac = distort(x, y, intr[4:9], jacobian=jacobians)
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
    if not jacobians:
        return uv, None, None
    dxd_dx, dxd_dy, dyd_dx, dyd_dy = jac
    n = P.shape[0]
    # d(u,v)/d(X,Y,Z) = diag(fx, fy) . d(x'', y'')/d(x, y) . d(x, y)/d(X, Y, Z), with
    # d(x, y)/d(X, Y, Z) = [[1, 0, -x], [0, 1, -y]] / Z: written out per element (a batched
    # product of 2x2 and 2x3 matrices costs more than the arithmetic)
    d_point = np.empty((n, 2, 3))
    a, b = fx * iz * dxd_dx, fx * iz * dxd_dy
    c, d = fy * iz * dyd_dx, fy * iz * dyd_dy
    d_point[:, 0, 0], d_point[:, 0, 1], d_point[:, 0, 2] = a, b, -(a * x + b * y)
    d_point[:, 1, 0], d_point[:, 1, 1], d_point[:, 1, 2] = c, d, -(c * x + d * y)
    if not with_intrinsics:
        return uv, d_point, None
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    d_intr = np.zeros((n, 2, 9))
    d_intr[:, 0, 0] = xd
    d_intr[:, 1, 1] = yd
    d_intr[:, 0, 2] = 1.0
    d_intr[:, 1, 3] = 1.0
    for col, (gx, gy) in zip(
        (4, 5, 8, 6, 7),
        ((x * r2, y * r2), (x * r2 * r2, y * r2 * r2), (x * r2 ** 3, y * r2 ** 3),
         (2.0 * xy, r2 + 2.0 * y2), (r2 + 2.0 * x2, 2.0 * xy)),
        strict=True,
    ):
        d_intr[:, 0, col] = fx * gx
        d_intr[:, 1, col] = fy * gy
    return uv, d_point, d_intr


def _sum_into(out, s, dr, rad, u, cu, v, cv, t) -> None:
    """out = 2 s dr (+ rad) + cu u + cv v in place, added in that order (t: scratch)."""
    np.multiply(s, 2.0, out=out)
    out *= dr
    if rad is not None:
        out += rad
    np.multiply(u, cu, out=t)
    out += t
    np.multiply(v, cv, out=t)
    out += t


def undistort(u: np.ndarray, v: np.ndarray, intrinsics: np.ndarray, iterations: int = 6):
    """Normalised undistorted (x, y) of pixels (u, v): Newton's method on :func:`distort`,
    started from the undistorted pinhole guess; converges quadratically for mild lenses.

    Each step is :func:`distort` and its 2x2 derivative written out in place, the same
    floating-point operations in the same order (the same bits), on nine scratch arrays
    instead of some thirty temporaries: the renderer's table of a 1920 x 1080 camera (2.1 M
    pixels) in 1.2 s where the temporaries took 2.0 s."""
    intr = np.asarray(intrinsics, dtype=float)
    fx, fy, cx, cy = intr[:4]
    k1, k2, p1, p2, k3 = intr[4:9]
    xt, yt = (np.asarray(u, float) - cx) / fx, (np.asarray(v, float) - cy) / fy
    x, y = xt.copy(), yt.copy()
    x2, y2, xy, r2, rad, dr, t, ex, ey, a, b, d, det = (np.empty_like(x) for _ in range(13))
    for _ in range(iterations):
        np.multiply(x, x, out=x2)
        np.multiply(y, y, out=y2)
        np.multiply(x, y, out=xy)
        np.add(x2, y2, out=r2)
        # radial = 1 + r2 (k1 + r2 (k2 + r2 k3))
        np.multiply(r2, k3, out=t)
        t += k2
        t *= r2
        t += k1
        t *= r2
        np.add(t, 1.0, out=rad)
        # ex = x radial + 2 p1 xy + p2 (r2 + 2 x2) - xt
        np.multiply(x, rad, out=ex)
        np.multiply(xy, 2.0 * p1, out=t)
        ex += t
        np.multiply(x2, 2.0, out=t)
        t += r2
        t *= p2
        ex += t
        ex -= xt
        # ey = y radial + p1 (r2 + 2 y2) + 2 p2 xy - yt
        np.multiply(y, rad, out=ey)
        np.multiply(y2, 2.0, out=t)
        t += r2
        t *= p1
        ey += t
        np.multiply(xy, 2.0 * p2, out=t)
        ey += t
        ey -= yt
        # d radial / d r2 = k1 + r2 (2 k2 + 3 k3 r2)
        np.multiply(r2, 3.0 * k3, out=dr)
        dr += 2.0 * k2
        dr *= r2
        dr += k1
        # the derivative [[a, b], [b, d]]
        _sum_into(a, x2, dr, rad, y, 2.0 * p1, x, 6.0 * p2, t)  # radial + 2 x2 dr + 2 p1 y + 6 p2 x
        _sum_into(b, xy, dr, None, x, 2.0 * p1, y, 2.0 * p2, t)  # 2 xy dr + 2 p1 x + 2 p2 y
        _sum_into(d, y2, dr, rad, y, 6.0 * p1, x, 2.0 * p2, t)  # radial + 2 y2 dr + 6 p1 y + 2 p2 x
        np.multiply(a, d, out=det)
        np.multiply(b, b, out=t)
        det -= t
        # x -= (d ex - b ey) / det, y -= (a ey - b ex) / det
        np.multiply(d, ex, out=t)
        np.multiply(b, ey, out=dr)
        t -= dr
        t /= det
        np.multiply(a, ey, out=rad)
        np.multiply(b, ex, out=dr)
        rad -= dr
        rad /= det
        x -= t
        y -= rad
    return x, y
