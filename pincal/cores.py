"""How many processes pincal's parallel parts start: the image search, the renderer and
``--model auto``'s folds.

One per core this process may run on, unless the environment names a number (:data:`ENV`): a
machine shared with other work, or a test run whose own workers already fill the cores. A
pool's processes then only compete with those: on a 2-core machine a pool of two searched 94
images in 1.29 s against 1.58 s in one process, for 2.54 s of CPU time against 1.58.
"""

from __future__ import annotations

import os

ENV = "PINCAL_PROCESSES"
"""The environment variable that caps the processes (a positive integer; unset or empty: one
per core)."""


def available() -> int:
    """The cores this process may run on (its affinity where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def processes(asked: int = 0) -> int:
    """``asked`` when positive; else :data:`ENV`'s number when set (at least 1); else
    :func:`available`."""
    if asked and asked > 0:
        return int(asked)
    env = os.environ.get(ENV, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass  # not a number: as if unset
    return available()
