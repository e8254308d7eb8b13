"""What a fit may move: ``--params``, ``--fix`` and ``--free`` as indices of the solver vector.

* ``full``: every parameter of the vector (the identifiability analysis then fixes what the data
  cannot see);
* ``offsets``: each chain joint's zero offset, the sensor and target placements, and the
  intrinsics and tool points when the vector holds them. A joint's correction x_j enters as
  parent_M_j . exp(x_j), and a revolute joint then turns about its axis a by q: a rotation
  exp(theta a) in the correction is exactly a zero offset, q_actual = q_reading + theta. For an
  axis along x, y or z of the joint frame (what URDFs write, and Pinocchio's RX/RY/RZ joints) it
  is the one component r{x,y,z} (t{x,y,z} for a prismatic joint), theta = that component times
  the axis' sign;
* ``placements``: the sensor and target placements (hand-eye), and the intrinsics and tool
  points when the vector holds them: the URDF's kinematics held.

``--fix`` takes names out of that set and ``--free`` adds them: report.json's parameter names
(``joint3.tz``, ``camera_T_base.rx``, ``intrinsics.k3``) or whole blocks (``joint3``,
``tool_T_board``, ``intrinsics``). A name that is neither is bad input, naming the nearest.
"""

from __future__ import annotations

import difflib

import numpy as np

from ..errors import InputError

PARAMS = ("full", "paper", "offsets", "placements")


def offset_index(pm, kin, k: int) -> tuple[int, float]:
    """(vector index, sign) of chain joint k's zero offset: theta = sign x[index]; bad input
    when its axis is not along x, y or z of its frame."""
    c = kin.chain[k]
    a = np.asarray(c.axis, float)
    j = int(np.argmax(np.abs(a)))
    if abs(abs(a[j]) - 1.0) > 1e-9:
        raise InputError(f"--params offsets: joint '{c.name}' moves along ({a[0]:.3f}, "
                         f"{a[1]:.3f}, {a[2]:.3f}) in its frame, not along x, y or z: its zero "
                         "offset is not one parameter of its correction; use --params full",
                         culprit=c.name)
    label = ("t" if c.kind == "prismatic" else "r") + "xyz"[j]
    return pm.index(f"{c.name}.{label}"), float(np.sign(a[j]))


def _placement_like(pm) -> list[int]:
    """Indices of the sensor and target blocks, the intrinsics and the tool points."""
    out = list(pm.frame_indices())
    for name in ("intrinsics", "tool_points"):
        try:
            sl = pm.slice(name)
        except KeyError:
            continue
        out += list(range(sl.start, sl.stop))
    return out


def resolve(pm, names, flag: str) -> list[int]:
    """Vector indices of parameter or block names; bad input naming the nearest for an
    unknown one."""
    blocks = {b.name: b for b in pm.blocks}
    out = []
    for name in names:
        if name.split(".")[0] == "intrinsics" and "intrinsics" not in blocks:
            continue  # held already: given, or held by --fix intrinsics / --hold-intrinsics
        if name in blocks:
            out += list(range(blocks[name].start, blocks[name].start + blocks[name].size))
        elif name in pm.names:
            out.append(pm.index(name))
        else:
            near = difflib.get_close_matches(name, list(pm.names) + list(blocks), n=5,
                                             cutoff=0.5)
            raise InputError(f"{flag} {name}: no such parameter; "
                             + (f"nearest: {', '.join(near)}" if near else
                                f"parameters are named like {pm.names[0]}, blocks like "
                                f"{pm.blocks[0].name}"), culprit=name)
    return out


def candidates(pm, kin, params: str, fix=(), free=()) -> np.ndarray | None:
    """The indices the fit may move (None: every one, the full set without --fix/--free)."""
    if params == "offsets":  # with the non-geometric terms (joint-space, as the offsets)
        base = [offset_index(pm, kin, k)[0] for k in range(kin.n)] + _placement_like(pm)
        base += list(range(pm.term_slice.start, pm.term_slice.stop))
        for *_, name in getattr(pm, "session_blocks", ()):  # a session's own zero offset
            joint = pm.session_joint_of(name)[0]
            label = pm.names[offset_index(pm, kin, list(kin.joint_names).index(joint))[0]]
            mine = f"{name}.{label.rsplit('.', 1)[1]}"
            if mine in pm.names:
                base.append(pm.index(mine))
    elif params == "placements":
        base = _placement_like(pm)
    else:
        base = list(range(pm.size))
    fixed = set(resolve(pm, fix, "--fix"))
    freed = resolve(pm, free, "--free")
    if params == "placements":
        joints = [i for i in freed if i < pm.joint_slice.stop]
        if joints:
            raise InputError(f"--params placements holds the URDF's kinematics, and --free "
                             f"asks to fit {pm.names[joints[0]]}: give --params offsets or "
                             "full instead", culprit="--free")
    chosen = sorted((set(base) - fixed) | set(freed))
    if params == "full" and not fix and not free:
        return None
    return np.array(chosen, int)


def joint_offsets(pm, kin, x: np.ndarray) -> dict:
    """{joint name: zero offset [rad, or m for a prismatic joint]} of a vector x."""
    out = {}
    for k, c in enumerate(kin.chain):
        i, sign = offset_index(pm, kin, k)
        out[c.name] = float(sign * x[i])
    return out
