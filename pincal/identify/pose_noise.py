"""Each pose's own error: the part of the residual that one observation row shares.

Besides its corners' (points', axes') independent noise, every row carries an error of its own:
the robot's repeatability, its joint readings, what no model term holds. For images it is a
rigid error d_i of the row's sensor_T_target (a camera-frame twist, [m, rad]) seen through all
its corners at once: r_i = B_i d_i + e_i, e_i ~ N(0, s^2 I) the corner noise (B_i the
residual's derivative by that twist, :meth:`pincal.model.predict.ChainModel.twist_rows`).
Variance components:

    B_i = Q_i R_i,  u_i = Q_i^T r_i,   s_i^2 = |r_i - Q_i u_i|^2 / (k_i - 6),
    s^2 = sum_i |r_i - Q_i u_i|^2 / sum_i (k_i - 6),
    S = c argmin_S sum_i |R_i S R_i^T - (u_i u_i^T - s_i^2 I)|^2,     S >= 0,

(each image's noise level its own, s_i^2: they differ with the view, :func:`pose_error_present`;
u_i, the residual's part in the pose's subspace, has covariance R_i S R_i^T + s_i^2 I; a first
version inverted B_i^T B_i per image, and a board's turn about its own centre, which pixels see
only at second order, filled S with noise: 30 px of pose error on IC's real images whose
residual is 1.8 px), with c = m / (m - p) the degrees of freedom the fit took (m the pose
coordinates, 6 per row, p the effective number of parameters: the sum of their data shares).
For measured poses and points each row's residual *is* its pose's error (the sensor's noise
included, which a new measurement there shows too): the per-point covariance is c times the
mean of the residuals' outer products, [m^2].

What a new pose will show at the target point (the board's centre, the target frame's origin,
the markers): the point's displacement A_i d_i, A_i = [I, -[p_i]x] with p_i the point in the
sensor frame, in the robot's root frame (eye-to-hand: rotated by camera_T_base; a sensor on the
robot: in its own frame, whose turn the radial figures do not see).

:func:`sandwich` gives the covariance of the fit's estimate when each image carries such an
error. The fit weighs every corner alike, so its error is the sandwich
H^-1 (sum_i J_i^T V_i J_i + sigma^4 Lambda) H^-1, H = J^T J + sigma^2 Lambda (Lambda the
prior's precision, sigma its scale), V_i = B_i S B_i^T + s^2 I: sigma^2 H^-1, the posterior,
when S = 0 and s = sigma; never below it. (The information of rows weighed by V_i^-1, the
posterior of a fit that weighed them so, is smaller: on a simulated hand-eye rig with its
robot's pose error it left the camera's placement 5.6 of its std from the truth.)
"""

from __future__ import annotations

import numpy as np

from ..model.noise import PoseNoise

POSE_TEST_SIGMA = 3.0
"""The pose error is counted when the residuals' part in the images' pose subspaces exceeds the
corner noise's by this many standard deviations of a chi-square (module docstring)."""


def _skew(p: np.ndarray) -> np.ndarray:
    x, y, z = p
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def estimate(model, obs, fine, kind: str, centre=None, mount=None, detection=None
             ) -> PoseNoise:
    """:class:`PoseNoise` of a fit (:class:`pincal.identify.fine.FineResult`) on its inliers.
    ``centre``: the board's centre in its frame [m] (images); ``mount``: the fit's
    :class:`pincal.model.placement.Mount` (None: a tree); ``detection`` (rows,) [px^2] each
    row's mean of detection's predicted corner variance (:func:`by_detection`), NaN where
    detection gave none."""
    clean = obs.subset(fine.inliers) if not np.all(fine.inliers) else obs
    p_eff = float(np.sum(fine.data_share()))
    idx = np.asarray(clean.image_index)
    rows = np.unique(idx)
    if kind != "images":
        r = model.residuals(fine.x, clean).reshape(-1, clean.group)
        if hasattr(clean, "physical"):  # poses: each row's own scale taken off
            e = clean.physical(r)[:, :3]
        else:
            e = r[:, :3] * float(obs.position_std or 1.0)  # [m], in the sensor frame
        m = r.size
        c = m / max(m - p_eff, 1.0)
        C = c * (e.T @ e) / max(len(e), 1)
        return PoseNoise(_to_root(C, model, fine.x, mount), _frame(mount), None, 0.0, 0.0, c)
    ru, B = model.twist_rows(fine.x, clean)
    # each image's residual in its pose subspace: B_i = Q_i R_i, u_i = Q_i^T r_i, whose
    # covariance is R_i S R_i^T + s^2 I (the pose's error seen as the pixels see it)
    A = np.zeros((36, 36))
    bvec = np.zeros(36)
    us, Rs, left, dof = [], [], 0.0, 0
    each = []  # per image: (what its pose's twist leaves, its degrees of freedom)
    kept = []  # the rows of ``each``
    for i in rows:
        sel = idx == i
        Bi = B[sel].reshape(-1, 6)
        ri = ru[sel].reshape(-1)
        if Bi.shape[0] < 7:
            continue
        Qi, Ri = np.linalg.qr(Bi)
        ui = Qi.T @ ri
        us.append(ui)
        Rs.append(Ri)
        left_i = float(ri @ ri - ui @ ui)
        left += left_i
        dof += len(ri) - 6
        each.append((left_i, len(ri) - 6))
        kept.append(i)
    s2 = left / max(dof, 1)
    each = np.array(each, float).reshape(-1, 2)
    spread = image_spread(each, s2)
    det = (0.0, 0.0) if detection is None else by_detection(
        each, np.asarray(detection, float)[np.asarray(kept, int)])
    n = len(us)
    m = 6 * n
    c = m / max(m - p_eff, 1.0)
    own = np.maximum(each[:, 0] / np.maximum(each[:, 1], 1.0), 1e-300)  # each image's s_i^2
    present = pose_error_present(np.array([float(u @ u) for u in us]), each[:, 0], each[:, 1])
    if not present:
        S = np.zeros((6, 6))
    else:
        for ui, Ri, v in zip(us, Rs, own, strict=True):
            K = np.kron(Ri, Ri)
            A += K.T @ K
            bvec += K.T @ (np.outer(ui, ui) - v * np.eye(6)).ravel()
        # the least-squares S of sum_i |R_i S R_i^T - (u_i u_i^T - s_i^2 I)|^2; a direction no
        # image's pixels see (a board turned about its own centre, seen at second order) is
        # left at zero rather than filled with amplified noise
        vec = np.linalg.lstsq(A, bvec, rcond=1e-10)[0]
        S = vec.reshape(6, 6)
        w, V = np.linalg.eigh(0.5 * (S + S.T))
        S = c * (V * np.maximum(w, 0.0)) @ V.T
    px = []
    # the target point in the sensor frame per row, and the pose part in pixels per corner
    T = model.sensor_T_target(fine.x, clean.joint_values,
                              None if clean.session is None else np.asarray(clean.session),
                              None if getattr(clean, "target", None) is None
                              else np.asarray(clean.target))
    ctr = np.zeros(3) if centre is None else np.asarray(centre, float)
    if ctr.ndim == 2:  # a tree: each row's target's board centre
        ctr = ctr[np.asarray(clean.target, int)]
        P = np.einsum("nij,nj->ni", T[:, :3, :3], ctr) + T[:, :3, 3]
    else:
        P = T[:, :3, :3] @ ctr + T[:, :3, 3]
    C = np.zeros((3, 3))
    for i in rows:  # images keep their indices in a subset
        A = np.hstack([np.eye(3), -_skew(P[i])])
        C += A @ S @ A.T
        sel = idx == i
        Bi = B[sel].reshape(-1, 6)
        px.append(float(np.sqrt(np.trace(Bi @ S @ Bi.T) / max(np.sum(sel), 1))))
    C /= max(len(rows), 1)
    return PoseNoise(_to_root(C, model, fine.x, mount), _frame(mount), S,
                     float(np.sqrt(s2)), float(np.mean(px)) if px else 0.0, c, spread, *det)


def pose_error_present(u2: np.ndarray, left: np.ndarray, dof: np.ndarray) -> bool:
    """Whether the images carry a pose error at all, beside their corners' noise: u2 (n,) each
    image's |u_i|^2 (its residual's part in its pose subspace, 6 coordinates), left and dof
    (n,) what the pose's twist leaves of its residual and its degrees of freedom. Each image is
    judged against its own noise level s_i^2 = left_i / dof_i, so |u_i|^2 / s_i^2 is
    6 F(6, f_i) when it carries none, of mean 6 f / (f - 2) and variance
    12 f^2 (f + 4) / ((f - 2)^2 (f - 4)); the error is counted when their sum exceeds its mean
    by :data:`POSE_TEST_SIGMA` standard deviations (below, the estimate of S from noise alone
    is a positive bias: on a rendered SCARA with no pose error it had put a camera's placement
    at 66 mm std). Against one common s^2 the sum's spread grows with that of the images'
    levels (distance, tilt, blur; by about sqrt(1 + cv^2), cv their relative std), and renders
    that have no pose error passed for having one: on a camera on an arm seeing a
    board on a positioner (benchmarks/tree.py cell8, seed 1) the predicted error at the
    held-out poses was 0.035 mm where they showed 0.010 (0.012 judged so); on a Baxter whose
    images' noise variances spread by 214%, 0.102 mm against 0.026 (0.082)."""
    if len(u2) < 2:
        return False
    f = np.maximum(np.asarray(dof, float), 5.0)
    own = np.maximum(np.asarray(left, float) / f, 1e-300)
    chi = float(np.sum(np.asarray(u2, float) / own))
    mean = float(np.sum(6 * f / (f - 2)))
    var = float(np.sum(12 * f ** 2 * (f + 4) / ((f - 2) ** 2 * (f - 4))))
    return chi - mean > POSE_TEST_SIGMA * np.sqrt(var)


def image_spread(each: np.ndarray, s2: float) -> float:
    """The relative std of the images' corner-noise variances about s2 beyond a
    chi-square's spread: with v_i = left_i / f_i each image's own variance (left_i what its
    pose's twist leaves of its residual, f_i its degrees of freedom), Var(v_i) = 2 s^4 / f_i
    when every image has the noise s^2, so the spread is
    sqrt(max(var(v_i) - mean(2 s^4 / f_i), 0)) / s^2 (0 below three images). A new image's
    noise variance is then s^2 times a draw of that spread (:func:`pincal.identify.accuracy.
    image_error`): on simulated hand-eye rigs its RMS had stayed within the 95% value of a
    common s^2 for 67-80% of the held-out images."""
    if len(each) < 3 or s2 <= 0:
        return 0.0
    v = each[:, 0] / np.maximum(each[:, 1], 1.0)
    excess = float(np.var(v)) - float(np.mean(2 * s2 ** 2 / np.maximum(each[:, 1], 1.0)))
    return float(np.sqrt(max(excess, 0.0)) / s2)


def by_detection(each: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """(D [px^2], sigma [px]): the images' noise as detection's own fit of each corner
    foretells it. ``each`` (n, 2) per image what its pose's twist leaves of its residual and
    its degrees of freedom f_i, ``d`` (n,) its corners' mean predicted variance [px^2] (the
    square of detection's ``pixel_std``). With D = sum f_i d_i / sum f_i and rho_i = d_i / D,
    each image's noise variance is taken as sigma^2 rho_i:

        sigma^2 = sum_i (left_i / rho_i) / sum_i f_i.

    An image a fit never saw then has the noise sigma^2 d / D, its d from its own pixels
    (:func:`pincal.identify.accuracy.image_error`). Detection's std follows the view (a board
    far off or steeply turned is measured worse): on the demo's 68 sweep images the error
    against the truth was 1.02x the std detection predicted, on its 20 held-out random poses
    1.29x, whose predicted std was 10% above the sweeps'. (0, 0) when an image has no finite
    positive d."""
    d = np.asarray(d, float)
    if len(d) < 3 or not np.all(np.isfinite(d)) or np.any(d <= 0):
        return 0.0, 0.0
    f = np.maximum(each[:, 1], 1.0)
    D = float(np.sum(f * d) / np.sum(f))
    return D, float(np.sqrt(np.sum(each[:, 0] / (d / D)) / np.sum(f)))


def _frame(mount) -> str:
    return "root" if mount is not None and not mount.in_hand else "sensor"


def _to_root(C: np.ndarray, model, x, mount) -> np.ndarray:
    """A sensor-frame covariance in the root frame for a fixed sensor (eye-to-hand: the
    rotation of camera_T_base, the last session's), else as it is."""
    if mount is None or mount.in_hand:
        return C
    S = np.asarray(model.state(x)[1], float)
    S = S[-1] if S.ndim == 3 else S
    R = S[:3, :3].T
    return R @ C @ R.T


def sandwich(model, obs, fine, noise: PoseNoise, prior=None, prior_scale: float = 1.0
             ) -> np.ndarray:
    """The covariance of the fit's estimate when each image carries its own error (module
    docstring): the fit weighed every corner alike (H = J^T J + sigma^2 Lambda, the prior's
    rows at the fit's sigma), so its error is H^-1 (sum_i J_i^T V_i J_i + sigma^4 Lambda) H^-1
    with V_i = B_i S B_i^T + s^2 I; never below the fit's own covariance in any direction."""
    clean = obs.subset(fine.inliers) if not np.all(fine.inliers) else obs
    _, J = model.residual_jacobian(fine.x, clean)
    _, B = model.twist_rows(fine.x, clean)
    free = np.asarray(fine.free, int)
    Jf = J[:, free]
    k = clean.group
    idx = np.asarray(clean.image_index)
    S = noise.twist_cov if noise.twist_cov is not None else np.zeros((6, 6))
    s2 = noise.unit_sigma ** 2
    H = Jf.T @ Jf
    meat = s2 * H
    for i in np.unique(idx):
        sel = np.repeat(idx == i, k)
        C = Jf[sel].T @ B[idx == i].reshape(-1, 6)
        meat += C @ S @ C.T
    if prior is not None:
        Lam = prior.precision(model.parameters.size)[np.ix_(free, free)]
        sig2 = prior_scale ** 2
        H = H + sig2 * Lam
        meat = meat + sig2 * sig2 * Lam
    cn = np.sqrt(np.maximum(np.diag(H), 0.0))
    cn[cn == 0] = 1.0
    Hi = np.linalg.pinv(H / np.outer(cn, cn), rcond=1e-12, hermitian=True) / np.outer(cn, cn)
    return never_below(Hi @ meat @ Hi, fine.covariance)


NULL_FLOOR = 1e-14
"""A covariance's eigenvalues below this share of its largest count as that share in
:func:`never_below` (its null directions and their roundoff: a fit's covariance from a
pseudo-inverse, or with the held intrinsics' part added, has eigenvalues of -3e-15)."""


def never_below(cov: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``cov`` raised to at least ``base`` in every direction: with base = L L^T, the
    eigenvalues of L^-1 cov L^-T raised to at least 1. L comes from base's eigenvectors, its
    eigenvalues floored at :data:`NULL_FLOOR` of the largest: a Cholesky factor fails on the
    roundoff of base's null directions, and falling back to ``cov`` alone had dropped what
    base held and cov does not (a SCARA's held intrinsics' share: its hand camera's
    predicted error 4.9x too small)."""
    b = 0.5 * (base + base.T)
    w, V = np.linalg.eigh(b)
    w = np.maximum(w, NULL_FLOOR * max(float(w.max()), 0.0))
    if not np.all(w > 0):
        return cov
    L = V * np.sqrt(w)
    Li = (V / np.sqrt(w)).T
    ww, VV = np.linalg.eigh(Li @ cov @ Li.T)
    return L @ (VV * np.maximum(ww, 1.0)) @ VV.T @ L.T


def pose_error_covariance(model, obs, fine) -> np.ndarray:
    """The covariance of the free parameters when each image carries a rigid error of its
    own besides its corners' noise: per image, residuals r_i = B_i d_i + e_i with d_i a twist
    of the image's sensor_T_target (B_i its derivative, :meth:`ChainModel.twist_rows`) of
    covariance S and e_i of variance s^2; S = mean d_i d_i^T with d_i the least-squares twist
    of each image's residuals, s^2 what those twists leave. The least squares' covariance is
    then (J^T J)^-1 (sum_i J_i^T (B_i S B_i^T + s^2 I) J_i) (J^T J)^-1.

    For a fit whose kinematics are held the residual is the robot's own pose error, one per
    image: sigma^2 (J^T J)^-1 counts each image's corners as independent and gives stds about
    sqrt(corners per image) times too small. Never below the classical covariance."""
    clean = obs.subset(fine.inliers) if not np.all(fine.inliers) else obs
    r, J = model.residual_jacobian(fine.x, clean)
    ru, B = model.twist_rows(fine.x, clean)
    Jf = J[:, fine.free]
    k = clean.group
    idx = np.asarray(clean.image_index)
    images = np.unique(idx)
    twists, left, dof = [], 0.0, 0
    rows = []
    for i in images:
        m = idx == i
        Bi = B[m].reshape(-1, 6)
        ri = ru[m].reshape(-1)
        d = np.linalg.lstsq(Bi, ri, rcond=None)[0]
        twists.append(d)
        left += float(np.sum((ri - Bi @ d) ** 2))
        dof += max(len(ri) - 6, 0)
        rows.append((Bi, np.repeat(m, k)))
    S = np.cov(np.array(twists).T, bias=True) if len(twists) > 1 else np.zeros((6, 6))
    s2 = left / max(dof, 1)
    meat = np.zeros((Jf.shape[1], Jf.shape[1]))
    for Bi, mi in rows:
        Ji = Jf[mi]
        C = Ji.T @ Bi
        meat += C @ S @ C.T + s2 * Ji.T @ Ji
    cn = np.linalg.norm(Jf, axis=0)
    cn[cn == 0] = 1.0
    A = Jf / cn
    bread = np.linalg.pinv(A.T @ A, rcond=1e-12) / np.outer(cn, cn)
    # never below the classical covariance, in any direction
    return never_below(bread @ meat @ bread, fine.covariance)
