"""The kinematic chain of a URDF arm, on Pinocchio: the only module that imports ``pinocchio``.

Conventions
-----------
* The robot's *root frame* (``base`` in ``camera_T_base``) is the URDF root link, which Pinocchio
  calls the universe frame. Fixed joints are folded by Pinocchio into the next movable joint's
  placement; only movable 1-DoF joints (revolute, continuous, prismatic) are parameters.
* The *chain* is the list of movable joints from the root to ``tool_frame``. Joints off the chain
  (fingers, say) sit at their neutral value.
* A *placement correction* of chain joint ``j`` is a twist ``x_j = (v [m], w [rad])`` (Pinocchio's
  Motion order: linear first) applied on the right of the joint's nominal placement:

      parent_M_j(x) = parent_M_j(nominal) . exp(x_j)

  so ``x_j`` is expressed in the joint's own frame before its motion. Since a URDF joint
  ``<origin>`` and Pinocchio's placement differ only by fixed joints folded in on the *left*, the
  corrected URDF origin is ``origin . exp(x_j)`` as well (see :mod:`pincal.outputs.urdf`).
* Twists of whole-body motions ("world twists") are left perturbations ``T -> exp(xi) T`` of
  poses given in the root frame, the convention of Pinocchio's kinematic regressors (WORLD).

Analytic derivatives
--------------------
``d/dx_j`` of the tool pose is Pinocchio's frame kinematic regressor (the variation of the frame's
placement for a right variation of every joint placement, WORLD-expressed) times ``Jexp6(x_j)``,
the right Jacobian of the exponential (``exp(x + dx) = exp(x) exp(Jexp6(x) dx)`` to first order).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import (
    FrameNotFound,
    InputError,
    JointNameError,
    MissingColumnError,
    ModelError,
    URDFError,
)
from .geometry import invert, inverts  # noqa: F401 - re-exported beside the SE(3) helpers

# --------------------------------------------------------------------------------------------
# SE(3) helpers on plain 4x4 arrays (Pinocchio behind the door)
# --------------------------------------------------------------------------------------------


def exp6(xi: np.ndarray) -> np.ndarray:
    """exp of a twist (v [m], w [rad]) as a 4x4 homogeneous matrix."""
    return pin.exp6(np.asarray(xi, dtype=float)).homogeneous


def log6(T: np.ndarray) -> np.ndarray:
    """log of a 4x4 rigid transform as a twist (v [m], w [rad])."""
    return np.array(pin.log6(_se3(T)).vector)


def jexp6(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian of exp6: exp(xi + d) = exp(xi) exp(jexp6(xi) d) to first order. (6, 6)."""
    return np.array(pin.Jexp6(np.asarray(xi, dtype=float)))


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint of a 4x4 transform on twists (v, w): Ad(T) xi = (T xi^ T^-1)v. (6, 6)."""
    return np.array(_se3(T).action)


def adjoints(T: np.ndarray) -> np.ndarray:
    """Adjoints (N, 6, 6) of transforms (N, 4, 4): [[R, [t]x R], [0, R]] on (v, w)."""
    T = np.asarray(T, dtype=float)
    R, t = T[:, :3, :3], T[:, :3, 3]
    tx = np.zeros_like(R)
    tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    tx[:, 1, 0], tx[:, 2, 0], tx[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    out = np.zeros((T.shape[0], 6, 6))
    out[:, :3, :3] = R
    out[:, 3:, 3:] = R
    out[:, :3, 3:] = tx @ R
    return out


def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] of a rotation matrix: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return np.array(pin.rpy.matrixToRpy(np.asarray(R, dtype=float)))


def matrix_from_rpy(rpy) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw [rad]."""
    r, p, y = (float(v) for v in rpy)
    return np.array(pin.rpy.rpyToMatrix(r, p, y))


def mean_transform(Ts) -> np.ndarray:
    """Mean of rigid transforms (4, 4) on SE(3): T . exp(mean log(T^-1 T_i)), iterated."""
    ref = np.asarray(Ts[0], float)
    Ts = np.asarray(Ts, float)
    for _ in range(3):
        rel = invert(ref) @ Ts
        ref = ref @ exp6(np.mean([log6(T) for T in rel], axis=0))
    return ref


def log3s(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) [rad] of rotation matrices (N, 3, 3)."""
    return np.array([np.asarray(pin.log3(np.asarray(r, float))) for r in R]).reshape(-1, 3)


def jlog3s(R: np.ndarray) -> np.ndarray:
    """Jacobians (N, 3, 3) of log3 for a right perturbation: log(R exp(d)) = log(R) +
    jlog3(R) d to first order."""
    return np.array([np.asarray(pin.Jlog3(np.asarray(r, float))) for r in R]).reshape(-1, 3, 3)


def _corrected_key(n: int, corrections, joint_values):
    """(corrections (n, 6), joint values (contiguous), the key the corrected kinematics keep
    their last answer by)."""
    c = np.asarray(corrections, float).reshape(n, 6)
    qv = np.ascontiguousarray(joint_values, dtype=float)
    return c, qv, (c.tobytes(), qv.shape, qv.tobytes())


def _se3(T: np.ndarray) -> pin.SE3:
    T = np.asarray(T, dtype=float)
    return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())


# --------------------------------------------------------------------------------------------
# The chain
# --------------------------------------------------------------------------------------------

_REVOLUTE_AXES = {"RX": (1.0, 0.0, 0.0), "RY": (0.0, 1.0, 0.0), "RZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"PX": (1.0, 0.0, 0.0), "PY": (0.0, 1.0, 0.0), "PZ": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class ChainJoint:
    """One movable joint of the chain from the root to the tool frame."""

    name: str
    """URDF joint name."""
    joint_id: int
    """Pinocchio joint index (1 = first joint after the universe)."""
    idx_q: int
    """First index of the joint in Pinocchio's configuration vector."""
    kind: str
    """'revolute', 'continuous' (nq = 2: cos, sin) or 'prismatic'."""
    axis: tuple[float, float, float]
    """Unit axis in the joint frame."""
    lower: float
    """Lower limit [rad or m]; -inf for continuous joints."""
    upper: float
    """Upper limit [rad or m]; +inf for continuous joints."""
    follows: tuple | None = None
    """A mimic joint (URDF ``<mimic>``): (the chain index of the joint it follows, multiplier,
    offset): its value is multiplier x that joint's + offset; it has no reading of its own and
    its placement is calibrated like any joint's. None for a joint with a reading."""


def _mimic_table(model: pin.Model) -> dict:
    """{mimic joint: (the joint with a reading it follows, multiplier, offset)} of a model read
    with Pinocchio's mimic joints (two stacked mimics: Pinocchio's composed coupling)."""
    by_q = {model.joints[j].idx_q: model.names[j] for j in range(1, model.njoints)
            if model.joints[j].nq > 0 and model.joints[j].shortname() != "JointModelMimic"}
    out = {}
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.shortname() == "JointModelMimic":
            e = jm.extract()
            out[model.names[j]] = (by_q.get(jm.idx_q, "?"), float(e.scaling), float(e.offset))
    return out


def _joint_kind_axis(jm) -> tuple[str, tuple[float, float, float]]:
    short = jm.shortname().replace("JointModel", "")
    if short in _REVOLUTE_AXES:
        return "revolute", _REVOLUTE_AXES[short]
    if short in ("RUBX", "RUBY", "RUBZ"):
        return "continuous", _REVOLUTE_AXES["R" + short[-1]]
    if short == "RevoluteUnaligned":
        return "revolute", tuple(float(a) for a in np.asarray(jm.extract().axis).ravel())
    if short == "RevoluteUnboundedUnaligned":
        return "continuous", tuple(float(a) for a in np.asarray(jm.extract().axis).ravel())
    if short in _PRISMATIC_AXES:
        return "prismatic", _PRISMATIC_AXES[short]
    if short == "PrismaticUnaligned":
        return "prismatic", tuple(float(a) for a in np.asarray(jm.extract().axis).ravel())
    return short, (0.0, 0.0, 0.0)


def _mimic_on_chain(model: pin.Model, tool_frame: str) -> bool:
    """Whether a mimic joint lies between the root and ``tool_frame`` (False if no such frame:
    the model's constructor names the frame)."""
    if not model.existFrame(tool_frame):
        return False
    jid = model.frames[model.getFrameId(tool_frame)].parentJoint
    while jid > 0:
        if model.joints[jid].shortname() == "JointModelMimic":
            return True
        jid = model.parents[jid]
    return False


class KinematicModel:
    """A URDF arm's chain to ``tool_frame``, with placement corrections applied.

    Objects are immutable in use: :meth:`with_corrections` returns a new model.
    """

    def __init__(self, pin_model: pin.Model, tool_frame: str, source: str = "<model>",
                 corrections: np.ndarray | None = None, frames=(), mimics=None):
        self.source = str(source)
        self._nominal = pin_model
        names = [f.name for f in pin_model.frames]
        for f in (tool_frame, *frames):
            if not pin_model.existFrame(f):
                raise FrameNotFound(f, [n for n in names if n != "universe"],
                                    where=self.source)
        self.tool_frame = tool_frame
        self.frames = tuple(f for f in dict.fromkeys(frames) if f != tool_frame)
        """Frames beside the tool frame whose paths from the root are part of the chain: a
        tree's other targets and the frame that carries its sensor (() for one chain)."""
        self._fid = pin_model.getFrameId(tool_frame)
        chain_ids = set()
        for f in (tool_frame, *self.frames):
            jid = pin_model.frames[pin_model.getFrameId(f)].parentJoint
            while jid > 0:
                chain_ids.add(jid)
                jid = pin_model.parents[jid]
        chain_ids = sorted(chain_ids)  # Pinocchio numbers a parent before its children
        chain = []
        self._mimic_table = dict(mimics or {})
        self.mimics: dict = {}
        """{mimic joint on the chain: (the joint it follows, multiplier, offset)}: it moves as
        the URDF's <mimic> says, is no column of the joint readings (its chain value is its
        leader's reading, :meth:`column_indices`), and its placement is calibrated like any
        joint's (the model reads it as a joint of its own, :meth:`configuration` sets it)."""
        for jid in chain_ids:
            jm = pin_model.joints[jid]
            name = pin_model.names[jid]
            if jm.shortname() == "JointModelMimic":
                raise URDFError(self.source, f"joint '{name}' is a Pinocchio mimic joint: read "
                                "the URDF with KinematicModel.from_urdf")
            kind, axis = _joint_kind_axis(jm)
            if kind not in ("revolute", "continuous", "prismatic"):
                raise URDFError(self.source, f"joint '{name}' on the chain to '{tool_frame}' is "
                                f"of type {kind}; only 1-DoF joints are supported")
            if kind == "continuous":
                lo, hi = -np.inf, np.inf
            else:
                lo = float(pin_model.lowerPositionLimit[jm.idx_q])
                hi = float(pin_model.upperPositionLimit[jm.idx_q])
            chain.append(ChainJoint(name, jid, jm.idx_q, kind, axis, lo, hi))
        if not chain:
            raise URDFError(self.source, f"no movable joint between the root and '{tool_frame}'")
        names_c = [cj.name for cj in chain]
        for k, cj in enumerate(chain):  # the mimic joints on the chain follow their leaders
            if cj.name not in self._mimic_table:
                continue
            leader, mult, off = self._mimic_table[cj.name]
            if leader not in names_c:
                raise URDFError(self.source, f"joint '{cj.name}' mimics '{leader}', which is "
                                f"not on the chain to '{tool_frame}'")
            L = chain[names_c.index(leader)]
            chain[k] = replace(cj, follows=(names_c.index(leader), mult, off), lower=L.lower,
                               upper=L.upper)
            self.mimics[cj.name] = (leader, mult, off)
        self.chain: tuple[ChainJoint, ...] = tuple(chain)
        self.joint_names: tuple[str, ...] = tuple(j.name for j in chain)
        self.n = len(chain)
        self.all_movable_joints: tuple[str, ...] = tuple(
            pin_model.names[j] for j in range(1, pin_model.njoints) if pin_model.joints[j].nv > 0
        )
        self.all_joint_names: frozenset = frozenset(self.all_movable_joints) | frozenset(
            f.name for f in pin_model.frames if f.type == pin.FrameType.FIXED_JOINT)
        """Every joint of the URDF, fixed ones too (Pinocchio keeps those as frames)."""
        self.frame_names: tuple[str, ...] = tuple(names)
        bodies = [f.name for f in pin_model.frames
                  if f.type == pin.FrameType.BODY and f.parentJoint == 0]
        self.root_frame: str = bodies[0] if bodies else "base"
        """The URDF's root link (the ``base`` of camera_T_base)."""
        if corrections is None:
            corrections = np.zeros((self.n, 6))
        corrections = np.array(corrections, dtype=float).reshape(self.n, 6)
        corrections.setflags(write=False)
        self.corrections = corrections
        self._model = pin_model.copy()
        for k, cj in enumerate(chain):
            if np.any(corrections[k]):
                self._model.jointPlacements[cj.joint_id] = (
                    pin_model.jointPlacements[cj.joint_id] * pin.exp6(corrections[k]))
        self._data = self._model.createData()
        self._hand_twists = False
        """The placement columns from the forward pass instead of Pinocchio's regressor (a
        check of one against the other: tests/test_jacobians.py)."""
        self._neutral = pin.neutral(self._model)
        self._jexp = np.stack([jexp6(c) for c in corrections])  # (n, 6, 6)
        # columns of the regressor that belong to the chain joints
        self._cols = np.concatenate([np.arange(6 * (cj.joint_id - 1), 6 * cj.joint_id)
                                     for cj in chain])
        if np.array_equal(self._cols, np.arange(self._cols[0], self._cols[0] + 6 * self.n)):
            self._cols = slice(int(self._cols[0]), int(self._cols[0]) + 6 * self.n)  # no copy

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_urdf(cls, path: str | Path, tool_frame: str, frames=()) -> KinematicModel:
        """Load a URDF file (fixed base: the root link is the root frame); ``frames``: the
        other frames whose paths join the chain (a tree's targets and sensor)."""
        path = Path(path)
        if not path.is_file():
            raise URDFError(str(path), "no such file")
        try:
            coupled = pin.buildModelFromUrdf(str(path), mimic=True)
            mimics = (_mimic_table(coupled) if any(_mimic_on_chain(coupled, f)
                                                   for f in (tool_frame, *frames)) else {})
            # every joint read as a joint of its own: a mimic joint on the chain then has its
            # placement columns in Pinocchio's kinematic regressor, its value set from its
            # leader's (:meth:`configuration`); those off the chain (fingers) sit at zero
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError, OSError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise URDFError(str(path), f"not a readable URDF ({first})") from None
        return cls(model, tool_frame, source=str(path), frames=tuple(frames), mimics=mimics)

    @staticmethod
    def default_tool_frame(path: str | Path) -> str:
        """A guess at the flange of a URDF: the last frame fixed to the deepest revolute joint."""
        path = Path(path)
        try:
            model = pin.buildModelFromUrdf(str(path), mimic=True)
        except (RuntimeError, ValueError, OSError):
            raise URDFError(str(path), "not a readable URDF") from None
        depth = [0] * model.njoints
        for j in range(1, model.njoints):
            kind, _ = _joint_kind_axis(model.joints[j])
            depth[j] = depth[model.parents[j]] + (kind in ("revolute", "continuous"))
        best = max(range(model.njoints), key=lambda j: (depth[j], -j))
        names = [f.name for f in model.frames if f.parentJoint == best]
        if not names:
            raise URDFError(str(path), "no frame on the deepest joint")
        return names[-1]

    def with_corrections(self, corrections: np.ndarray) -> KinematicModel:
        """A new model: chain joints carry ``corrections`` (n, 6) on their nominal placements."""
        return KinematicModel(self._nominal, self.tool_frame, self.source, corrections,
                              self.frames, self._mimic_table)

    @property
    def is_tree(self) -> bool:
        """The chain joins the paths to several frames (a tree's targets and sensor)."""
        return bool(self.frames)

    def supports(self, frame: str | None = None) -> np.ndarray:
        """bool (n,): which chain joints move ``frame`` (default the tool frame)."""
        fid = self._fid if frame is None else self._frame_id(frame)
        ids = set(self._supports(self._nominal.frames[fid].parentJoint))
        return np.array([cj.joint_id in ids for cj in self.chain])

    # ---------------------------------------------------------------- joint values
    def column_indices(self, names: list[str], where: str) -> np.ndarray:
        """Index in ``names`` of each chain joint, in chain order.

        Raises :class:`JointNameError` for a name that is no movable joint of the URDF and
        :class:`MissingColumnError` for chain joints with no column.
        """
        known = set(self.all_movable_joints)
        unknown = self.unknown_columns(names)
        for nm in names:
            if nm in unknown:  # no joint of the URDF at all: ignored (the caller warns)
                continue
            if nm in self.mimics:
                primary, k, o = self.mimics[nm]
                raise InputError(f"{where}: joint '{nm}' mimics '{primary}' in {self.source} "
                                 f"(q = {k:g} q_{primary} + {o:g}): its reading follows "
                                 f"'{primary}''s, so it has no column; leave it out",
                                 culprit=nm)
            if nm not in known:
                raise JointNameError(nm, self.joint_names, where)
        missing = [cj.name for cj in self.chain if cj.name not in names and cj.follows is None]
        if missing:
            to = ", ".join(f"'{f}'" for f in (self.tool_frame, *self.frames))
            if unknown:  # a misspelling, most likely
                many = len(unknown) > 1
                where += (f" (its column{'s' if many else ''} "
                          f"{', '.join(repr(u) for u in unknown)} name{'' if many else 's'} "
                          f"no joint of {Path(str(self.source)).name})")
            raise MissingColumnError(missing, self.reading_names, where,
                                     f"the chain from '{self.root_frame}' to {to}")
        # a mimic joint's chain value is its leader's reading (:meth:`configuration`)
        return np.array([names.index(self.chain[cj.follows[0]].name if cj.follows else cj.name)
                         for cj in self.chain], dtype=int)

    def unknown_columns(self, names) -> tuple[str, ...]:
        """The names among a table's columns that are no joint of the URDF, movable or fixed:
        what a table may carry beside the readings (a temperature, a tracker's std)."""
        return tuple(nm for nm in names if nm not in self.all_joint_names)

    @property
    def reading_names(self) -> tuple[str, ...]:
        """The chain joints with a reading (a joints.csv's columns): all but the mimic ones."""
        return tuple(cj.name for cj in self.chain if cj.follows is None)

    def readings(self, joint_values: np.ndarray) -> np.ndarray:
        """The columns of chain joint values (N, n) that are readings (:attr:`reading_names`)."""
        keep = [k for k, cj in enumerate(self.chain) if cj.follows is None]
        return np.asarray(joint_values, float)[..., keep]

    def follow_mimics(self, joint_values: np.ndarray) -> np.ndarray:
        """Chain joint values (N, n) with each mimic joint's column set to its leader's reading
        (what :meth:`column_indices` gives a table read from a file)."""
        Q = np.array(joint_values, float)
        for k, cj in enumerate(self.chain):
            if cj.follows is not None:
                Q[..., k] = Q[..., cj.follows[0]]
        return Q

    def configuration(self, joint_values: np.ndarray) -> np.ndarray:
        """Pinocchio configurations (N, nq) from chain joint values (N, n) [rad or m]."""
        qv = np.atleast_2d(np.asarray(joint_values, dtype=float))
        if qv.shape[1] != self.n:
            raise ModelError(f"expected {self.n} joint values per row, got {qv.shape[1]}")
        q = np.tile(self._neutral, (qv.shape[0], 1))
        for k, cj in enumerate(self.chain):
            v = qv[:, k]
            if cj.follows is not None:  # a mimic joint: multiplier x its leader's + offset
                lead, mult, off = cj.follows
                v = mult * qv[:, lead] + off
            if cj.kind == "continuous":
                q[:, cj.idx_q] = np.cos(v)
                q[:, cj.idx_q + 1] = np.sin(v)
            else:
                q[:, cj.idx_q] = v
        return q

    # ---------------------------------------------------------------- kinematics
    def forward(self, joint_values: np.ndarray, frame: str | None = None) -> np.ndarray:
        """root_T_frame (N, 4, 4) [m] at each row of chain joint values; default frame: the tool."""
        fid = self._fid if frame is None else self._frame_id(frame)
        out = []
        for q in self.configuration(joint_values):
            pin.framesForwardKinematics(self._model, self._data, q)
            out.append(self._data.oMf[fid].homogeneous)
        return np.array(out)

    def tool_jacobian(self, joint_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """root_T_tool (N, 4, 4) and the tool's world twist per unit change of each chain
        joint's value, J (N, 6, n) (Pinocchio's frame Jacobian, WORLD: a left perturbation in
        the root frame, (v, w)); a mimic joint's column is folded into its leader's (times its
        multiplier) and zero itself: it has no value of its own."""
        Ts, Js = [], []
        cols = [self._nominal.joints[cj.joint_id].idx_v for cj in self.chain]
        for q in self.configuration(joint_values):
            J = pin.computeFrameJacobian(self._model, self._data, q, self._fid, pin.WORLD)
            pin.updateFramePlacement(self._model, self._data, self._fid)
            Ts.append(self._data.oMf[self._fid].homogeneous)
            Js.append(np.asarray(J)[:, cols])
        J = np.array(Js).reshape(-1, 6, self.n)
        for k, cj in enumerate(self.chain):  # a mimic joint moves with its leader's value
            if cj.follows is not None:
                J[:, :, cj.follows[0]] += cj.follows[1] * J[:, :, k]
                J[:, :, k] = 0.0
        return np.array(Ts).reshape(-1, 4, 4), J

    def forward_and_jacobian(self, joint_values: np.ndarray,
                             frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """root_T_tool (N, 4, 4) (or of ``frame``) and its derivative w.r.t. the chain
        corrections.

        Returns ``(T, J)`` with ``J`` (N, 6, 6 n): the world twist of the tool (left perturbation
        in the root frame) per unit change of each correction coordinate, joint after joint in
        chain order, (v, w) within each joint (zero for joints that do not move the frame).
        """
        return self._forward_and_jacobian(self._model, self._data, self._jexp, joint_values,
                                          frame)

    def _configurations(self, joint_values) -> np.ndarray:
        """:meth:`configuration`, the last answer kept (a solver asks for the same rows at
        every evaluation)."""
        qv = np.ascontiguousarray(joint_values, dtype=float)
        key = (qv.shape, qv.tobytes())
        memo = getattr(self, "_q_memo", None)
        if memo is None or memo[0] != key:
            memo = self._q_memo = (key, self.configuration(qv))
        return memo[1]

    def _forward_and_jacobian(self, model, data, jexp, joint_values, frame=None):
        Q = self._configurations(joint_values)
        fid = self._fid if frame is None else self._frame_id(frame)
        cols = self._cols
        fk, frame, regressor, world = (pin.forwardKinematics, pin.updateFramePlacement,
                                       pin.computeFrameKinematicRegressor, pin.WORLD)
        Ts, Js = [], []
        for q in Q:  # lists stacked once: per-image array writes cost more than Pinocchio
            fk(model, data, q)
            Ts.append(frame(model, data, fid).homogeneous)
            # Pinocchio's regressor takes no mimic joint: its columns by hand then
            Js.append(self._placement_twists(model, data, fid) if self._hand_twists
                      else regressor(model, data, fid, world))
        T = np.array(Ts).reshape(-1, 4, 4)
        J = np.array(Js).reshape(len(Q), 6, -1)
        if not self._hand_twists:
            J = J[:, :, cols]
        # chain rule through exp: d/dx_j = regressor_j @ Jexp6(x_j), every joint at once
        N = len(Q)
        J = (J.reshape(N, 6, self.n, 6).transpose(0, 2, 1, 3) @ jexp).transpose(0, 2, 1, 3)
        return T, J.reshape(N, 6, 6 * self.n)

    def forward_and_jacobian_corrected(self, corrections: np.ndarray,
                                       joint_values: np.ndarray, frame: str | None = None):
        """``with_corrections(corrections).forward_and_jacobian(joint_values)`` without building
        a model (the same arithmetic on one scratch copy, so the same numbers), for solvers
        that evaluate many corrections in a row; the last answer is kept, so a solver that asks
        again at the same corrections and joint values (a fit whose chain is held, as the
        classic model's) gets it without a kinematics pass. The arrays returned are shared:
        read them, do not write them."""
        c, qv, key = _corrected_key(self.n, corrections, joint_values)
        key = key + (frame,)
        memos = self.__dict__.setdefault("_fk_memos", {})
        memo = memos.get(frame)
        if memo is not None and memo[0] == key:
            return memo[1]
        self._set_scratch(c)
        jexp = np.stack([jexp6(ck) for ck in c])
        out = self._forward_and_jacobian(self._scratch, self._scratch_data, jexp, qv, frame)
        memos[frame] = (key, out)
        return out

    def forward_corrected(self, corrections: np.ndarray, joint_values: np.ndarray,
                          frame: str | None = None) -> np.ndarray:
        """``with_corrections(corrections).forward(joint_values)``: root_T_tool (N, 4, 4) [m]
        without the Jacobian (a forward pass and the tool frame's placement per row, nothing
        else: what a residual alone needs), on the same scratch copy as
        :meth:`forward_and_jacobian_corrected`, so the same numbers; its kept answer is used
        when it is at these corrections and joint values."""
        c, qv, key = _corrected_key(self.n, corrections, joint_values)
        memo = self.__dict__.get("_fk_memos", {}).get(frame)
        if memo is not None and memo[0] == key + (frame,):
            return memo[1][0]
        self._set_scratch(c)
        model, data = self._scratch, self._scratch_data
        fid = self._fid if frame is None else self._frame_id(frame)
        fk, frame = pin.forwardKinematics, pin.updateFramePlacement
        Ts = []
        for q in self._configurations(qv):
            fk(model, data, q)
            Ts.append(frame(model, data, fid).homogeneous)
        return np.array(Ts).reshape(-1, 4, 4)

    def _set_scratch(self, corrections: np.ndarray) -> None:
        """The corrections' placements on the scratch copy of the nominal model."""
        if not hasattr(self, "_scratch"):
            self._scratch = self._nominal.copy()
            self._scratch_data = self._scratch.createData()
            self._nominal_placements = [pin.SE3(self._nominal.jointPlacements[cj.joint_id])
                                        for cj in self.chain]
            self._scratch_key = None
        c = np.asarray(corrections, float)
        key = c.tobytes()
        if key == self._scratch_key:  # set already
            return
        moved = np.any(c != 0, axis=1)
        for k, cj in enumerate(self.chain):
            M = self._nominal_placements[k]
            self._scratch.jointPlacements[cj.joint_id] = M * pin.exp6(c[k]) if moved[k] else M
        self._scratch_key = key

    def _placement_twists(self, model, data, fid=None) -> np.ndarray:
        """(6, 6 n) what the kinematic regressor gives, after a forward pass: a right twist of
        chain joint j's placement moves every frame after it by the world twist
        Ad(root_T_parent(j) . parent_M_j), the joint's frame before its motion (zero for a
        joint the frame ``fid`` does not hang from)."""
        fid = self._fid if fid is None else fid
        carried = set(self._supports(self._nominal.frames[fid].parentJoint))
        out = np.zeros((6, 6 * self.n))
        for k, cj in enumerate(self.chain):
            if cj.joint_id not in carried:
                continue
            before = data.oMi[model.parents[cj.joint_id]] * model.jointPlacements[cj.joint_id]
            out[:, 6 * k:6 * k + 6] = before.action
        return out

    def joint_frames(self, joint_values: np.ndarray | None = None) -> np.ndarray:
        """root_T_joint (n, 4, 4) of every chain joint (after its motion) at one configuration."""
        qv = np.zeros(self.n) if joint_values is None else np.asarray(joint_values, float)
        q = self.configuration(qv[None])[0]
        pin.forwardKinematics(self._model, self._data, q)
        return np.array([self._data.oMi[cj.joint_id].homogeneous for cj in self.chain])

    def joint_axes(self, joint_values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Axis lines of the chain joints in the root frame: points (n, 3) [m], unit dirs (n, 3).

        The point is the joint frame's origin; the direction is the URDF axis, so a positive
        joint value turns right-handedly about it.
        """
        frames = self.joint_frames(joint_values)
        pts = frames[:, :3, 3].copy()
        dirs = np.einsum("nij,nj->ni", frames[:, :3, :3], np.array([cj.axis for cj in self.chain]))
        return pts, dirs

    def joint_axes_corrected(self, corrections: np.ndarray,
                             joint_values: np.ndarray | None = None):
        """``with_corrections(corrections).joint_axes(joint_values)`` without building a model:
        the corrections are set on one scratch copy of the model (the same arithmetic, so the
        same numbers), for solvers that ask for many corrections in a row."""
        self._set_scratch(np.asarray(corrections, float).reshape(self.n, 6))
        qv = np.zeros(self.n) if joint_values is None else np.asarray(joint_values, float)
        q = self.configuration(qv[None])[0]
        pin.forwardKinematics(self._scratch, self._scratch_data, q)
        frames = np.array([self._scratch_data.oMi[cj.joint_id].homogeneous for cj in self.chain])
        dirs = np.einsum("nij,nj->ni", frames[:, :3, :3], np.array([cj.axis for cj in self.chain]))
        return frames[:, :3, 3].copy(), dirs

    def joint_axes_and_placement_twists(self, corrections: np.ndarray,
                                        joint_values: np.ndarray | None = None):
        """:meth:`joint_axes_corrected` and, for each chain joint k, what a change dx_k of its
        correction does to every frame after its placement: the world twist
        W_k dx_k, W_k = Ad(root_T_parent(k) . parent_M_k(x_k)) . Jexp6(x_k) (6, 6). Returns
        (points (n, 3), directions (n, 3), W (n, 6, 6)). A frame after joint k moves under a
        world twist (v, w) as p -> p + v + w x p, a direction as u -> u + w x u."""
        pts, dirs = self.joint_axes_corrected(corrections, joint_values)  # sets the scratch
        c = np.asarray(corrections, float).reshape(self.n, 6)
        m, d = self._scratch, self._scratch_data
        W = np.empty((self.n, 6, 6))
        for k, cj in enumerate(self.chain):
            before = d.oMi[m.parents[cj.joint_id]] * m.jointPlacements[cj.joint_id]
            W[k] = before.action @ jexp6(c[k])
        return pts, dirs, W

    # ---------------------------------------------------------------- gravity
    def chain_mass(self) -> float:
        """[kg] Total mass of the bodies the chain's joints carry (0: the URDF has no
        inertias)."""
        ids = {cj.joint_id for cj in self.chain}
        carried = [j for j in range(1, self._nominal.njoints)
                   if any(a in ids for a in self._supports(j))]
        return float(sum(self._nominal.inertias[j].mass for j in carried))

    def _supports(self, j: int) -> list[int]:
        out = []
        while j > 0:
            out.append(j)
            j = self._nominal.parents[j]
        return out

    def gravity_torques(self, joint_values: np.ndarray,
                        gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
        """tau (N, n) [N m]: the torque gravity exerts about each chain joint's axis (the
        negated generalized gravity of Pinocchio's ``computeGeneralizedGravity``, from the
        URDF's inertias, nominal kinematics) at each row of joint values; ``gravity`` [m/s^2]
        in the root frame."""
        model = self._nominal.copy()
        model.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        data = model.createData()
        out = []
        for q in self.configuration(joint_values):
            g = pin.computeGeneralizedGravity(model, data, q)
            out.append([-g[cj.idx_q] if cj.kind != "continuous" else -g[self._nominal.joints[
                cj.joint_id].idx_v] for cj in self.chain])
        return np.array(out, float).reshape(-1, self.n)

    def weight_torques(self, joint_values: np.ndarray, frames, gravity=(0.0, 0.0, -1.0)):
        """tau (N, n, W) [N m]: the torque about each chain joint's axis of a weight
        ``gravity`` [N] (a unit weight: 1 N down the root frame's -z) at the origin of each
        frame in ``frames``, nominal kinematics: u_j . ((p_w - p_j) x g) for a joint the
        frame's body hangs from (revolute), u_j . g for a prismatic one, else 0."""
        g = np.asarray(gravity, float)
        fids = [self._frame_id(f) for f in frames]
        carried = [set(self._supports(self._nominal.frames[f].parentJoint)) for f in fids]
        Q = self.configuration(joint_values)
        axes = np.array([cj.axis for cj in self.chain])
        N, n, W = len(Q), self.n, len(fids)
        P, U, F = np.empty((N, n, 3)), np.empty((N, n, 3)), np.empty((N, W, 3))
        for i, q in enumerate(Q):
            pin.framesForwardKinematics(self._model, self._data, q)
            for k, cj in enumerate(self.chain):
                o = self._data.oMi[cj.joint_id]
                P[i, k], U[i, k] = o.translation, o.rotation @ axes[k]
            for w, f in enumerate(fids):
                F[i, w] = self._data.oMf[f].translation
        # u . ((p_w - p_j) x g) = (p_w - p_j) . (g x u)
        gxu = np.cross(np.broadcast_to(g, U.shape), U)  # (N, n, 3)
        out = np.einsum("nwc,njc->njw", F, gxu) - np.einsum("njc,njc->nj", P, gxu)[:, :, None]
        prismatic = np.array([cj.kind == "prismatic" for cj in self.chain])
        out[:, prismatic, :] = (U[:, prismatic, :] @ g)[:, :, None]
        hangs = np.array([[cj.joint_id in carried[w] for w in range(W)] for cj in self.chain])
        return out * hangs[None, :, :]

    def joint_frames_at(self, joint_values: np.ndarray) -> np.ndarray:
        """root_T_joint (N, n, 4, 4) of every chain joint after its motion, at each row of
        joint values (this model's kinematics)."""
        out = []
        for q in self.configuration(joint_values):
            pin.forwardKinematics(self._model, self._data, q)
            out.append([self._data.oMi[cj.joint_id].homogeneous for cj in self.chain])
        return np.array(out, float).reshape(-1, self.n, 4, 4)

    def gravity_moments(self, joint_values: np.ndarray,
                        gravity=(0.0, 0.0, -9.81)) -> np.ndarray:
        """M (N, n, 3) [N m]: the moment gravity exerts, through each chain joint, on all the
        bodies it carries (the URDF's inertias), about the joint's origin, in the joint's own
        frame after its motion: the negated angular part of the joint force of Pinocchio's
        ``rnea`` at rest. Its component along the axis is :meth:`gravity_torques`'; the two
        across it bend the joint (lateral compliance)."""
        model = self._nominal.copy()
        model.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        data = model.createData()
        zero = np.zeros(model.nv)
        out = []
        for q in self.configuration(joint_values):
            pin.rnea(model, data, q, zero, zero)
            out.append([-np.asarray(data.f[cj.joint_id].angular) for cj in self.chain])
        return np.array(out, float).reshape(-1, self.n, 3)

    def weight_moments(self, joint_values: np.ndarray, frames, gravity=(0.0, 0.0, -1.0)):
        """M (N, n, W, 3) [N m]: the moment about each chain joint's origin, in its frame after
        its motion, of a weight ``gravity`` [N] at the origin of each frame in ``frames``
        (zero for a joint the frame does not hang from): R_j^T ((p_w - p_j) x g)."""
        g = np.asarray(gravity, float)
        fids = [self._frame_id(f) for f in frames]
        carried = [set(self._supports(self._nominal.frames[f].parentJoint)) for f in fids]
        Q = self.configuration(joint_values)
        N, n, W = len(Q), self.n, len(fids)
        out = np.zeros((N, n, W, 3))
        for i, q in enumerate(Q):
            pin.framesForwardKinematics(self._model, self._data, q)
            for k, cj in enumerate(self.chain):
                o = self._data.oMi[cj.joint_id]
                for w, f in enumerate(fids):
                    if cj.joint_id in carried[w]:
                        arm = self._data.oMf[f].translation - o.translation
                        out[i, k, w] = o.rotation.T @ np.cross(arm, g)
        return out

    def frame_placement(self, frame: str, joint_values: np.ndarray | None = None) -> np.ndarray:
        """root_T_frame (4, 4) of any frame at one configuration (zero pose by default)."""
        qv = np.zeros(self.n) if joint_values is None else np.asarray(joint_values, float)
        return self.forward(qv[None], frame=frame)[0]

    def has_frame(self, frame: str) -> bool:
        return bool(self._model.existFrame(frame))

    def _frame_id(self, frame: str) -> int:
        if not self._model.existFrame(frame):
            raise FrameNotFound(frame, [f for f in self.frame_names if f != "universe"],
                                where=self.source)
        return self._model.getFrameId(frame)

    def nominal_placement(self, k: int) -> np.ndarray:
        """parent_M_j (4, 4) of chain joint k before corrections (fixed joints folded in)."""
        return self._nominal.jointPlacements[self.chain[k].joint_id].homogeneous

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits (n,) of the chain joints."""
        return (np.array([c.lower for c in self.chain]), np.array([c.upper for c in self.chain]))

    def random_joint_values(self, rng: np.random.Generator, count: int,
                            span: float = np.pi) -> np.ndarray:
        """Uniform random joint values (count, n) within the limits (clipped to +-span)."""
        lo, hi = self.limits()
        lo = np.maximum(lo, -span)
        hi = np.minimum(hi, span)
        return self.follow_mimics(rng.uniform(lo, hi, size=(count, self.n)))

    def __repr__(self) -> str:
        return (f"KinematicModel({self.source!r}, tool_frame={self.tool_frame!r}, "
                f"joints={list(self.joint_names)})")
