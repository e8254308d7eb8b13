"""Joint readings against the URDF's limits: bad input beyond them, and readings that look like
degrees called so."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

LIMIT_TOL = 1e-3
"""[rad or m] How far past a URDF limit a joint reading is still accepted (a controller's
overshoot at a limit, rounding in a log): farther is bad input."""


def check_joint_limits(kin, Q: np.ndarray, names, where) -> None:
    """Refuse joint readings Q (N, n) of the chain ``kin`` (a KinematicModel) outside the URDF's
    limits, naming the file (``where``: its path, or a function of the row giving its file:
    several sessions), the row, joint, value and limits, and saying so when the readings look
    like degrees (every one of them within the limits once read as degrees)."""
    lo, hi = kin.limits()
    bad = (Q < lo - LIMIT_TOL) | (Q > hi + LIMIT_TOL)
    if not bad.any():
        return
    i, j = (int(v) for v in np.argwhere(bad)[0])
    c = kin.chain[j]
    unit = "m" if c.kind == "prismatic" else "rad"
    place = where(i) if callable(where) else where
    msg = (f"{place}, row '{names[i]}', joint '{c.name}': {Q[i, j]:.6g} {unit} is outside the "
           f"joint's limits [{lo[j]:.6g}, {hi[j]:.6g}] {unit} in {kin.source} "
           f"({int(bad.any(axis=1).sum())} of {len(Q)} rows are outside)")
    rev = np.array([k.kind != "prismatic" for k in kin.chain])
    if rev.any():
        as_deg = Q.copy()
        as_deg[:, rev] = np.radians(Q[:, rev])
        if not ((as_deg < lo - LIMIT_TOL) | (as_deg > hi + LIMIT_TOL)).any():
            msg += ("; these look like degrees (read as degrees, every reading is within the "
                    "limits): joint readings are in radians")
    raise InputError(msg, culprit=c.name)
