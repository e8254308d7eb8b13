"""Non-geometric terms: what a joint-origin model cannot hold, as changes of the joint values.

A chain joint j's actual value is its reading plus a sum of terms, each a coefficient theta_k
times a known function of the readings::

    q_j(actual) = q_j + sum_k theta_k phi_k(q)

* ``compliance``: phi = tau_j(q), the torque gravity exerts about joint j's axis [N m]: from the
  URDF's inertias (Pinocchio's generalized gravity, the root frame's -z by default), theta the
  joint's compliance [rad/(N m)]; or, for a URDF without inertias, the torque of a unit weight
  (1 N) at a named frame's origin, one term per (joint, weight), theta lumping the weight's
  unknown mass with the compliance [rad/(N m) per N]; ``--payload KG`` adds a mass at the tool
  frame's origin to the inertias (the board, a bracket). The torque is evaluated at the readings
  with the nominal kinematics: the deflection (1e-4 .. 1e-3 rad) and the corrections (mm) change
  it by a part in a thousand, far below what the data resolve;
* ``harmonic``: phi = sin q_j, cos q_j, sin 2 q_j, cos 2 q_j (the joint's own reading):
  encoder eccentricity, gear error [rad, or m for a prismatic joint]. A fit's harmonics are
  judged over the range of readings its captures cover, [lo_j, hi_j] (``Term.range``): beyond
  it phi is held at its value at the nearer end, q_j clipped to the range. A harmonic fitted
  on part of a turn is told from the joint's zero and its neighbours' geometry only there; its
  period carried on past the range is no measurement (a UR10's elbow harmonic of 0.3 degrees
  fitted on elbow > 0 changed sign below it: 6.4 mm at another day's poses where nominal is
  1.1 mm), and held it keeps what the captures saw at the edge. A compliance's torque is a
  physical law and goes on as it is.
* ``lateral`` (revolute joints): the joint bends across its axis. Its frame after the motion
  turns by theta_k phi_k about each of two unit vectors b_1, b_2 across the axis a (fixed in
  that frame: b_1 = a x e normalised, e the frame axis least along a; b_2 = a x b_1), phi_k =
  b_k . M_j(q), the moment gravity exerts through the joint about its origin in its own frame
  [N m] (:meth:`pincal.model.chain.KinematicModel.gravity_moments`, from the inertias, or of a
  unit weight at a frame, as for compliance). Unlike the others these are no change of a joint
  value: every frame the joint carries moves by the world twist xi = sum_k Ad(root_T_j(q))
  (0, b_k) theta_k phi_k(q) (root_T_j with the nominal kinematics at the readings, as the
  torques are), root_T_frame(actual) = exp(xi) . root_T_frame; its columns are
  Jl(xi) Ad(root_T_j) (0, b_k) phi_k with Jl exp's left Jacobian (:meth:`TermSet.lateral`).

A change dq_j of joint j is a turn about its axis a right after its placement and before its
motion (the motion about an axis commutes with a turn about it): the placement's correction x_j
followed by exp((0, a) dq_j) (revolute; (a, 0) prismatic). So the tool's world twist per unit
theta_k is the kinematic regressor's column for a right change of joint j's placement along
(0, a), Jraw_j (0, a) = J_j Jexp6(x_j)^-1 (0, a), times phi_k(q) (:mod:`pincal.model.predict`).

The terms' values are written to ``OUT/compensation.yaml`` with this formula; calibrated.urdf
holds the geometric part only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

HARMONICS = ("sin1", "cos1", "sin2", "cos2")
LATERAL = ("lat1", "lat2")
"""Lateral compliance's two directions across a joint's axis (:func:`lateral_axes`)."""
MODELS = ("geometric", "compliance", "lateral", "harmonic", "full", "auto")
BLOCKS = ("compliance", "lateral", "harmonic")
"""The terms' blocks, in the parameter vector's order."""


@dataclass(frozen=True)
class Term:
    """One coefficient: its joint (chain index and name), its kind, and its weight frame."""

    joint: int
    joint_name: str
    kind: str
    """'compliance', one of :data:`LATERAL` or one of :data:`HARMONICS`."""
    weight: str | None = None
    """Compliance (joint or lateral) from a unit weight at this frame (None: the URDF's
    inertias)."""
    range: tuple[float, float] | None = None
    """A harmonic's (lo, hi) [rad or m]: the readings of its joint the fit's captures cover,
    phi's argument clipped to it (module docstring); None: unbounded (a simulated truth)."""

    @property
    def block(self) -> str:
        return ("compliance" if self.kind == "compliance" else
                "lateral" if self.kind in LATERAL else "harmonic")

    @property
    def label(self) -> str:
        at = f"@{self.weight}" if self.weight else ""
        if self.kind == "compliance":
            return self.joint_name + at
        return f"{self.joint_name}.{self.kind}" + (at if self.kind in LATERAL else "")

    @property
    def name(self) -> str:
        return f"{self.block}.{self.label}"


@dataclass
class TermSet:
    """The non-geometric terms of a fit, and the functions phi they multiply."""

    terms: tuple[Term, ...]
    gravity: tuple = (0.0, 0.0, -1.0)
    """Gravity's direction in the root frame (unit)."""
    payload: float = 0.0
    """[kg] A mass at the tool frame's origin (the board, a marker's bracket) beside the URDF's
    inertias, for compliance from inertias."""
    tool_frame: str = ""
    scales: tuple = ()
    """Per term, the largest |phi| over the fit's rows (1 for a harmonic): a coefficient's
    std times it is the joint angle it leaves uncertain (the identifiability's precision)."""
    near_zero: tuple = ()
    """((joint, its largest |torque| [N m, or per unit weight]), ...): joints left out of the
    default compliance as their gravity torque stays near zero (:func:`gravity_joints`)."""
    _memo: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.terms)

    @property
    def joints(self) -> np.ndarray:
        """Chain index of each term (K,)."""
        return np.array([t.joint for t in self.terms], int)

    @property
    def has_lateral(self) -> bool:
        return any(t.kind in LATERAL for t in self.terms)

    def blocks(self) -> list[tuple[str, tuple[str, ...]]]:
        """[(block name, labels)] in :data:`BLOCKS` order."""
        out = []
        for b in BLOCKS:
            labels = tuple(t.label for t in self.terms if t.block == b)
            if labels:
                out.append((b, labels))
        return out

    def ordered(self) -> TermSet:
        """The same terms in :meth:`blocks` order (the parameter vector's)."""
        order = [k for b in BLOCKS for k, t in enumerate(self.terms) if t.block == b]
        scales = tuple(self.scales[k] for k in order) if self.scales else ()
        out = TermSet(tuple(self.terms[k] for k in order), self.gravity, self.payload,
                      self.tool_frame, scales, self.near_zero)
        out._memo = {key: phi[:, order] for key, phi in self._memo.items()}
        return out

    def basis(self, kin, joint_values: np.ndarray) -> np.ndarray:
        """phi (N, K) at the readings (kept for the next question at the same ones)."""
        Q = np.ascontiguousarray(joint_values, dtype=float)
        key = (Q.shape, Q.tobytes())
        if key in self._memo:
            return self._memo[key]
        N = len(Q)
        out = np.zeros((N, len(self.terms)))
        inertial = [k for k, t in enumerate(self.terms) if t.kind == "compliance"
                    and t.weight is None]
        weighted = [k for k, t in enumerate(self.terms) if t.kind == "compliance"
                    and t.weight is not None]
        g = np.asarray(self.gravity, float)
        if inertial:
            tau = kin.gravity_torques(Q, 9.81 * g)
            if self.payload:
                tau = tau + 9.81 * self.payload * kin.weight_torques(
                    Q, [self.tool_frame or kin.tool_frame], g)[:, :, 0]
            for k in inertial:
                out[:, k] = tau[:, self.terms[k].joint]
        if weighted:
            frames = sorted({self.terms[k].weight for k in weighted})
            tau = kin.weight_torques(Q, frames, g)
            for k in weighted:
                t = self.terms[k]
                out[:, k] = tau[:, t.joint, frames.index(t.weight)]
        for k, t in enumerate(self.terms):
            if t.kind in HARMONICS:
                n = 2.0 if t.kind.endswith("2") else 1.0
                f = np.sin if t.kind.startswith("sin") else np.cos
                q = Q[:, t.joint] if t.range is None else np.clip(Q[:, t.joint], *t.range)
                out[:, k] = f(n * q)
        lateral = [k for k, t in enumerate(self.terms) if t.kind in LATERAL]
        if lateral:
            B = lateral_axes(kin)
            if any(self.terms[k].weight is None for k in lateral):
                M = kin.gravity_moments(Q, 9.81 * g)
                if self.payload:
                    M = M + 9.81 * self.payload * kin.weight_moments(
                        Q, [self.tool_frame or kin.tool_frame], g)[:, :, 0]
            frames = sorted({self.terms[k].weight for k in lateral} - {None})
            Mw = kin.weight_moments(Q, frames, g) if frames else None
            for k in lateral:
                t = self.terms[k]
                b = B[t.joint, LATERAL.index(t.kind)]
                m = M[:, t.joint] if t.weight is None else Mw[:, t.joint,
                                                             frames.index(t.weight)]
                out[:, k] = m @ b
        if len(self._memo) > 8:
            self._memo.clear()
        self._memo[key] = out
        return out

    def deltas(self, kin, joint_values: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The joint values' changes (N, n) = sum_k theta_k phi_k(q) on each term's joint."""
        Q = np.asarray(joint_values, float)
        if not len(self.terms):
            return np.zeros_like(Q)
        return self.deltas_from(self.basis(kin, Q), theta, Q.shape[1])

    def deltas_from(self, phi: np.ndarray, theta: np.ndarray, n: int) -> np.ndarray:
        """:meth:`deltas` from the basis phi (N, K) already at hand, for a chain of n joints
        (lateral terms change no joint value: :meth:`lateral`)."""
        d = np.zeros((phi.shape[0], n))
        on = np.array([t.kind not in LATERAL for t in self.terms], float)
        np.add.at(d.T, self.joints, (phi * (np.asarray(theta, float) * on)[None, :]).T)
        return d

    def lateral(self, kin, joint_values: np.ndarray, theta: np.ndarray, frame: str):
        """The lateral terms' effect on ``frame`` (module docstring): (E (N, 4, 4) = exp(xi),
        W (N, 6, K) its world-twist columns per coefficient, zero for the other terms), or
        None without lateral terms. E left-multiplies root_T_frame."""
        if not self.has_lateral:
            return None
        Q = np.ascontiguousarray(joint_values, dtype=float)
        key = ("lateral", frame, Q.shape, Q.tobytes())
        V = self._memo.get(key)
        if V is None:
            V = self._lateral_twists(kin, Q, frame)
            self._memo[key] = V
        xi = V @ np.asarray(theta, float)  # (N, 6)
        from .chain import exp6, jexp6

        E = np.array([exp6(v) for v in xi]).reshape(-1, 4, 4)
        W = np.array([jexp6(-v) for v in xi]).reshape(-1, 6, 6) @ V  # Jl(xi) = Jr(-xi)
        return E, W

    def _lateral_twists(self, kin, Q: np.ndarray, frame: str) -> np.ndarray:
        """V (N, 6, K): the world twist of ``frame`` per unit lateral coefficient,
        Ad(root_T_j(q)) (0, b_k) phi_k(q) for a joint j that carries the frame."""
        phi = self.basis(kin, Q)
        V = np.zeros((len(Q), 6, len(self.terms)))
        carries = kin.supports(frame)
        T = kin.joint_frames_at(Q)
        B = lateral_axes(kin)
        for k, t in enumerate(self.terms):
            if t.kind not in LATERAL or not carries[t.joint]:
                continue
            R, p = T[:, t.joint, :3, :3], T[:, t.joint, :3, 3]
            w = R @ B[t.joint, LATERAL.index(t.kind)]
            V[:, :3, k] = np.cross(p, w) * phi[:, k][:, None]
            V[:, 3:, k] = w * phi[:, k][:, None]
        return V

    def to_dict(self) -> dict:
        return {"gravity": list(self.gravity), "scales": list(self.scales),
                "payload_kg": self.payload, "payload_frame": self.tool_frame,
                "terms": [{"name": t.name, "joint": t.joint_name, "kind": t.kind,
                           "weight": t.weight,
                           **({} if t.range is None else {"range": list(t.range)})}
                          for t in self.terms]}

    @classmethod
    def from_dict(cls, d: dict, kin) -> TermSet:
        names = list(kin.joint_names)
        return cls(tuple(Term(names.index(t["joint"]), t["joint"], t["kind"], t.get("weight"),
                              None if t.get("range") is None
                              else (float(t["range"][0]), float(t["range"][1])))
                         for t in d["terms"]), tuple(d.get("gravity", (0.0, 0.0, -1.0))),
                   float(d.get("payload_kg", 0.0)), str(d.get("payload_frame", "")),
                   tuple(d.get("scales", ())))


def lateral_axes(kin) -> np.ndarray:
    """(n, 2, 3) per chain joint, the two unit vectors across its axis a in its own frame that
    lateral compliance turns about: b_1 = a x e / |a x e| (e the frame axis least along a),
    b_2 = a x b_1."""
    out = np.zeros((kin.n, 2, 3))
    for k, cj in enumerate(kin.chain):
        a = np.asarray(cj.axis, float)
        a = a / np.linalg.norm(a)
        e = np.eye(3)[int(np.argmin(np.abs(a)))]
        b1 = np.cross(a, e)
        b1 /= np.linalg.norm(b1)
        out[k] = b1, np.cross(a, b1)
    return out


MOVING_RAD = 1e-3
"""[rad or m] A joint whose readings spread less than this over the capture does not move."""


def moving_joints(kin, joint_values: np.ndarray) -> list[int]:
    """Chain joints whose readings vary over the rows (a turntable held still is not one)."""
    Q = np.asarray(joint_values, float)
    return [k for k in range(kin.n) if Q.shape[0] and np.ptp(Q[:, k]) > MOVING_RAD]


def default_joints(kin, joint_values: np.ndarray, count: int = 3) -> list[int]:
    """The chain joints that take the terms by default: the first ``count`` revolute joints
    that move over the capture (an arm's shoulder and elbow: S, L, U; the ones whose deflection
    the tool feels most); on a tree every revolute joint that moves (a torso's joints carry
    both arms, each arm's its own)."""
    revolute = [k for k in moving_joints(kin, joint_values) if kin.chain[k].kind != "prismatic"
                and getattr(kin.chain[k], "follows", None) is None]  # a mimic has no value
    return revolute if getattr(kin, "is_tree", False) else revolute[:count]


NEAR_ZERO_TORQUE = 0.005
"""A joint whose gravity torque stays below this share of the largest joint's over the
captured poses takes no compliance by default (a vertical or nearly vertical axis: a torso's
yaw, an arm's base; its compliance would be an offset the data cannot tell from its zero)."""


def gravity_joints(kin, probe, phi: np.ndarray) -> tuple[list[int], list[tuple[str, float]]]:
    """The default joints of the compliance terms: of ``probe``'s (its compliance terms on the
    default joints, phi (N, K) their torques on the rows: [N m], or per unit weight), those
    whose torque reaches :data:`NEAR_ZERO_TORQUE` of the largest. Returns (chain indices,
    [(joint, its largest |torque|)] left out as near zero)."""
    big = {}
    for k, t in enumerate(probe.terms):
        if t.kind == "compliance":
            big[t.joint] = max(big.get(t.joint, 0.0), float(np.abs(phi[:, k]).max()))
    top = max(big.values(), default=0.0)
    keep = [j for j in big if top > 0 and big[j] >= NEAR_ZERO_TORQUE * top]
    return keep, [(kin.chain[j].name, big[j]) for j in big if j not in keep]


def default_weights(kin, joint_values: np.ndarray) -> tuple[str, ...]:
    """Unit-weight frames for a URDF without inertias: the origins of the third and fifth
    joints that move (an arm's elbow and wrist centre), or the tool frame on a shorter
    chain; on a tree one unknown point mass per segment: at every moving joint's origin after
    the first of each path (the segment before it ends there) and at each end frame (the
    targets, the sensor's frame): each (joint, weight) pair whose weight hangs from the joint
    is a coefficient, the compliance times that segment's mass."""
    moving = moving_joints(kin, joint_values)
    names = [kin.chain[k].name for k in moving]
    if getattr(kin, "is_tree", False):
        return tuple(names) + (kin.tool_frame, *kin.frames)
    if len(names) >= 5:
        return (names[2], names[4])  # Pinocchio names a joint's frame as the joint
    return (kin.tool_frame,)


def term_set(kin, joint_values: np.ndarray, model: str, joints=None, weights=None,
             gravity=(0.0, 0.0, -1.0), payload: float = 0.0, bounded: bool = True) -> TermSet:
    """The terms of ``--model`` (compliance; lateral: compliance and lateral compliance;
    harmonic; full: compliance and harmonic, on a tree lateral compliance too; geometric: none)
    on ``joints``
    (chain indices; default :func:`default_joints`, for compliance without those whose torque
    about their axis stays near zero, :func:`gravity_joints`). Compliance from the
    URDF's inertias when it has them, else from unit weights at ``weights`` (default
    :func:`default_weights`); a compliant joint whose torque does not vary over the rows (a
    vertical first axis) is left out (its compliance would be a constant offset: the
    geometry's). ``bounded``: each
    harmonic judged over the rows' range of its joint (module docstring); False for a
    simulated truth, whose harmonics go on."""
    if model == "geometric":
        return TermSet((), tuple(gravity))
    js = list(default_joints(kin, joint_values) if joints is None else joints)
    terms, columns, near_zero = [], [], []
    Q = np.ascontiguousarray(joint_values, dtype=float)
    if model in ("compliance", "lateral", "full"):
        inertial = kin.chain_mass() > 0 and weights is None
        ws = [None] if inertial else list(weights or default_weights(kin, joint_values))
        # lateral; and full on a tree (compliance, lateral and the harmonics)
        bend = model == "lateral" or (model == "full" and getattr(kin, "is_tree", False))
        kinds = ("compliance", *LATERAL) if bend else ("compliance",)
        gj = js
        if joints is None:  # by default the joints gravity turns (none with a vertical axis)
            cprobe = TermSet(tuple(Term(j, kin.chain[j].name, "compliance", w)
                                   for j in js for w in ws), tuple(gravity),
                             payload if inertial else 0.0, kin.tool_frame)
            gj, near_zero = gravity_joints(kin, cprobe, cprobe.basis(kin, joint_values))
        # a lateral bend is no turn about the axis: a vertical joint's bearing still tilts
        probe = TermSet(tuple(Term(j, kin.chain[j].name, kind, w)
                              for kind in kinds for j in (gj if kind == "compliance" else js)
                              for w in ws
                              if kind == "compliance" or kin.chain[j].kind != "prismatic"),
                        tuple(gravity), payload if inertial else 0.0, kin.tool_frame)
        phi = probe.basis(kin, joint_values)
        scale = np.abs(phi).max() if phi.size else 0.0
        for k, t in enumerate(probe.terms):
            if scale > 0 and np.std(phi[:, k]) > 1e-3 * scale:
                terms.append(t)
                columns.append(phi[:, k])
    if model in ("harmonic", "full"):
        span = {j: ((float(Q[:, j].min()), float(Q[:, j].max())) if bounded and len(Q) else None)
                for j in js}
        harmonic = TermSet(tuple(Term(j, kin.chain[j].name, h, None, span[j])
                                 for j in js for h in HARMONICS))
        terms += harmonic.terms
        columns += list(harmonic.basis(kin, Q).T)
    inertial = kin.chain_mass() > 0 and weights is None
    out = TermSet(tuple(terms), tuple(gravity), payload if inertial else 0.0, kin.tool_frame)
    phi = np.column_stack(columns) if columns else np.zeros((len(Q), 0))
    out._memo[(Q.shape, Q.tobytes())] = phi  # the torques computed once
    out.near_zero = tuple(near_zero)
    out.scales = tuple(float(max(np.abs(phi[:, k]).max(), 1e-12)) if phi.size else 1.0
                       for k in range(len(terms)))
    return out.ordered()
