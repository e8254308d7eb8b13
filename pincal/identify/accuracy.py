"""The accuracy a calibration predicts where the task is: per task pose, the tool point's error,
its rotation, and the carried target's image error, from the fit's covariance.

With x the fit's parameters (its identifiable set F free, covariance C over F), a task pose q
and the tool point p(x, q) in the robot's root frame (the tool frame's origin, a point in it,
or the carried target: the board's centre eye-to-hand, the camera's centre eye-in-hand, the
markers' centroid for points; a tree's: the row's target frame or board, in the root frame, or
in the frame that carries the sensor when one does), the first-order error is dp = J_p dx,
J_p = dp/dx_F (central differences). The root frame's own placement is what no camera sees
(it merges into the camera's): over the task poses q_1..q_N the stacked displacements
d = (dp_1, ..., dp_N) lose their best rigid motion, d_a = (I - A A^+) d with A's rows
[I, -[p_i]x] (a small rotation w and translation v move p_i by v + w x p_i); per pose, the
3x3 covariance of d_a is C_i = Ja_i C Ja_i^T and

* ``tool_mm`` = sqrt(trace C_i) (the 1-sigma radial error), ``tool_p95_mm`` the radius holding
  95% of N(0, C_i) (|e|^2 = sum lambda_k z_k^2 over C_i's eigenvalues, by a seeded sample);
* ``rot_deg``: the tool frame's rotation error dr = J_r dx less the alignment's rotation
  w = W d (W the rotation rows of A^+), sqrt(trace) of its covariance;
* ``target_px``: the carried target's centre in the image, u = project(sensor_T_target c), its
  1-sigma radial error sqrt(trace(J_u C J_u^T)) [px]: what one image at that pose would show
  of the model's own error (no detection noise; no alignment: the image sees it); with the
  intrinsics held at an estimate of known covariance, their own part (:func:`held_image_cov`).
* ``expected_px``, ``expected_p95_px`` (with each pose's own error known): the RMS over a new
  image's corners of detected against predicted there, 1-sigma and the value 95% of new images
  stay below (:func:`image_error`).

What the data cannot see does not show in C: the parameters fixed as merging into others (or
seen too weakly) are held at their start, and their combinations with the kept ones that move
no observation (report.json ``identifiability.unseen_directions``) may still move the tool
point: each such direction's aligned displacement per unit (mm per mm or per mrad of the fixed
parameter) is computed, and where it moves the point by more than :data:`UNSEEN_MIN` the pose
names it (``unseen``) instead of hiding it in a std.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.camera import project, project_with_jacobians
from ..model.chain import log3s

STEP = 1e-6
"""Central-difference step [m, rad, px or the term's unit] per free parameter."""
P95_DRAWS = 4000
"""Seeded standard normal draws for the 95% radius."""
NOT_GEOMETRY = ("intrinsics", "compliance", "lateral", "harmonic")
"""Parameter blocks whose unseen directions are not named (they have no length or angle)."""
UNSEEN_MIN = 0.01
"""An unseen direction is named where it moves the aligned tool point by more than this many
mm per mm (or per mrad) of the fixed parameter."""


def _is_angle(name: str) -> bool:
    """A rotation parameter (its unit rad), by its name (``joint3.rz``, ``tool_T_board.rx``)."""
    return name.rsplit(".", 1)[-1] in ("rx", "ry", "rz")


def per_unit(name: str) -> str:
    """'mm per mm' or 'mm per mrad' for a parameter's unseen direction."""
    return "mm per mrad" if _is_angle(name) else "mm per mm"


@dataclass(frozen=True)
class PointSpec:
    """Which point of the tool the accuracy is of."""

    kind: str
    """'origin' (the tool frame's), 'tool' (``xyz`` in the tool frame) or 'target' (the carried
    board, camera or markers)."""
    xyz: tuple = (0.0, 0.0, 0.0)

    @classmethod
    def parse(cls, text: str | None) -> PointSpec:
        """``--point``: None (the origin), 'target' or 'x,y,z' [m]; else bad input."""
        if isinstance(text, PointSpec):
            return text
        if text is None or text == "":
            return cls("origin")
        if text.strip() == "target":
            return cls("target")
        parts = text.split(",")
        bad = InputError(f"--point must be 'target' or three finite numbers x,y,z [m] in the "
                         f"tool frame, not '{text}'", culprit="--point")
        if len(parts) != 3:
            raise bad
        try:
            xyz = tuple(float(v) for v in parts)
        except ValueError:
            raise bad from None
        if not np.all(np.isfinite(xyz)):
            raise bad
        return cls("tool", xyz)

    def describe(self, mount: str, kind: str) -> str:
        if mount == "tree":
            return {"origin": "each target's frame's origin", "target": "each board's centre",
                    "tool": f"the point ({', '.join(f'{v:g}' for v in self.xyz)}) m in each "
                            f"target's frame"}[self.kind]
        if self.kind == "origin":
            return "the tool frame's origin"
        if self.kind == "tool":
            return f"the point ({', '.join(f'{v:g}' for v in self.xyz)}) m in the tool frame"
        if kind == "points":
            return "the markers' centroid"
        if kind == "poses":
            return "the target frame's origin"
        return "the camera's centre" if mount == "eye-in-hand" else "the board's centre"


@dataclass(frozen=True)
class TaskAccuracy:
    """Per task pose (N,) and over them."""

    tool_mm: np.ndarray
    tool_cov: np.ndarray
    """Per pose, the aligned tool point's covariance (N, 3, 3) [m^2]."""
    tool_p95_mm: np.ndarray
    rot_deg: np.ndarray
    target_px: np.ndarray | None
    """None for observations other than images."""
    unseen: list
    """Per pose, [(parameter, mm per unit)] of the unseen directions that move its point."""
    unseen_text: dict
    """{parameter: why it is unseen (report.json's sentence)}."""
    point: str
    """What the point is, in words."""
    relative_to: str = "the robot's base"
    """The frame the point is in, in words (a tree's carried sensor: its frame)."""
    expected_mm: np.ndarray | None = None
    """Per pose, the error the point will show there [mm, 1-sigma radius]: the model's
    (``tool_mm``) and the pose's own (:mod:`pincal.identify.pose_noise`); None without a
    per-pose error."""
    expected_p95_mm: np.ndarray | None = None
    """Per pose, the radius holding 95% of that error [mm]."""
    expected_px: np.ndarray | None = None
    """Per pose (images), the RMS distance a new image there will show between detected and
    predicted corners [px]: the model's error, the pose's own and the corner noise."""
    pooled_p95_mm: float | None = None
    """The radius holding 95% of the error over all the poses at once [mm]."""
    expected_p95_px: np.ndarray | None = None
    """Per pose (images), the RMS over a new image's corners that 95% of images there stay
    below [px] (:func:`image_error`)."""
    outside: object | None = None
    """How far each pose lies outside the joint ranges the captures covered
    (:class:`pincal.model.ranges.Outside`), None when not known."""

    def summary(self) -> dict:
        """report.json ``accuracy.task``: {poses, tool_rms_mm, tool_max_mm, rot_rms_deg,
        target_rms_px, unseen, point}."""
        names = sorted({nm for row in self.unseen for nm, _ in row})
        return {"poses": int(len(self.tool_mm)),
                "tool_rms_mm": float(np.sqrt(np.mean(self.tool_mm ** 2))),
                "tool_max_mm": float(self.tool_mm.max()),
                "rot_rms_deg": float(np.sqrt(np.mean(self.rot_deg ** 2))),
                "target_rms_px": (None if self.target_px is None
                                  else float(np.sqrt(np.mean(self.target_px ** 2)))),
                "unseen": [{"parameter": nm, "why": self.unseen_text.get(nm, ""),
                            "largest_mm_per_unit": max(v for row in self.unseen
                                                       for n, v in row if n == nm),
                            "unit": per_unit(nm)}
                           for nm in names],
                "point": self.point, "relative_to": self.relative_to,
                **({} if self.expected_mm is None else {
                    "expected_rms_mm": float(np.sqrt(np.mean(self.expected_mm ** 2))),
                    "expected_p95_mm": self.pooled_p95_mm,
                    "expected_px_rms": (None if self.expected_px is None else float(
                        np.sqrt(np.mean(self.expected_px ** 2)))),
                    "expected_p95_px_max": (None if self.expected_p95_px is None
                                            else float(self.expected_p95_px.max())),
                    "note": "expected_*: the error a pose will show (the model's and the "
                            "pose's own: what held-out poses are to be judged by); "
                            "tool_rms_mm, tool_max_mm: the model's part alone"}),
                **({} if self.outside is None else
                   {"outside_captured": self.outside.summary()})}


def _rigid_rows(P: np.ndarray) -> np.ndarray:
    """A (3N, 6): the displacement of points P (N, 3) by a small rigid motion (v, w)."""
    N = len(P)
    A = np.zeros((N, 3, 6))
    A[:, :, :3] = np.eye(3)
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    # w x p = -[p]x w
    A[:, 0, 4], A[:, 0, 5] = z, -y
    A[:, 1, 3], A[:, 1, 5] = -z, x
    A[:, 2, 3], A[:, 2, 4] = y, -x
    return A.reshape(3 * N, 6)


def aligned(P: np.ndarray, Jp: np.ndarray, Jr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Jp_a (N, 3, F), Jr_a (N, 3, F)): the point's and the frame's rotation's sensitivities
    less the best rigid motion of the root frame over the N points (module docstring)."""
    N, _, F = Jp.shape
    A = _rigid_rows(P)
    Ap = np.linalg.pinv(A)  # (6, 3N)
    d = Jp.reshape(3 * N, F)
    xi = Ap @ d  # (6, F)
    Jp_a = (d - A @ xi).reshape(N, 3, F)
    Jr_a = Jr - xi[None, 3:, :]
    return Jp_a, Jr_a


def radial(J: np.ndarray, C: np.ndarray) -> np.ndarray:
    """sqrt(trace(J_i C J_i^T)) per row block (N,) of J (N, k, F)."""
    return np.sqrt(np.maximum(np.einsum("nkf,fg,nkg->n", J, C, J), 0.0))


P95_POOLED_SAMPLES = 4_000_000
"""Draws pooled over all the blocks at most in :func:`pooled_p95`: beyond 1,000 blocks each
block gets draws of its own, fewer than :data:`P95_DRAWS` (memory stays near 100 MB, and the
pooled radius keeps the precision of 4 million draws)."""
P95_CHUNK = 256
"""Blocks whose per-block 95% radius :func:`p95` draws at once (memory 256 x 4,000)."""


def _eigen(J: np.ndarray, C: np.ndarray, extra) -> np.ndarray:
    """The eigenvalues (N, k) of each block's covariance J_i C J_i^T (+ ``extra``)."""
    cov = np.einsum("nkf,fg,nlg->nkl", J, C, J)
    if extra is not None:
        cov = cov + np.asarray(extra, float)
    return np.maximum(np.linalg.eigvalsh(cov), 0.0)


def pooled_p95(J: np.ndarray, C: np.ndarray, extra, seed: int = 0) -> float:
    """The radius holding 95% of the errors of all the blocks at once (each N(0, J_i C J_i^T +
    extra)) [the blocks' unit]: the same :data:`P95_DRAWS` draws for each block, or beyond
    :data:`P95_POOLED_SAMPLES` draws in all, fewer of each block's own."""
    lam = _eigen(J, C, extra)
    rng = np.random.default_rng(seed)
    if len(lam) * P95_DRAWS <= P95_POOLED_SAMPLES:  # the same draws for each block
        z2 = rng.standard_normal((P95_DRAWS, lam.shape[1])) ** 2
        return float(np.quantile(np.sqrt(z2 @ lam.T).ravel(), 0.95))
    draws = max(1, P95_POOLED_SAMPLES // len(lam))  # many blocks: draws of each block's own
    r = np.empty((draws, len(lam)))
    for a in range(0, len(lam), P95_CHUNK):
        part = lam[a:a + P95_CHUNK]
        z2 = rng.standard_normal((draws, len(part), lam.shape[1])) ** 2
        r[:, a:a + P95_CHUNK] = np.sqrt(np.einsum("dnk,nk->dn", z2, part))
    return float(np.quantile(r.ravel(), 0.95))


def p95(J: np.ndarray, C: np.ndarray, seed: int = 0, extra=None) -> np.ndarray:
    """The radius holding 95% of N(0, J_i C J_i^T (+ ``extra``, (3, 3))) per block (module
    docstring); the same draws for every block, :data:`P95_CHUNK` blocks at a time."""
    lam = _eigen(J, C, extra)  # (N, 3)
    z2 = np.random.default_rng(seed).standard_normal((P95_DRAWS, lam.shape[1])) ** 2
    out = np.empty(len(lam))
    for a in range(0, len(lam), P95_CHUNK):
        out[a:a + P95_CHUNK] = np.quantile(np.sqrt(z2 @ lam[a:a + P95_CHUNK].T), 0.95, axis=0)
    return out


class PoseFunctions:
    """The tool point's frame and the target's image position of a chain model at a
    parameter vector x (the model's own), over task poses Q (N, n)."""

    def __init__(self, model, Q: np.ndarray, point: PointSpec, kind: str,
                 board_centre=None, target=None, boards=None):
        self.model, self.Q, self.point, self.kind = model, np.asarray(Q, float), point, kind
        self.tree = getattr(model, "tree", None)
        self.target = (None if self.tree is None else
                       np.zeros(len(self.Q), int) if target is None else np.asarray(target, int))
        """A tree's target of each pose (its frame is the tool's), None for one chain."""
        self.session = (None if model.n_sessions == 1
                        else np.full(len(self.Q), model.n_sessions - 1))
        self.board_centre = (np.zeros(3) if board_centre is None
                             else np.asarray(board_centre, float))
        """The board's centre in its frame [m] (3,), or a tree's per target (T, 3)."""
        self.spread, self.corners = board_spread(boards, self.board_centre)
        """Per target (T, 4, 3): the four points that stand for the board's corners
        (:func:`board_spread`) [m, board frame]; (T,) the board's corner count (0: unknown)."""

    def _chain(self, x: np.ndarray) -> np.ndarray:
        """root_T_tool (N, 4, 4) at the actual joint values (readings plus the terms); a
        tree's: each pose's target frame, relative to the sensor's frame when a frame of the
        tree carries it (what a head camera's or a hand camera's task needs: the joints both
        share cancel) and to the root otherwise."""
        model = self.model
        pm, xf = model.full_parameters, model.full_vector(x)
        terms = getattr(pm, "terms", None)
        Q = self.Q
        if terms is not None:
            Q = Q + terms.deltas(model.kinematics, Q, pm.term_values(xf))
        corr = pm.joint_corrections(xf)
        kin = model.kinematics

        def at(frame, rows):
            F = kin.forward_corrected(corr, Q[rows], frame)
            bent = None if terms is None else terms.lateral(kin, self.Q[rows],
                                                            pm.term_values(xf), frame)
            return F if bent is None else bent[0] @ F  # lateral compliance: the frame turned

        if self.tree is None:
            return at(kin.tool_frame, slice(None))
        out = np.empty((len(Q), 4, 4))
        for k, t in enumerate(self.tree.targets):
            rows = np.flatnonzero(self.target == k)
            if rows.size:
                out[rows] = at(t.frame, rows)
        if self.tree.carried:  # relative to the frame carrying the sensor (a head, a hand)
            F_s = at(self.tree.sensor_frame, slice(None))
            out = np.linalg.inv(F_s) @ out
        return out

    def _target_in_tool(self, x: np.ndarray) -> np.ndarray:
        """The carried target's frame in the tool frame (4x4): the board's centre (eye-to-hand
        images), the camera (eye-in-hand), the target frame (poses), the markers' centroid."""
        _, S, G, extra = self.model.state(x)
        if self.tree is not None:  # each pose's target: its board's centre in its frame
            T = np.array(G, float)[self.target]
            if self.kind == "images":
                c = np.broadcast_to(self.board_centre, (len(self.tree.targets), 3))[self.target]
                T[:, :3, 3] = np.einsum("nij,nj->ni", T[:, :3, :3], c) + T[:, :3, 3]
            return T
        if self.kind == "points":
            T = np.eye(4)
            T[:3, 3] = np.asarray(extra, float).reshape(-1, 3).mean(axis=0)
            return T
        if self.model.mount.in_hand:  # the sensor rides on the tool: tool_T_sensor
            return np.linalg.inv(S)
        T = np.array(G, float)
        if self.kind == "images":
            T[:3, 3] = G[:3, :3] @ self.board_centre + G[:3, 3]
        return T

    def frames(self, x: np.ndarray) -> np.ndarray:
        """root_T_point (N, 4, 4): the tool frame moved to the point (the target's frame for
        ``--point target``)."""
        T = self._chain(x)
        if self.point.kind == "origin":
            return T
        if self.point.kind == "tool":
            out = T.copy()
            out[:, :3, 3] = T[:, :3, :3] @ np.asarray(self.point.xyz) + T[:, :3, 3]
            return out
        return T @ self._target_in_tool(x)

    def centre_observations(self):
        """The board's centre at every pose as corner observations (one unit a pose), for
        the model's own analytic Jacobian of its image position; None for other than
        images."""
        if self.kind != "images":
            return None
        from ..model.observations import CornerObservations

        N = len(self.Q)
        c = (np.broadcast_to(self.board_centre, (len(self.tree.targets), 3))[self.target]
             if self.tree is not None else np.tile(self.board_centre, (N, 1)))
        return CornerObservations(self.Q, np.arange(N), np.asarray(c, float), np.zeros((N, 2)),
                                  self.session, self.target)

    def _target_index(self) -> np.ndarray:
        """Each pose's target (N,), 0 for one chain."""
        return np.zeros(len(self.Q), int) if self.target is None else self.target

    def spread_observations(self):
        """The four spread points of each pose's board (:func:`board_spread`) as corner
        observations (four units a pose, in pose order), None for other than images."""
        if self.kind != "images":
            return None
        from ..model.observations import CornerObservations

        N = len(self.Q)
        pts = self.spread[self._target_index()].reshape(-1, 3)  # (4N, 3)
        return CornerObservations(self.Q, np.repeat(np.arange(N), 4), pts,
                                  np.zeros((4 * N, 2)), self.session, self.target)

    def spread_by_intrinsics(self, x: np.ndarray) -> np.ndarray:
        """d(u, v)/d(intrinsics) (N, 8, 9) of the four spread points at each pose."""
        P = self._in_sensor(x, self.spread[self._target_index()])
        d = project_with_jacobians(P.reshape(-1, 3),
                                   np.asarray(self.model.state(x)[3], float))[2]
        return np.asarray(d).reshape(len(self.Q), 8, -1)

    def _in_sensor(self, x: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Board points (N, m, 3) [m, each pose's board frame] in the sensor frame."""
        T = self.model.sensor_T_target(x, self.Q, self.session, self.target)
        return np.einsum("nij,nkj->nki", T[:, :3, :3], pts) + T[:, None, :3, 3]

    def _centres(self, x: np.ndarray) -> np.ndarray:
        """The board's centre in the sensor frame (N, 3) [m] at each pose."""
        c = np.broadcast_to(np.atleast_2d(self.board_centre), (len(self.spread), 3))
        return self._in_sensor(x, c[self._target_index()][:, None, :])[:, 0]

    def pixels(self, x: np.ndarray) -> np.ndarray | None:
        """The board's centre in the image (N, 2) [px] at each pose (images only)."""
        if self.kind != "images":
            return None
        return project(self._centres(x), np.asarray(self.model.state(x)[3], float))

    def pixels_by_intrinsics(self, x: np.ndarray) -> np.ndarray | None:
        """d(u, v)/d(fx, fy, cx, cy, k1, k2, p1, p2, k3) (N, 2, 9) of the board's centre in the
        image at each pose (images only)."""
        if self.kind != "images":
            return None
        return project_with_jacobians(self._centres(x),
                                      np.asarray(self.model.state(x)[3], float))[2]


def board_spread(boards, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((T, 4, 3) points [m], (T,) corner counts) that stand for each board's corners: with
    c their centroid and s_x^2, s_y^2 their variances along the board's x and y,
    c +- sqrt(2) s_x e_x and c +- sqrt(2) s_y e_y. For an error field over the board affine
    in the board point, e(p) = a + M (p - c), the mean of |e|^2 over these four is the mean
    over every corner, |a|^2 + trace(M Sigma M^T), whatever a and M: the four carry a new
    image's RMS exactly, its distribution included (a board's image error from a small motion
    is affine in p up to the perspective's second order). ``boards``: a
    :class:`pincal.board.BoardSpec`, a tree's list of them, or None (the four at the centre,
    the corner count unknown)."""
    c = np.atleast_2d(np.asarray(centre, float))
    if boards is None:
        return np.repeat(c[:, None, :], 4, axis=1), np.zeros(len(c), int)
    boards = list(boards) if isinstance(boards, (list, tuple)) else [boards]
    pts, counts = [], []
    for b in boards:
        o = np.asarray(b.object_points(), float)
        m, sd = o.mean(axis=0), o.std(axis=0) * np.sqrt(2.0)
        pts.append([m + [sd[0], 0, 0], m - [sd[0], 0, 0], m + [0, sd[1], 0],
                    m - [0, sd[1], 0]])
        counts.append(len(o))
    return np.array(pts, float), np.array(counts, int)


def image_error(fns: PoseFunctions, x: np.ndarray, free: np.ndarray, cov: np.ndarray,
                pose_noise, held=None, seed: int = 0, detection=None
                ) -> tuple[np.ndarray, np.ndarray]:
    """(expected_px, expected_p95_px) (N,) [px]: the RMS over a new image's K corners at each
    task pose of detected against predicted. A corner errs by e_k = J_k dx + B_k d + n_k: the
    model's error (dx ~ N(0, C), the held intrinsics' part too), the pose's own (d ~ N(0, S),
    a twist of sensor_T_target) and the corner noise (n_k ~ N(0, s^2 I)). Over the board's
    four spread points (:func:`board_spread`) the stacked 8-vector e has covariance
    Sigma = J C J^T + B S B^T, and RMS^2 = e^T e / 4 + s^2 chi2(2K) / K: the 1-sigma value
    sqrt(trace(Sigma) / 4 + 2 s^2), and the 95% value by :data:`P95_DRAWS` seeded draws of
    sum_j (lambda_j / 4) z_j^2 (Sigma's eigenvalues) and the chi-square (the noise at 2 s^2
    exactly when K is unknown), s^2 itself drawn per image about its value with the images'
    own spread (``pose_noise.unit_spread``, a gamma of that relative std).

    ``detection`` (N,) [px^2]: where the image at each pose is at hand (``evaluate``), its
    corners' mean predicted variance d from detection; its noise level is then
    ``pose_noise.detection_sigma``^2 d / D (:func:`pincal.identify.pose_noise.by_detection`):
    its own pixels say how well its corners were measured (a board farther or more turned
    than the fit's). The spread about that level stays the captures' own about one level
    (``unit_spread``), not the smaller one left about detection's: detection's std counts the
    pixels' noise, not the detector's bias, which grows with the board's turn (on the demo's
    sweeps the error against the truth was 0.86x the std at under 20 degrees, 1.15x at
    45-60), and at views the fit never saw the images spread about detection's level as
    widely as the captures about one (relative std 0.52 on the demo's 20 held-out poses,
    0.62 on its 68 sweeps about one level, 0.35 about detection's)."""
    obs = fns.spread_observations()
    N = len(fns.Q)
    _, J = fns.model.residual_jacobian(x, obs)
    J = J.reshape(N, 8, -1)[:, :, np.asarray(free, int)]
    _, B = fns.model.twist_rows(x, obs)
    B = np.asarray(B, float).reshape(N, 8, 6)
    S = np.asarray(pose_noise.twist_cov, float)
    sig = np.einsum("nkf,fg,nlg->nkl", J, cov, J) + np.einsum("nki,ij,nlj->nkl", B, S, B)
    if held is not None:
        sig = sig + held_image_cov(J, fns.spread_by_intrinsics(x), held)
    lam = np.maximum(np.linalg.eigvalsh(0.5 * (sig + np.transpose(sig, (0, 2, 1)))), 0.0) / 4
    s2 = np.full(N, float(pose_noise.unit_sigma) ** 2)
    cv = float(pose_noise.unit_spread)
    if detection is not None and pose_noise.detection_var > 0:
        d = np.asarray(detection, float)
        known = np.isfinite(d) & (d > 0)  # the others keep the captures' one level
        s2[known] = (float(pose_noise.detection_sigma) ** 2 * d[known]
                     / float(pose_noise.detection_var))
    K = fns.corners[fns._target_index()]
    expected = np.sqrt(lam.sum(axis=1) + 2 * s2)
    rng = np.random.default_rng(seed)
    z2 = rng.standard_normal((P95_DRAWS, 8)) ** 2
    level = (rng.gamma(1.0 / cv ** 2, cv ** 2, P95_DRAWS) if cv > 0
             else np.ones(P95_DRAWS))  # each image's noise variance over s^2
    out = np.empty(N)
    for k in np.unique(K):  # the noise's chi-square per corner count
        rows = np.flatnonzero(K == k)
        noise = level * (2.0 if k <= 0 else  # per unit s^2
                         np.random.default_rng(seed + int(k)).chisquare(2 * int(k),
                                                                        P95_DRAWS) / k)
        for a in range(0, rows.size, P95_CHUNK):
            part = rows[a:a + P95_CHUNK]
            out[part] = np.quantile(np.sqrt(z2 @ lam[part].T + noise[:, None] * s2[part]),
                                    0.95, axis=0)
    return expected, out


def held_image_cov(Ju: np.ndarray, Juk: np.ndarray, held) -> np.ndarray:
    """The change (N, 2, 2) [px^2] of the image error's covariance per pose that intrinsics held
    at an estimate of covariance C_k make, the fit's covariance C holding A C_k A^T
    (:func:`pincal.identify.models.intrinsics_sensitivity`): held at k + e, the free parameters
    move by -A e and the image by (J_u,k - J_u A) e, so J_u C J_u^T gains
    G C_k G^T - (J_u A) C_k (J_u A)^T, G = J_u,k - J_u A. Without it the parameters' share
    counted alone, with no intrinsics moving against it: 0.067 px predicted at a SCARA's task
    poses where the calibration errs by 0.0007."""
    A, C_k = held
    JA = np.einsum("nkf,fj->nkj", Ju, A)
    G = Juk - JA
    return (np.einsum("nki,ij,nlj->nkl", G, C_k, G)
            - np.einsum("nki,ij,nlj->nkl", JA, C_k, JA))


def sensitivities(fns: PoseFunctions, x: np.ndarray, free: np.ndarray):
    """(P (N, 3) the points [m], Jp_a (N, 3, F), Jr_a (N, 3, F) the aligned point's and frame's
    sensitivities to the free parameters, Ju (N, 2, F) the image position's or None) at x."""
    T0 = fns.frames(x)
    P = T0[:, :3, 3]
    N, F = len(fns.Q), len(free)
    Jp = np.empty((N, 3, F))
    Jr = np.empty((N, 3, F))
    Ju = None
    centres = fns.centre_observations()
    if centres is not None:  # the model's own analytic Jacobian of the centre's image
        _, J = fns.model.residual_jacobian(x, centres)
        Ju = J.reshape(N, 2, -1)[:, :, np.asarray(free, int)]
    for k, i in enumerate(free):
        e = np.zeros_like(x)
        e[i] = STEP
        Ta, Tb = fns.frames(x + e), fns.frames(x - e)
        Jp[:, :, k] = (Ta[:, :3, 3] - Tb[:, :3, 3]) / (2 * STEP)
        Jr[:, :, k] = log3s(Ta[:, :3, :3] @ np.transpose(Tb[:, :3, :3], (0, 2, 1))) / (2 * STEP)
    Jp_a, Jr_a = aligned(P, Jp, Jr)
    return P, Jp_a, Jr_a, Ju


def task_weight(model, x: np.ndarray, free: np.ndarray, Q: np.ndarray, point: PointSpec,
                kind: str, board_centre=None, target=None) -> np.ndarray:
    """W (F, F) = mean over the task poses of Jp_a^T Jp_a [m^2 per unit^2]: trace(W C) is the
    mean squared predicted tool error there (the RMS of ``tool_mm`` squared) for a covariance C
    of the free parameters (what plan's task criterion lowers)."""
    _, Jp_a, _, _ = sensitivities(PoseFunctions(model, Q, point, kind, board_centre, target),
                                  np.asarray(x, float), free)
    return np.einsum("nkf,nkg->fg", Jp_a, Jp_a) / len(Q)


def task_accuracy(model, x: np.ndarray, free: np.ndarray, cov: np.ndarray, Q: np.ndarray,
                  point: PointSpec, kind: str, board_centre=None, unseen_directions=None,
                  unseen_text=None, names=None, target=None, pose_noise=None,
                  held_intrinsics=None, boards=None, detection=None) -> TaskAccuracy:
    """:class:`TaskAccuracy` of the chain model at x (its free parameters ``free`` with
    covariance ``cov``) at task poses Q (module docstring). ``unseen_directions``:
    {fixed parameter: {parameter: coefficient}} (the combination e_fixed + sum of coefficient x
    e_parameter moves no observation), ``names`` the map's parameter names; ``target`` (N,)
    a tree's target of each pose (the point is on its frame); ``held_intrinsics`` (A, C_k)
    when the fit held intrinsics of known covariance (:func:`held_image_cov`); ``boards`` the
    board (a tree's per target) whose corners a new image's RMS is over (:func:`image_error`);
    ``detection`` (N,) [px^2] each pose's image's corners' mean predicted variance, where the
    image is at hand (:func:`image_error`)."""
    fns = PoseFunctions(model, Q, point, kind, board_centre, target, boards)
    x = np.asarray(x, float)
    P, Jp_a, Jr_a, Ju = sensitivities(fns, x, free)
    N = len(Q)
    tool = radial(Jp_a, cov) * 1e3
    tool95 = p95(Jp_a, cov) * 1e3
    rot = np.degrees(radial(Jr_a, cov))
    target = None if Ju is None else radial(Ju, cov)
    if target is not None and held_intrinsics is not None:
        Cu = np.einsum("nkf,fg,nlg->nkl", Ju, cov, Ju) + held_image_cov(
            Ju, fns.pixels_by_intrinsics(x), held_intrinsics)
        target = np.sqrt(np.maximum(np.trace(Cu, axis1=1, axis2=2), 0.0))
    unseen = [[] for _ in range(N)]
    if unseen_directions and names is not None:
        index = {nm: i for i, nm in enumerate(names)}
        A = _rigid_rows(P)
        Ap = np.linalg.pinv(A)
        for fixed, combo in unseen_directions.items():
            if fixed not in index or fixed.split(".")[0] in NOT_GEOMETRY:
                continue
            d = np.zeros_like(x)
            d[index[fixed]] = 1.0
            for nm, c in combo.items():
                if nm in index:
                    d[index[nm]] += c
            Ta, Tb = fns.frames(x + STEP * d), fns.frames(x - STEP * d)
            disp = ((Ta[:, :3, 3] - Tb[:, :3, 3]) / (2 * STEP)).reshape(-1)
            disp_a = (disp - A @ (Ap @ disp)).reshape(N, 3)
            # m per m (= mm per mm) or m per rad (= mm per mrad) of the fixed parameter
            per = np.linalg.norm(disp_a, axis=1)
            for i in np.flatnonzero(per > UNSEEN_MIN):
                unseen[i].append((fixed, float(per[i])))
    tool_cov = np.einsum("nkf,fg,nlg->nkl", Jp_a, cov, Jp_a)
    exp_mm = exp95 = exp_px = exp95_px = pooled = None
    if pose_noise is not None:
        Cp = np.asarray(pose_noise.point_cov, float)
        exp_mm = np.sqrt(tool ** 2 + max(np.trace(Cp), 0.0) * 1e6)
        exp95 = p95(Jp_a, cov, extra=Cp) * 1e3
        pooled = pooled_p95(Jp_a, cov, Cp) * 1e3
        if target is not None and pose_noise.twist_cov is not None:
            exp_px, exp95_px = image_error(fns, x, free, cov, pose_noise, held_intrinsics,
                                           detection=detection)
    return TaskAccuracy(tool, tool_cov, tool95, rot, target, unseen, dict(unseen_text or {}),
                        point.describe("tree" if fns.tree is not None else model.mount.name,
                                       kind),
                        f"the sensor's frame '{fns.tree.sensor_frame}'"
                        if fns.tree is not None and fns.tree.carried else "the robot's base",
                        exp_mm, exp95, exp_px, pooled, expected_p95_px=exp95_px)
