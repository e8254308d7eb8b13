"""Denavit-Hartenberg parameters from joint axis lines (pure numpy).

Conventions
-----------
Classic D-H (the paper's Eq. 1), one row per joint i = 1..n::

    frame_i = frame_{i-1} . Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) [Ry(beta_i)]

``z_{i-1}`` is joint i's axis, ``x_i`` the common normal of ``z_{i-1}`` and ``z_i``; the last
frame's z is the tool frame's z. ``Ry(beta_i)`` is Hayati's extra rotation, used only on rows
asked for (consecutive axes that are parallel), where ``d_i`` is then held at a given value
instead of being measured: near parallel axes make the foot of the common normal, hence
``d_i``, jump by metres for a micro-radian tilt.

Modified D-H (Craig), one row per joint plus one for the tool frame::

    frame_i = frame_{i-1} . Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i + q_i) Tz(d_i)

``z_i`` is joint i's axis. This is how Franka publishes the Panda.

Choices where the geometry leaves one (documented so that tables are reproducible):

* frame 0: z along joint 1's axis, origin at the foot of the base frame's origin on that axis,
  x = the base frame's x projected onto the plane normal to z;
* the sign of each x (either way along the common normal, for intersecting axes) is the one
  closest to the previous x, so a straight arm at its zero pose gets theta = 0;
* parallel (or coincident) consecutive axes: the common normal passes through the previous
  frame's origin (d = 0 in classic D-H); coincident axes keep the previous x;
* the transforms that remain between the root frame and frame 0 and between the last D-H frame
  and the tool frame are returned, so that :meth:`DHTable.forward` is exact.

:func:`dh_from_axes` is the paper's Table 4 reading for measured axes (docs/spec.md section 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError

PARALLEL_TOL = 1e-6
"""sin(angle) [rad] below which two axis directions count as parallel in model extraction."""

_EPS = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _angle_about(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle [rad] turning a into b right-handedly about axis (a, b normal to axis)."""
    return float(np.arctan2(np.dot(np.cross(a, b), axis), np.dot(a, b)))


def _rot(axis: str, t: float) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def _trans(axis: str, v: float) -> np.ndarray:
    T = np.eye(4)
    T["xyz".index(axis), 3] = v
    return T


def _frame(origin: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


def _closest_points(p1, u1, p2, u2):
    """Feet of the common normal of two non-parallel lines (point, unit direction)."""
    w = p2 - p1
    b = float(np.dot(u1, u2))
    d1, d2 = float(np.dot(u1, w)), float(np.dot(u2, w))
    den = 1.0 - b * b
    t1 = (d1 - b * d2) / den
    t2 = (b * d1 - d2) / den
    return p1 + t1 * u1, p2 + t2 * u2


def _project_on_line(p, origin, u):
    return origin + np.dot(p - origin, u) * u


def _perpendicular_part(v, z):
    return v - np.dot(v, z) * z


@dataclass(frozen=True)
class DHTable:
    """A D-H table with the transforms that make its forward kinematics exact."""

    convention: str
    """'classic' or 'modified'."""
    theta: np.ndarray
    """Joint angle offsets [rad] (modified: the last row is the tool frame's fixed theta)."""
    d: np.ndarray
    """Offsets along z [m]."""
    a: np.ndarray
    """Lengths along x [m] (modified: a_{i-1} of row i)."""
    alpha: np.ndarray
    """Twists [rad] (modified: alpha_{i-1} of row i)."""
    beta: np.ndarray
    """Hayati's rotation about y [rad] (classic only); nan where not used."""
    labels: tuple[str, ...]
    """Row names: joint names, and 'tool' for the modified table's last row."""
    root_T_frame0: np.ndarray = field(default_factory=lambda: np.eye(4))
    """Frame 0 in the root frame [m]."""
    frameN_T_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    """The tool frame in the last D-H frame [m]; identity when the tool frame is D-H-compliant."""
    prismatic: tuple = ()
    """Per joint row, True for a prismatic joint: its value adds to d [m] instead of theta."""

    @property
    def n_joints(self) -> int:
        return len(self.theta) - (1 if self.convention == "modified" else 0)

    def link(self, i: int, q: float = 0.0) -> np.ndarray:
        """Transform of row i at joint value q [rad; m for a prismatic joint: along z]."""
        th, d, a, al = self.theta[i], self.d[i], self.a[i], self.alpha[i]
        if i < len(self.prismatic) and self.prismatic[i]:
            d, q = d + q, 0.0
        if self.convention == "classic":
            T = _rot("z", th + q) @ _trans("z", d) @ _trans("x", a) @ _rot("x", al)
            if np.isfinite(self.beta[i]):
                T = T @ _rot("y", self.beta[i])
            return T
        return _rot("x", al) @ _trans("x", a) @ _rot("z", th + q) @ _trans("z", d)

    def forward(self, q: np.ndarray) -> np.ndarray:
        """root_T_tool (4, 4) [m] at joint values q (n,)."""
        q = np.asarray(q, float)
        T = self.root_T_frame0.copy()
        for i in range(len(self.theta)):
            T = T @ self.link(i, q[i] if i < self.n_joints else 0.0)
        return T @ self.frameN_T_tool

    def rows(self) -> list[dict]:
        """The table as dicts (SI units), for reports."""
        out = []
        for i, lab in enumerate(self.labels):
            row = {"row": lab, "theta": float(self.theta[i]), "d": float(self.d[i]),
                   "a": float(self.a[i]), "alpha": float(self.alpha[i])}
            if np.isfinite(self.beta[i]):
                row["beta"] = float(self.beta[i])
            out.append(row)
        return out


def dh_from_lines(points: np.ndarray, dirs: np.ndarray, root_T_base: np.ndarray,
                  root_T_tool: np.ndarray, labels: tuple[str, ...], convention: str = "classic",
                  hayati_rows: np.ndarray | None = None, hayati_d: np.ndarray | None = None,
                  parallel_tol: float = PARALLEL_TOL, prismatic=()) -> DHTable:
    """D-H table of joint axis lines (n points and unit directions, root frame, zero pose).

    ``root_T_base`` fixes frame 0's x and origin (see the module notes), ``root_T_tool`` the
    last frame. ``hayati_rows`` (classic only, bool (n,)) marks rows computed with Hayati's beta
    and ``d`` held at ``hayati_d`` (default 0). ``prismatic`` (bool per joint): joints whose
    value is a slide along their line (the table's d then carries it).
    """
    P = np.asarray(points, float)
    U = np.array([_unit(np.asarray(u, float)) for u in dirs])
    n = len(P)
    tool_o, tool_x, tool_z = root_T_tool[:3, 3], root_T_tool[:3, 0], root_T_tool[:3, 2]
    # frame 0
    z0 = U[0]
    o0 = _project_on_line(root_T_base[:3, 3], P[0], z0)
    x0 = _perpendicular_part(root_T_base[:3, 0], z0)
    if np.linalg.norm(x0) < 1e-9:
        x0 = _perpendicular_part(root_T_base[:3, 1], z0)
    frame0 = _frame(o0, _unit(x0), z0)
    lines_p = list(P) + [tool_o]
    lines_u = list(U) + [_unit(tool_z)]
    if convention == "classic":
        table = _classic(frame0, lines_p, lines_u, n, tool_x, hayati_rows, hayati_d, parallel_tol)
    elif convention == "modified":
        table = _modified(frame0, lines_p, lines_u, n, tool_x, parallel_tol)
    else:
        raise ModelError(f"convention must be 'classic' or 'modified', not {convention!r}")
    theta, d, a, alpha, beta, last = table
    rows = len(theta)
    labs = tuple(labels) + (("tool",) if convention == "modified" else ())
    assert len(labs) == rows
    frameN_T_tool = np.linalg.inv(last) @ root_T_tool
    return DHTable(convention, np.array(theta), np.array(d), np.array(a), np.array(alpha),
                   np.array(beta), labs, frame0, frameN_T_tool,
                   tuple(bool(b) for b in prismatic))


def _aligned(x: np.ndarray, previous: np.ndarray) -> np.ndarray:
    return -x if np.dot(x, previous) < -1e-9 else x


def _classic(frame0, lines_p, lines_u, n, tool_x, hayati_rows, hayati_d, tol):
    theta, d, a, alpha, beta = [], [], [], [], []
    F = frame0
    for i in range(n):
        o_prev, x_prev, z_prev = F[:3, 3], F[:3, 0], F[:3, 2]
        p2, z = lines_p[i + 1], lines_u[i + 1]
        last = i == n - 1
        if hayati_rows is not None and hayati_rows[i] and not last:
            dh = 0.0 if hayati_d is None else float(hayati_d[i])
            c = o_prev + dh * z_prev
            t = np.dot(c - p2, z_prev) / np.dot(z, z_prev)
            foot2 = p2 + t * z
            gap = foot2 - c
            x = _aligned(_unit(gap), x_prev) if np.linalg.norm(gap) > 1e-12 else x_prev
            y = np.cross(z_prev, x)
            bt = float(np.arcsin(np.clip(np.dot(z, x), -1.0, 1.0)))
            al = float(np.arctan2(-np.dot(z, y), np.dot(z, z_prev)))
            th = _angle_about(x_prev, x, z_prev)
            theta.append(th)
            d.append(dh)
            a.append(float(np.dot(gap, x)))
            alpha.append(al)
            beta.append(bt)
            R = np.column_stack([x, y, z_prev])
            F = np.eye(4)
            F[:3, :3] = R @ _rot("x", al)[:3, :3] @ _rot("y", bt)[:3, :3]
            F[:3, 3] = foot2
            continue
        s = np.linalg.norm(np.cross(z_prev, z))
        if s > tol:
            foot1, foot2 = _closest_points(o_prev, z_prev, p2, z)
            x = _aligned(_unit(np.cross(z_prev, z)), x_prev)
        else:
            foot1 = _project_on_line(p2 if last else o_prev, o_prev, z_prev)
            if last:
                foot2 = p2
            else:
                foot2 = _project_on_line(foot1, p2, z)
            gap = _perpendicular_part(foot2 - foot1, z_prev)
            if np.linalg.norm(gap) > 1e-12:
                x = _aligned(_unit(gap), x_prev)
            elif last:
                x = _unit(_perpendicular_part(tool_x, z))
            else:
                x = x_prev
        theta.append(_angle_about(x_prev, x, z_prev))
        d.append(float(np.dot(foot1 - o_prev, z_prev)))
        a.append(float(np.dot(foot2 - foot1, x)))
        alpha.append(_angle_about(z_prev, z, x))
        beta.append(np.nan)
        F = _frame(foot2, x, z)
    return theta, d, a, alpha, beta, F


def _modified(frame0, lines_p, lines_u, n, tool_x, tol):
    theta, d, a, alpha = [], [], [], []
    # frame 0 lies on joint 1's axis: alpha_0 = a_0 = 0 and Q_1 = origin of frame 0
    x_prev, o_prev = frame0[:3, 0], frame0[:3, 3]
    q_foot = o_prev.copy()  # where x_{i-1} meets axis i
    x_in = x_prev  # x_{i-1}
    al_in, a_in = 0.0, 0.0
    for i in range(n + 1):
        z = lines_u[i]  # axis i+1 (tool z for i = n)
        if i < n:
            p_next, z_next = lines_p[i + 1], lines_u[i + 1]
            s = np.linalg.norm(np.cross(z, z_next))
            if s > tol:
                o_i, foot_next = _closest_points(q_foot, z, p_next, z_next)
                x = _aligned(_unit(np.cross(z, z_next)), x_in)
            else:
                o_i = q_foot
                foot_next = _project_on_line(o_i, p_next, z_next)
                gap = foot_next - o_i
                x = _aligned(_unit(gap), x_in) if np.linalg.norm(gap) > 1e-12 else _unit(
                    _perpendicular_part(x_in, z))
        else:
            o_i = lines_p[n]
            x = _unit(_perpendicular_part(tool_x, z))
        alpha.append(al_in)
        a.append(a_in)
        theta.append(_angle_about(x_in, x, z))
        d.append(float(np.dot(o_i - q_foot, z)))
        if i < n:
            al_in = _angle_about(z, z_next, x)
            a_in = float(np.dot(foot_next - o_i, x))
            q_foot = foot_next
            x_in = x
        last = _frame(o_i, x, z)
    return theta, d, a, alpha, [np.nan] * (n + 1), last


def dh_from_axes(points: np.ndarray, dirs: np.ndarray, parallel_tol: float = 1e-3) -> np.ndarray:
    """The paper's Table 4 from measured joint axis lines (docs/spec.md section 3).

    ``points`` and ``dirs`` (n, 3) give a point on each axis and its direction, in any one frame
    [m]. Row i (n - 1 rows) describes axes i and i + 1:

    * ``alpha`` = acos(dirs[i] . dirs[i+1]) [rad], in [0, pi], for the directions as given;
    * ``a`` = length of their common perpendicular [m];
    * ``d`` = signed offset along dirs[i] from the foot of the perpendicular to axis i - 1 to the
      foot of the perpendicular to axis i + 1, both on axis i [m]; nan for the first row.

    Parallel axes (angle below ``parallel_tol`` [rad]) have no unique perpendicular: it is taken
    through the foot of the previous perpendicular on axis i (through ``points[0]`` for the first
    axis), so that pair contributes d = 0, and ``a`` is the distance between the lines. Finite
    for every input with non-zero directions.
    """
    P = np.asarray(points, float)
    U = np.asarray(dirs, float)
    if P.shape != U.shape or P.ndim != 2 or P.shape[1] != 3 or len(P) < 2:
        raise ModelError("points and dirs must both be (n, 3) with n >= 2")
    norms = np.linalg.norm(U, axis=1)
    if np.any(norms < _EPS) or not np.all(np.isfinite(P)) or not np.all(np.isfinite(U)):
        raise ModelError("every direction must be finite and non-zero, every point finite")
    U = U / norms[:, None]
    n = len(P)
    out = np.full((n - 1, 3), np.nan)
    incoming = P[0].copy()  # foot on axis i of the perpendicular from axis i-1
    for i in range(n - 1):
        c = float(np.clip(np.dot(U[i], U[i + 1]), -1.0, 1.0))
        s = np.linalg.norm(np.cross(U[i], U[i + 1]))
        if s < np.sin(parallel_tol):
            f1 = incoming
            f2 = _project_on_line(f1, P[i + 1], U[i + 1])
        else:
            f1, f2 = _closest_points(P[i], U[i], P[i + 1], U[i + 1])
        out[i, 0] = np.arccos(c)
        out[i, 1] = np.linalg.norm(f2 - f1)
        if i > 0:
            out[i, 2] = np.dot(f1 - incoming, U[i])
        incoming = f2
    return out


# ------------------------------------------------------------------------------------------------
# Tables of a kinematic model
# ------------------------------------------------------------------------------------------------


def parallel_pairs(dirs: np.ndarray, tol: float = PARALLEL_TOL) -> np.ndarray:
    """bool (n,): row i's axes (joint i and joint i + 1) are parallel; the last row is False."""
    U = np.asarray(dirs, float)
    out = np.zeros(len(U), dtype=bool)
    for i in range(len(U) - 1):
        out[i] = np.linalg.norm(np.cross(_unit(U[i]), _unit(U[i + 1]))) < tol
    return out


def dh_table(kinematics, convention: str = "classic", base_frame: str | None = None,
             hayati: np.ndarray | None = None, hayati_d: np.ndarray | None = None) -> DHTable:
    """D-H table of a :class:`pincal.model.chain.KinematicModel` at its zero pose.

    ``base_frame`` (default: the root frame) sets frame 0's x; the last frame follows the model's
    tool frame. ``hayati`` (classic only) marks rows to express with Hayati's beta, ``d`` held at
    ``hayati_d``.
    """
    pts, dirs = kinematics.joint_axes()
    root_T_base = (np.eye(4) if base_frame is None
                   else kinematics.frame_placement(base_frame))
    root_T_tool = kinematics.frame_placement(kinematics.tool_frame)
    return dh_from_lines(pts, dirs, root_T_base, root_T_tool, kinematics.joint_names,
                         convention, hayati, hayati_d,
                         prismatic=[c.kind == "prismatic" for c in kinematics.chain])


def dh_offsets(nominal, corrected, base_frame: str | None = None,
               convention: str = "classic", nominal_view: dict | None = None
               ) -> dict[str, np.ndarray]:
    """D-H view of a model's corrections: corrected minus nominal, row by row.

    Classic: rows whose nominal axes are parallel are expressed with Hayati's beta (d held at
    the nominal value, so ``delta_d`` is 0 there and ``delta_beta`` carries the tilt); elsewhere
    ``delta_beta`` is nan. Modified (Craig): the plain differences (beta all nan). Keys: theta,
    d, a, alpha, beta [rad, m], plus ``hayati`` (bool) and the two tables. ``nominal_view``:
    :func:`nominal_dh_view` of ``nominal``, when several corrected models are compared with it.
    """
    wrap = lambda v: (v + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    if convention == "modified":
        nom = dh_table(nominal, "modified", base_frame)
        cor = dh_table(corrected, "modified", base_frame)
        return {"theta": wrap(cor.theta - nom.theta), "d": cor.d - nom.d, "a": cor.a - nom.a,
                "alpha": wrap(cor.alpha - nom.alpha), "beta": np.full(len(nom.theta), np.nan),
                "hayati": np.zeros(len(nom.theta), dtype=bool), "nominal": nom,
                "corrected": cor}
    nv = nominal_view or nominal_dh_view(nominal, base_frame)
    nom, hay, nom_h = nv["table"], nv["hayati"], nv["hayati_table"]
    cor = dh_table(corrected, "classic", base_frame, hayati=hay, hayati_d=nom.d)
    beta = np.where(hay, cor.beta - np.nan_to_num(nom_h.beta), np.nan)
    return {"theta": wrap(cor.theta - nom_h.theta), "d": cor.d - nom_h.d, "a": cor.a - nom_h.a,
            "alpha": wrap(cor.alpha - nom_h.alpha), "beta": beta, "hayati": hay,
            "nominal": nom_h, "corrected": cor}


def nominal_dh_view(nominal, base_frame: str | None = None) -> dict:
    """What :func:`dh_offsets` (classic) needs of the nominal model: its table, the rows
    expressed with Hayati's beta (nominal axes parallel) and its table with them."""
    nom = dh_table(nominal, "classic", base_frame)
    _, dirs = nominal.joint_axes()
    hay = parallel_pairs(dirs)
    return {"table": nom, "hayati": hay,
            "hayati_table": dh_table(nominal, "classic", base_frame, hayati=hay,
                                     hayati_d=nom.d)}

