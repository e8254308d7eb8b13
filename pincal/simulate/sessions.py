"""``simulate --sessions K``: one robot captured K times, its camera and board moved between.

Session 1 is the rig :func:`pincal.simulate.rig.simulate` draws from the seed; session k > 1 is
the same rig (the same robot, the same poses) with the camera moved by a twist of
:data:`CAMERA_MOVE_M` and :data:`CAMERA_MOVE_DEG` in seeded random directions (in its own frame)
and the board re-bolted by :data:`BOARD_MOVE_M` and :data:`BOARD_MOVE_DEG`: what a rig goes
through between sessions (the camera knocked or re-mounted, the board taken off and put back).
Each session is written as simulate writes one capture (OUT/sK/captures, heldout, truth: the
truth of its own placements); only the first has intrinsics images (the camera is one). Each
session's measurement noise is drawn anew (``noise_seed``): the first's bytes are the seed's.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from .rig import SimulationOptions, simulate

CAMERA_MOVE_M = 0.02
CAMERA_MOVE_DEG = 2.0
BOARD_MOVE_M = 0.01
BOARD_MOVE_DEG = 2.0


def _twist(rng: np.random.Generator, metres: float, degrees: float) -> tuple:
    """A twist of ``metres`` along and ``degrees`` about random directions."""
    t, w = rng.normal(size=3), rng.normal(size=3)
    return tuple(np.r_[metres * t / np.linalg.norm(t),
                       np.radians(degrees) * w / np.linalg.norm(w)].tolist())


def session_moves(seed: int, k: int) -> list[dict]:
    """The moves of sessions 1 .. k as SimulationOptions fields ({} for the first)."""
    rng = np.random.default_rng([seed, 7919])
    moves = [{}]
    for _ in range(1, k):
        moves.append({"camera_moved": _twist(rng, CAMERA_MOVE_M, CAMERA_MOVE_DEG),
                      "board_moved": _twist(rng, BOARD_MOVE_M, BOARD_MOVE_DEG)})
    return moves


def simulate_sessions(urdf: str | Path, out: str | Path, opts: SimulationOptions, k: int,
                      progress_factory=None, noise_factors=None) -> list[dict]:
    """OUT/s1 .. OUT/sK, each a simulated capture (:func:`simulate`'s summary each).
    ``noise_factors``: per session, a factor on its noise (the sensor's grey-level noise for
    images; for poses and points the noise drawn, the stated one kept): sessions of unequal
    noise."""
    if k < 2:
        raise InputError(f"--sessions must be at least 2, not {k}", culprit="--sessions")
    if opts.camera_moved or opts.board_moved:
        raise InputError("--sessions moves the camera and the board itself", culprit="--sessions")
    factors = [1.0] * k if noise_factors is None else [float(f) for f in noise_factors]
    if len(factors) != k or min(factors) <= 0:
        raise InputError(f"--session-noise needs {k} positive factors, not {noise_factors}",
                         culprit="--session-noise")
    out = Path(out)
    summaries = []
    for i, move in enumerate(session_moves(opts.seed, k)):
        f = factors[i]
        o = replace(opts, **move, n_intrinsics=opts.n_intrinsics if i == 0 else 0,
                    look=replace(opts.look, noise_sigma=opts.look.noise_sigma * f),
                    drawn_noise=opts.drawn_noise * f,
                    noise_seed=None if i == 0 else i)
        s = simulate(urdf, out / f"s{i + 1}", o, progress_factory)
        s["moved"] = move
        summaries.append(s)
    return summaries
