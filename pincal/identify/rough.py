"""Rough identification by axis measurement (the paper's section 2.2).

1. **Sweeps from joints.csv alone** (:func:`find_sweeps`): the home pose is, joint by joint, the
   reading most images share; an image where exactly one joint is off home belongs to that
   joint's sweep. Images where several joints moved are left to the fine stage.
2. **Board points in the camera frame** from each image's solvePnP pose.
3. **Space circles** (:func:`fit_circle`, paper Fig. 2 and Eqs. 7-10): the plane by SVD, then the
   circle in that plane, algebraic (Kasa) then geometric least squares, with the indices
   d_cp (Eq. 8), m_p (Eq. 9) and m_c (Eq. 10).
4. **One axis per joint** (:func:`measure_axis`): every board corner traces its own circle about
   the same axis. The axis direction is the mean of the corners' circle normals (each oriented so
   that the joint turns right-handedly about it, i.e. the URDF axis direction), weighted by the
   arc's radius squared; the axis passes through the mean of the circle centres projected on the
   plane normal to it. Their scatter over the corners gives the uncertainty.
5. **The rough model** (:func:`rough_model`): joint placement corrections and camera_T_base that
   put the model's joint axes at home onto the measured lines (a small least squares, weighted by
   the axes' uncertainties, with a weak prior on the corrections for what axes cannot see: slides
   along and turns about an axis). The paper takes the intersection of axes 1 and 2 as the base
   origin and the axis directions for its rotation; this does the same for any chain. The board
   mount tool_T_board is then the mean over the sweep images of
   (camera_T_base . root_T_tool(q))^-1 . camera_T_board.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..model.chain import KinematicModel, exp6, invert, jexp6, mean_transform
from ..model.geometry import kabsch, skew
from .fine import column_scale

# ------------------------------------------------------------------------------ circles


@dataclass(frozen=True)
class CircleFit:
    """A circle in space (paper Eq. 7) and its fit indices (Eqs. 8-10), in the points' units."""

    center: np.ndarray
    """Centre (3,)."""
    normal: np.ndarray
    """Unit normal of the circle's plane (3,), right-handed for the points' order."""
    radius: float
    d_cp: float
    """Distance of the centre from the fitted plane (Eq. 8): 0 up to rounding here, since the
    circle is fitted in the plane."""
    m_p: float
    """Flatness: RMS distance of the points from the plane (Eq. 9)."""
    m_c: float
    """Roundness: RMS of |p - centre| - radius (Eq. 10)."""

    @property
    def plane(self) -> np.ndarray:
        """(A, B, C, D) with A x + B y + C z + D = 0 and (A, B, C) the unit normal."""
        return np.concatenate([self.normal, [-float(self.normal @ self.center)]])


def fit_circle(points: np.ndarray) -> CircleFit:
    """Fit a space circle to points (N, 3), N >= 3, not all on one line.

    The normal is oriented so that the points, in the order given, turn right-handedly about it
    (so for points ordered by increasing joint angle it is the joint's axis direction).
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError("fit_circle needs an (N, 3) array with N >= 3")
    if not np.all(np.isfinite(P)):
        raise ValueError("fit_circle: points must be finite")
    fit = fit_circles([P])[0]
    if fit is None:
        raise ValueError("fit_circle: the points lie on a line")
    return fit


GN_ITERATIONS = 100
"""Most Gauss-Newton iterations of the geometric circle fit (they stop when the step is below
1e-15 of the radius: 4-8 on a sweep's arcs)."""


def fit_circles(tracks: list[np.ndarray]) -> list[CircleFit | None]:
    """:func:`fit_circle` of many point sets at once (None for one on a line), the sets padded
    to the longest and every step batched: a sweep's 54 corner circles in one pass.

    Per set: the plane through the centroid by SVD (the padded rows, zero after centring, leave
    its singular vectors alone); in the plane, the algebraic (Kasa) circle
    x^2 + y^2 + D x + E y + F = 0 as the start, then the geometric fit
    min sum (|p - c| - r)^2 over (c, r) by Gauss-Newton, a step halved while it raises the
    cost."""
    K = len(tracks)
    if K == 0:
        return []
    n = np.array([len(t) for t in tracks])
    N = int(n.max())
    P = np.zeros((K, N, 3))
    mask = np.zeros((K, N))
    for k, t in enumerate(tracks):
        P[k, :n[k]] = t
        mask[k, :n[k]] = 1.0
    centroid = P.sum(axis=1) / n[:, None]
    X = (P - centroid[:, None, :]) * mask[:, :, None]
    _, sv, Vt = np.linalg.svd(X, full_matrices=False)
    line = sv[:, 1] <= 1e-12 * np.maximum(sv[:, 0], 1e-300)
    e1, e2, normal = Vt[:, 0], Vt[:, 1], Vt[:, 2].copy()
    x = np.einsum("knj,kj->kn", X, e1)
    y = np.einsum("knj,kj->kn", X, e2)
    A = np.stack([x, y, mask], axis=2) * mask[:, :, None]
    b = -(x * x + y * y) * mask
    AtA = np.einsum("kni,knj->kij", A, A) + line[:, None, None] * np.eye(3)
    D, E, F = np.linalg.solve(AtA, np.einsum("kni,kn->ki", A, b)[:, :, None])[:, :, 0].T
    z = np.stack([-D / 2.0, -E / 2.0,
                  np.sqrt(np.maximum(D * D / 4.0 + E * E / 4.0 - F, 1e-300))], axis=1)

    def residual(z):
        d = np.hypot(x - z[:, :1], y - z[:, 1:2])
        return (d - z[:, 2:]) * mask, d

    r, d = residual(z)
    cost = (r * r).sum(axis=1)
    active = ~line
    for _ in range(GN_ITERATIONS):
        if not active.any():
            break
        dd = np.maximum(d, 1e-300)
        J = np.stack([(z[:, :1] - x) / dd, (z[:, 1:2] - y) / dd, -np.ones_like(x)],
                     axis=2) * mask[:, :, None]
        JtJ = np.einsum("kni,knj->kij", J, J) + (~active)[:, None, None] * np.eye(3)
        step = -np.linalg.solve(JtJ, np.einsum("kni,kn->ki", J, r)[:, :, None])[:, :, 0]
        step[~active] = 0.0
        t = np.ones(K)
        for _ in range(30):  # halve the step where it raises the cost
            z_try = z + t[:, None] * step
            r_try, d_try = residual(z_try)
            c_try = (r_try * r_try).sum(axis=1)
            worse = active & (c_try > cost * (1 + 1e-12) + 1e-300)
            if not worse.any():
                break
            t[worse] *= 0.5
        z, r, d, cost = z_try, r_try, d_try, c_try
        small = np.abs(t[:, None] * step).max(axis=1) <= 1e-15 * np.maximum(np.abs(z[:, 2]), 1.0)
        active &= ~small
    center = centroid + z[:, :1] * e1 + z[:, 1:2] * e2
    rel = (P - center[:, None, :]) * mask[:, :, None]
    both = (mask[:, :-1] * mask[:, 1:])[:, :, None]  # consecutive pairs of real points
    turn = (np.cross(rel[:, :-1], rel[:, 1:]) * both).sum(axis=1)
    nk = np.where((np.einsum("kj,kj->k", turn, normal) >= 0)[:, None], normal, -normal)
    rad = np.abs(z[:, 2])
    dist_plane = np.einsum("knj,kj->kn", rel, nk) * mask
    radial = (np.linalg.norm(rel, axis=2) - rad[:, None]) * mask
    offset = np.abs(np.einsum("kj,kj->k", center - centroid, nk))
    m_p = np.sqrt((dist_plane ** 2).sum(axis=1) / n)
    m_c = np.sqrt((radial ** 2).sum(axis=1) / n)
    return [None if line[k] else CircleFit(center[k], nk[k], float(rad[k]), float(offset[k]),
                                           float(m_p[k]), float(m_c[k])) for k in range(K)]


# ------------------------------------------------------------------------------ sweeps
@dataclass(frozen=True)
class Sweeps:
    """Images grouped by the one joint they move."""

    home: np.ndarray
    """Home joint values (n,) [rad]."""
    groups: dict
    """{chain joint index: image indices ordered by that joint's value}."""
    at_home: tuple
    """Images with every joint at home."""
    others: tuple
    """Images where several joints moved (left to the fine stage)."""


SWEEP_TOL = 2e-3
"""[rad] How far a reading may be from home and still count as home: encoder noise and a
controller's settling (the real positioner's readings scatter by 1e-3 rad about their grid)."""


def find_sweeps(joint_values: np.ndarray, tol: float = SWEEP_TOL) -> Sweeps:
    """Group images (rows of joint values (N, n) [rad]) into single-joint sweeps.

    ``tol`` [rad] is how far a reading may be from home and still count as home.
    """
    Q = np.asarray(joint_values, float)
    N, n = Q.shape
    home = np.empty(n)
    for j in range(n):
        vals = Q[:, j]
        counts = [(np.count_nonzero(np.abs(vals - v) <= tol), -k) for k, v in enumerate(vals)]
        best = max(range(N), key=lambda k: counts[k])
        home[j] = np.median(vals[np.abs(vals - vals[best]) <= tol])
    off = np.abs(Q - home) > tol
    groups: dict = {}
    at_home, others = [], []
    for i in range(N):
        moved = np.flatnonzero(off[i])
        if len(moved) == 0:
            at_home.append(i)
        elif len(moved) == 1:
            groups.setdefault(int(moved[0]), []).append(i)
        else:
            others.append(i)
    groups = {j: sorted(v, key=lambda i: Q[i, j]) for j, v in sorted(groups.items())}
    return Sweeps(home, groups, tuple(at_home), tuple(others))


# ------------------------------------------------------------------------------ axes
@dataclass(frozen=True)
class AxisEstimate:
    """One joint's axis line measured in the camera frame [m]."""

    joint: str
    point: np.ndarray
    """A point of the axis (3,) [m]: the mean of the circle centres, projected."""
    direction: np.ndarray
    """Unit direction (3,): the joint turns right-handedly about it."""
    point_std: float
    """Std of the line's position normal to it [m]."""
    direction_std: float
    """Std of the direction [rad]."""
    images: tuple
    """Image indices of the sweep."""
    angle_span: float
    """Range of the joint's values over the sweep [rad]."""
    circles: tuple = field(default=(), repr=False)
    """Every corner's CircleFit."""
    kind: str = "revolute"
    """'prismatic': a direction of travel only (no line: ``point_std`` is infinite)."""

    @property
    def m_p(self) -> float:
        """Median flatness over the corners' circles [m] (nan for a prismatic joint)."""
        return float(np.median([c.m_p for c in self.circles])) if self.circles else float("nan")

    @property
    def m_c(self) -> float:
        """Median roundness over the corners' circles [m] (nan for a prismatic joint)."""
        return float(np.median([c.m_c for c in self.circles])) if self.circles else float("nan")


def measure_axis(joint: str, tracks: dict, images: list[int], angle_span: float,
                 min_images: int = 3) -> AxisEstimate | None:
    """An axis from corner tracks {corner id: (points (N_k, 3) in sweep order)}."""
    kept = [np.asarray(pts, float) for pts in tracks.values() if len(pts) >= min_images]
    kept = [p for p in kept if np.all(np.isfinite(p))]
    fits, weights = [], []
    for pts, c in zip(kept, fit_circles(kept), strict=True):
        if c is None:  # on a line
            continue
        fits.append(c)
        weights.append(c.radius ** 2 * len(pts))
    if len(fits) < 1:
        return None
    w = np.array(weights) / np.sum(weights)
    normals = np.array([c.normal for c in fits])
    u = (w[:, None] * normals).sum(axis=0)
    u /= np.linalg.norm(u)
    centres = np.array([c.center for c in fits])
    proj = centres - np.outer(centres @ u, u)
    p_perp = (w[:, None] * proj).sum(axis=0)
    along = float(np.mean(centres @ u))
    point = p_perp + along * u
    k = len(fits)
    dir_scatter = np.sqrt(np.sum(w * np.sum((normals - u) ** 2, axis=1)))
    pos_scatter = np.sqrt(np.sum(w * np.sum((proj - p_perp) ** 2, axis=1)))
    # corners of one board share its pose errors, so the scatter is not divided by sqrt(k)
    floor_dir, floor_pos = 1e-5, 1e-5
    return AxisEstimate(joint, point, u, max(pos_scatter / np.sqrt(min(k, 4)), floor_pos),
                        max(dir_scatter / np.sqrt(min(k, 4)), floor_dir), tuple(images),
                        float(angle_span), tuple(fits))


def measure_direction(joint: str, tracks: dict, values: np.ndarray, images: list[int],
                      min_images: int = 3) -> AxisEstimate | None:
    """A prismatic joint's direction of travel from corner tracks {corner id: (N_k, 3) points in
    sweep order} and the joint's readings over the sweep ``values`` [m]: per corner the line
    p(q) = p0 + q d by least squares; the direction is the mean of the unit d (each oriented
    with increasing q, the URDF axis' sense), weighted by the corner's count of points; its std
    from their scatter (floored at 1e-5 rad, like an axis'). A travel has no position: the
    estimate's point is the corners' mean and ``point_std`` infinite."""
    values = np.asarray(values, float)
    q = values - values.mean()
    qq = float(q @ q)
    dirs, weights, means = [], [], []
    for pts in tracks.values():
        pts = np.asarray(pts, float)
        if (qq <= 0 or len(pts) < min_images or not np.all(np.isfinite(pts))
                or len(pts) != len(values)):
            continue
        d = (q @ (pts - pts.mean(axis=0))) / qq  # [m per m of reading]
        if np.linalg.norm(d) <= 0:
            continue
        dirs.append(d / np.linalg.norm(d))
        weights.append(len(pts))
        means.append(pts.mean(axis=0))
    if not dirs:
        return None
    w = np.array(weights, float) / np.sum(weights)
    D = np.array(dirs)
    u = (w[:, None] * D).sum(axis=0)
    u /= np.linalg.norm(u)
    scatter = np.sqrt(np.sum(w * np.sum((D - u) ** 2, axis=1)))
    point = (w[:, None] * np.array(means)).sum(axis=0)
    return AxisEstimate(joint, point, u, float("inf"), max(scatter / np.sqrt(min(len(D), 4)),
                                                           1e-5),
                        tuple(images), float(np.ptp(values)), (), "prismatic")


@dataclass(frozen=True)
class VirtualTarget:
    """Points fixed to a frame that stand in for board corners in the rough stage: for pose
    observations (a target frame without corners) and for eye-in-hand rigs (points fixed to the
    moving camera, seen from the fixed board)."""

    points: np.ndarray
    """(K, 3) [m] in the frame."""

    def object_points(self, ids) -> np.ndarray:
        return self.points[np.asarray(ids, dtype=int)]

    def centre(self) -> np.ndarray:
        return self.points.mean(axis=0)


CUBE = VirtualTarget(0.1 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0],
                                     [1, 0, 1], [0, 1, 1], [1, 1, 1]], float))
"""The origin and seven corners of a 0.1 m cube."""


@dataclass(frozen=True)
class PoseRecord:
    """What the rough stage needs of one observation: a pose of the moving points' frame in the
    fixed frame (``camera_T_board``) with the ids of those points, or (for tracked markers) the
    measured points themselves in the fixed frame."""

    ids: np.ndarray
    camera_T_board: np.ndarray | None = None
    points: np.ndarray | None = None


def loop_records(poses, mount: str, target=CUBE) -> list:
    """Rough-stage records from sensor_T_target poses (None where nothing was seen). Eye-to-hand:
    the target moves in the sensor frame. Eye-in-hand the sensor moves about the fixed target,
    so the records hold target_T_sensor: the axes are then measured in the target frame and
    :func:`rough_model`'s camera_T_base and tool_T_board read as target_T_base and
    tool_T_sensor."""
    ids = np.arange(len(target.points))
    out = []
    for T in poses:
        if T is None:
            out.append(None)
        else:
            T = np.asarray(T, float)
            out.append(PoseRecord(ids, invert(T) if mount == "eye-in-hand" else T))
    return out


def rough_records(obs) -> tuple[list, object]:
    """(per row a :class:`PoseRecord` or None, the moving points) of an observations record
    (:class:`pincal.observe.record.Observations`) for the rough stage: the board's corners
    moving in the camera frame (images, eye-to-hand), a cube fixed to the moving frame
    (eye-in-hand, poses) or the tracked markers themselves (points)."""
    if obs.kind == "images":
        if obs.mount == "eye-in-hand":  # the camera's points seen from the fixed board
            return loop_records([r.camera_T_board if r.found else None
                                 for r in obs.images], obs.mount), CUBE
        return [PoseRecord(r.ids, r.camera_T_board) if r.found else None
                for r in obs.images], obs.board
    if obs.kind == "poses":
        return loop_records(list(obs.table.poses), obs.mount), CUBE
    t = obs.table
    recs = []
    for i in range(obs.n_rows):
        sel = t.pose_index == i
        recs.append(PoseRecord(t.marker_index[sel], points=t.points[sel]) if sel.any()
                    else None)
    return recs, None


def _record_points(r, board) -> np.ndarray:
    if getattr(r, "points", None) is not None:
        return r.points
    return board.object_points(r.ids) @ r.camera_T_board[:3, :3].T + r.camera_T_board[:3, 3]


def corner_tracks(records, image_indices, board) -> dict:
    """{corner id: (N_k, 3) camera-frame positions [m]} over the given images, in order."""
    tracks: dict = {}
    for i in image_indices:
        r = records[i]
        pts = _record_points(r, board)
        for cid, p in zip(r.ids, pts, strict=True):
            tracks.setdefault(int(cid), []).append(p)
    return {k: np.array(v) for k, v in tracks.items()}


def measure_axes(kin: KinematicModel, sweeps: Sweeps, joint_values: np.ndarray, records, board,
                 min_images: int = 3):
    """(list of AxisEstimate or None per chain joint, list of problems in words)."""
    axes, problems = [], []
    for j, name in enumerate(kin.joint_names):
        imgs = [i for i in sweeps.groups.get(j, []) if records[i] is not None]
        if len(imgs) < min_images:
            axes.append(None)
            problems.append(f"joint '{name}': {len(imgs)} sweep image(s) with a board found; at "
                            f"least {min_images} are needed to measure its axis (it keeps its "
                            "nominal axis in the rough model)")
            continue
        span = float(np.ptp(joint_values[imgs, j]))
        if kin.chain[j].kind == "prismatic":  # a direction of travel, no circle
            # only the images that see every tracked corner line up with the readings
            tracks = corner_tracks(records, imgs, board)
            full = {c: t for c, t in tracks.items() if len(t) == len(imgs)}
            ax = measure_direction(name, full, joint_values[imgs, j], imgs, min_images)
            if ax is None:
                problems.append(f"joint '{name}': no corner was seen in every one of its "
                                f"{len(imgs)} sweep images (its travel is not measured)")
            axes.append(ax)
            continue
        ax = measure_axis(name, corner_tracks(records, imgs, board), imgs, span, min_images)
        if ax is None:
            problems.append(f"joint '{name}': no corner was seen in {min_images} sweep images")
        axes.append(ax)
    return axes, problems


# ------------------------------------------------------------------------------ rough model
@dataclass(frozen=True)
class RoughModel:
    corrections: np.ndarray
    """Joint placement corrections (n, 6) [m, rad]."""
    camera_T_base: np.ndarray
    tool_T_board: np.ndarray
    axes: tuple
    """AxisEstimate or None per chain joint."""
    sweeps: Sweeps
    problems: tuple
    axis_residuals: dict
    """Per measured joint: angle [rad] and distance [m] between the rough model's axis and the
    measured line."""


def axes_residuals(kin: KinematicModel, meas: list, home: np.ndarray, C0: np.ndarray,
                   prior: np.ndarray, z: np.ndarray, jacobian: bool = False):
    """The rough model's residuals at z = (joint corrections (6 n), camera twist c (6)) and,
    with ``jacobian``, their Jacobian (else None).

    Per measured joint j (``meas``: (j, AxisEstimate)), the model axis (p_j, u_j) at ``home``
    taken to the camera frame by C = C0 exp(c): direction residual (u_c - a)/std_a and the
    measured point's offset from the model line, r2 = (w - (w.u_c) u_c)/std_p, w = point - p_c;
    then the weak prior ``prior`` x corrections and :data:`CAMERA_PRIOR` x c.

    Jacobian: a world twist (v, w) of the root frame's joint frames moves p -> p + v + w x p and
    u -> u + w x u (:meth:`KinematicModel.joint_axes_and_placement_twists`: correction k moves
    every joint j >= k); a right twist dc of C moves C q by R_C (v + w x q), (v, w) =
    Jexp6(c) dc; and dr2 = dw - (dw.u_c + w.du_c) u_c - (w.u_c) du_c with dw = -dp_c."""
    n = kin.n
    x = z[:6 * n].reshape(n, 6)
    C = C0 @ exp6(z[6 * n:])
    Rc = C[:3, :3]
    if jacobian:
        p, u, W = kin.joint_axes_and_placement_twists(x, home)
        Jc = jexp6(z[6 * n:])
    else:
        p, u = kin.joint_axes_corrected(x, home)
    rows, J = [], []
    for j, a in meas:
        uc = Rc @ u[j]
        pc = Rc @ p[j] + C[:3, 3]
        w = a.point - pc  # the measured point's offset from the model's axis line
        # a prismatic joint's travel has a direction and no line: its point rows are zero
        rows += [(uc - a.direction) / a.direction_std, (w - (w @ uc) * uc) / a.point_std]
        if not jacobian:
            continue
        dP = Rc @ np.hstack([np.eye(3), -skew(p[j])])
        dU = Rc @ np.hstack([np.zeros((3, 3)), -skew(u[j])])
        dpc = np.zeros((3, 6 * n + 6))
        duc = np.zeros((3, 6 * n + 6))
        for k in range(j + 1):
            dpc[:, 6 * k:6 * k + 6] = dP @ W[k]
            duc[:, 6 * k:6 * k + 6] = dU @ W[k]
        dpc[:, 6 * n:] = dP @ Jc
        duc[:, 6 * n:] = dU @ Jc
        dw = -dpc
        d2 = dw - np.outer(uc, uc @ dw + w @ duc) - (w @ uc) * duc
        J += [duc / a.direction_std, d2 / a.point_std]
    rows.append(prior * z[:6 * n])
    rows.append(CAMERA_PRIOR * z[6 * n:])
    if not jacobian:
        return np.concatenate(rows), None
    J.append(np.hstack([np.diag(prior), np.zeros((6 * n, 6))]))
    J.append(np.hstack([np.zeros((6, 6 * n)), np.diag(CAMERA_PRIOR)]))
    return np.concatenate(rows), np.vstack(J)


CAMERA_PRIOR = np.r_[np.full(3, 1.0), np.full(3, 1.0)]
"""[1/m, 1/rad] A weak prior on the camera twist of the rough solve (std 1 m and 1 rad about the
start): the axes say nothing of the camera's offset along an axis they all share, nor of its
turn about it (a SCARA's, all axes vertical), and without it the solve had put the camera 4900
km up that axis (the board mount then taking it back), a start the fine stage could not use.
Against the measured axes' few millimetres it costs nothing where they do see."""


FIRST_STEP_SCALE = 1e3
"""The rough solve scales parameter j by this over its Jacobian column norm at the start."""


PARALLEL_RAD = float(np.radians(3.0))
"""[rad] Turning joints whose axes in the URDF all lie within this of their mean direction
are taken as parallel (a SCARA's): their measured directions then leave the turn about that
direction open, and the point where their measured lines meet lies far along it."""


def common_axis(meas: list, u_nom: np.ndarray) -> np.ndarray | None:
    """The measured common direction (3,) of the turning joints' axes (``meas``: [(joint,
    AxisEstimate)]; an axis pointing the other way counted alike) when there are at least two
    and the URDF's axes of those joints at home (``u_nom``, (n, 3)) are parallel
    (:data:`PARALLEL_RAD`), else None. The URDF, not the measurement, says so: measured with a
    tracker's noise parallel axes scatter by degrees. A prismatic joint's travel has no line
    and is not judged."""
    lines = [(j, a) for j, a in meas if np.isfinite(a.point_std)]
    if len(lines) < 2:
        return None

    def mean_direction(dirs):
        dirs = dirs * np.where(dirs @ dirs[0] < 0, -1.0, 1.0)[:, None]
        d = dirs.mean(axis=0)
        return dirs, d / np.linalg.norm(d)

    nom, dn = mean_direction(np.array([u_nom[j] for j, _ in lines], float))
    if np.max(np.arccos(np.clip(nom @ dn, -1.0, 1.0))) > PARALLEL_RAD:
        return None
    return mean_direction(np.array([a.direction for _, a in lines], float))[1]


def _across(d: np.ndarray) -> np.ndarray:
    """(2, 3): an orthonormal basis of the plane across the direction d."""
    e1 = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)])


def _turn_about_common_axis(R0: np.ndarray, p_nom: np.ndarray, meas: list,
                            d: np.ndarray) -> np.ndarray:
    """``R0`` (the model's axis directions turned onto the measured ones by Kabsch), turned
    about the measured axes' common direction ``d`` (:func:`common_axis`) by the angle that
    best puts the model's axis lines at home onto the measured ones in the plane across them
    (two-dimensional Procrustes of the lines' points there). Kabsch on parallel directions
    leaves that turn arbitrary, and from an arbitrary turn the rough solve has to swing the
    lines half a turn into place, drifting up the common axis as it goes (docs/method.md,
    "Parallel axes")."""
    lines = [(j, a) for j, a in meas if np.isfinite(a.point_std)]
    E = _across(d)
    m = np.array([E @ (R0 @ p_nom[j]) for j, _ in lines])
    a = np.array([E @ line.point for _, line in lines])
    m, a = m - m.mean(axis=0), a - a.mean(axis=0)
    if np.linalg.norm(m) < 1e-9 or np.linalg.norm(a) < 1e-9:  # the lines coincide
        return R0
    phi = float(np.arctan2(np.sum(m[:, 0] * a[:, 1] - m[:, 1] * a[:, 0]), np.sum(m * a)))
    return exp6(np.r_[np.zeros(3), phi * d])[:3, :3] @ R0


def rough_model(kin: KinematicModel, sweeps: Sweeps, axes: list, joint_values: np.ndarray,
                records, prior_m: float = 0.01, prior_rad: float = np.radians(3.0),
                problems: tuple = ()) -> RoughModel:
    """Joint corrections, camera_T_base and tool_T_board from the measured axes."""
    meas = [(j, a) for j, a in enumerate(axes) if a is not None]
    if len(meas) < 2:
        raise ValueError("at least two joint axes are needed for a rough model")
    home = sweeps.home
    p_nom, u_nom = kin.joint_axes(home)
    idx = [j for j, _ in meas]
    # initial camera_T_base: directions by Kabsch, then the translation putting lines together
    R0 = kabsch(u_nom[idx], np.array([a.direction for _, a in meas]))
    d = common_axis(meas, u_nom)
    if d is not None:
        R0 = _turn_about_common_axis(R0, p_nom, meas, d)
    A, b = [np.zeros((0, 3))], [np.zeros(0)]
    for j, a in meas:
        if not np.isfinite(a.point_std):  # a direction of travel: no line to meet
            continue
        Pp = np.eye(3) - np.outer(a.direction, a.direction)
        A.append(Pp)
        b.append(Pp @ (a.point - R0 @ p_nom[j]))
    if d is None:
        t0 = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)[0]
    else:  # parallel lines meet nowhere useful (their near meeting point lies metres up
        # the common axis): the offset along it is left at zero
        E = _across(d)
        t0 = E.T @ np.linalg.lstsq(np.vstack(A) @ E.T, np.concatenate(b), rcond=None)[0]
    C0 = np.eye(4)
    C0[:3, :3], C0[:3, 3] = R0, t0
    n = kin.n
    prior = np.tile(np.r_[np.full(3, 1.0 / prior_m), np.full(3, 1.0 / prior_rad)], n)

    def residuals(z):
        return axes_residuals(kin, meas, home, C0, prior, z)[0]

    def jac(z):
        return axes_residuals(kin, meas, home, C0, prior, z, True)[1]

    # Levenberg-Marquardt with each parameter scaled by its Jacobian column norm at the start
    # over FIRST_STEP_SCALE (a fixed scale: from x = 0 MINPACK's first step bound is then large
    # enough for a Gauss-Newton step). trf with the same scale had stalled on a SCARA (its
    # turns about the vertical axes seen by the prior alone): 200 evaluations and a cost 4600x
    # this one's, the prismatic joint turned 0.5 rad; LM takes 5-15 evaluations on every rig
    z0 = np.zeros(6 * n + 6)
    sol = least_squares(residuals, z0, jac=jac, method="lm",
                        x_scale=column_scale(jac(z0), FIRST_STEP_SCALE), xtol=1e-12,
                        ftol=1e-12, max_nfev=200)
    x = sol.x[:6 * n].reshape(n, 6)
    C = C0 @ exp6(sol.x[6 * n:])
    rough = kin.with_corrections(x)
    p, u = rough.joint_axes(home)
    axis_res = {}
    for j, a in meas:
        uc = C[:3, :3] @ u[j]
        pc = C[:3, :3] @ p[j] + C[:3, 3]
        w = a.point - pc
        axis_res[kin.joint_names[j]] = {
            "angle_rad": float(np.arccos(np.clip(uc @ a.direction, -1, 1)))}
        if np.isfinite(a.point_std):  # a prismatic joint's travel has no line
            axis_res[kin.joint_names[j]]["distance_m"] = float(np.linalg.norm(w - (w @ uc) * uc))
    # the board mount from every sweep image's board pose
    used = [i for j in idx for i in sweeps.groups[j] if records[i] is not None]
    used += [i for i in sweeps.at_home if records[i] is not None]
    if any(getattr(records[i], "camera_T_board", None) is None for i in used):
        mount = np.eye(4)  # tracked points: no target frame (see tool_points_from)
    else:
        T_tool = rough.forward(joint_values[used])
        mount = mean_transform([invert(C @ T_tool[k]) @ records[i].camera_T_board
                                for k, i in enumerate(used)])
    return RoughModel(x, C, mount, tuple(axes), sweeps, tuple(problems), axis_res)


def frame_references(rough: RoughModel, kin: KinematicModel, mount: str):
    """(joint corrections, sensor block reference, target block reference) for the fine stage.

    The first joint's placement is exactly a change of the fixed-side frame (camera_T_base .
    M1 exp(x1) = [camera_T_base . M1 exp(x1) M1^-1] . M1), so it is moved there and the root
    frame stays the nominal one. Eye-in-hand the rough model's frames are target_T_base and
    tool_T_sensor (:func:`loop_records`) and are inverted into camera_T_tool and base_T_board.
    """
    corr = rough.corrections.copy()
    M1 = kin.nominal_placement(0)
    fixed = rough.camera_T_base @ M1 @ exp6(corr[0]) @ invert(M1)
    corr[0] = 0.0
    if mount == "eye-in-hand":
        return corr, invert(rough.tool_T_board), invert(fixed)
    return corr, fixed, rough.tool_T_board


def tool_points_from(kin: KinematicModel, camera_T_base: np.ndarray, joint_values: np.ndarray,
                     pose_index: np.ndarray, marker_index: np.ndarray, points: np.ndarray,
                     n_markers: int) -> np.ndarray:
    """Each marker's position in the tool frame (K, 3) [m]: the mean over its measurements of
    (camera_T_base . root_T_tool(q))^-1 p. ``camera_T_base`` (4, 4), or (N, 4, 4) per robot
    pose (several sessions)."""
    T = kin.forward(joint_values)
    S = np.broadcast_to(np.asarray(camera_T_base, float), T.shape)
    inv = np.array([invert(s @ t) for s, t in zip(S, T, strict=True)])
    local = np.einsum("mij,mj->mi", inv[pose_index, :3, :3], points) + inv[pose_index, :3, 3]
    out = np.zeros((n_markers, 3))
    for m in range(n_markers):
        out[m] = local[marker_index == m].mean(axis=0)
    return out


def line_errors(point_a, dir_a, point_b, dir_b) -> tuple[float, float]:
    """Angle [rad] between two lines and the distance [m] of b's point from line a, measured
    normal to a (for comparing a rough axis with the true one)."""
    ua = dir_a / np.linalg.norm(dir_a)
    ub = dir_b / np.linalg.norm(dir_b)
    ang = float(np.arccos(np.clip(abs(ua @ ub), -1.0, 1.0)))
    w = point_b - point_a
    return ang, float(np.linalg.norm(w - (w @ ua) * ua))
