"""Which parameters the data can identify: an ordered rank reveal of the scaled Jacobian.

Columns of the pixel Jacobian J (at the data, at the rough model) are scaled to unit norm and
visited in a preferred order: camera_T_base, tool_T_board, then the joints from the root out.
A column is kept when the part of it that the kept columns cannot explain is larger than
``tol`` (relative); otherwise the parameter is fixed at its current value, since the data cannot
tell it from a combination of kept ones (Gram-Schmidt with that order: a rank-revealing QR whose
pivots are chosen by preference rather than by norm, so that the merges read the way a user
expects, e.g. "joint 1 merges into camera_T_base"). For each fixed parameter the combination
is solved for and its largest terms are named.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import ParameterMap

TOL = 1e-6
"""Relative size below which a scaled Jacobian column counts as a combination of kept ones."""


@dataclass(frozen=True)
class Identifiability:
    free: np.ndarray
    """Indices of the identifiable parameters (kept), in vector order."""
    fixed: np.ndarray
    """Indices of the fixed parameters."""
    explanations: dict
    """{fixed parameter name: sentence}."""
    singular_values: np.ndarray
    """Of the scaled Jacobian, all columns, largest first."""
    condition_free: float
    """Condition number of the scaled Jacobian restricted to the kept columns."""


def describe(pm: ParameterMap, i: int, axes: dict | None = None) -> str:
    """A parameter in words: 'slide of joint2 along its axis', 'camera_T_base z', ..."""
    block, label = pm.describe(i)
    if block.kind != "joint":
        if block.kind == "intrinsics":
            return f"intrinsic {label}"
        comp = {"tx": "x", "ty": "y", "tz": "z", "rx": "rotation about x",
                "ry": "rotation about y", "rz": "rotation about z"}[label]
        return f"{block.name} {comp}"
    axis = None if axes is None else axes.get(block.name)
    k = "xyz".index(label[1])
    if axis is not None and abs(abs(axis[k]) - 1.0) < 1e-9:
        return (f"slide of {block.name} along its axis (its D-H d)" if label[0] == "t"
                else f"turn of {block.name} about its axis (its zero offset, D-H theta)")
    return (f"shift of {block.name} along its frame's {label[1]}" if label[0] == "t"
            else f"tilt of {block.name} about its frame's {label[1]}")


def preferred_order(pm: ParameterMap) -> list[int]:
    order = []
    for name in ("camera_T_base", "tool_T_board"):
        order += list(range(pm.block(name).start, pm.block(name).start + 6))
    for nm in pm.joint_names:
        b = pm.block(nm)
        order += list(range(b.start, b.start + 6))
    if pm.has_intrinsics:
        b = pm.block("intrinsics")
        order += list(range(b.start, b.start + b.size))
    return order


def analyse(J: np.ndarray, pm: ParameterMap, candidates: np.ndarray | None = None,
            tol: float = TOL, axes: dict | None = None) -> Identifiability:
    """Identifiable set of the parameters ``candidates`` (default: all) from the Jacobian J."""
    cand = set(range(pm.size)) if candidates is None else {int(c) for c in candidates}
    norms = np.linalg.norm(J, axis=0)
    Js = J / np.where(norms > 0, norms, 1.0)
    kept: list[int] = []
    Q = np.zeros((J.shape[0], 0))
    fixed = []
    for i in preferred_order(pm):
        if i not in cand:
            continue
        if norms[i] == 0:
            fixed.append(i)
            continue
        v = Js[:, i] - Q @ (Q.T @ Js[:, i])
        v -= Q @ (Q.T @ v)  # re-orthogonalise once (classical Gram-Schmidt, twice is enough)
        r = np.linalg.norm(v)
        if r > tol:
            kept.append(i)
            Q = np.column_stack([Q, v / r])
        else:
            fixed.append(i)
    kept_sorted = np.array(sorted(kept), dtype=int)
    explanations = {}
    if kept:
        Jk = Js[:, kept_sorted]
        for i in fixed:
            name = pm.names[i]
            if norms[i] == 0:
                explanations[name] = (f"{describe(pm, i, axes)} does not move any corner in "
                                      "these images")
                continue
            c, *_ = np.linalg.lstsq(Jk, Js[:, i], rcond=None)
            top = np.argsort(-np.abs(c))[:3]
            terms = [f"{pm.names[kept_sorted[t]]} ({describe(pm, kept_sorted[t], axes)})"
                     for t in top if abs(c[t]) > 0.05 * np.abs(c).max()]
            explanations[name] = (f"{describe(pm, i, axes)} merges into " + " and ".join(terms)
                                  + ": the images cannot tell them apart")
    sv = np.linalg.svd(Js, compute_uv=False)
    svk = np.linalg.svd(Js[:, kept_sorted], compute_uv=False) if kept else np.array([1.0])
    return Identifiability(kept_sorted, np.array(sorted(fixed), dtype=int), explanations, sv,
                           float(svk[0] / svk[-1]) if svk[-1] > 0 else float("inf"))
