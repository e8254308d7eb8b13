"""The corners a process has found, kept for the next search of the same image files.

A search of a run of images (:func:`pincal.observe.detection._chain`) depends only on the
files' bytes, the board and each image's flag "follows the one before": the same run gives the
same corners. A process that fits one capture folder several times (a notebook trying models,
``fit`` then ``evaluate`` of its held-out images through the API, the test suite) searched each
image again every time: about 10 ms an image of 1080p, a tree's two-board images twice that.
Each run's corners are kept here, keyed by the board, the flags and each file's path and
``stat`` (size, modification and change times in ns, inode, device: what ``git`` keeps of a
file in its index to know it unchanged without reading it).

A file changed within :data:`RECENT_NS` of the search is not trusted to show it by its times
(a file system's clock may step coarsely, and a rewrite in the same tick of the same size
would look unchanged: git's "racily clean" entries): its run is searched and not kept. A
rewritten file gets a new change time whatever the writer sets its modification time to
(``shutil.copy2``), so its run is searched anew. The corners handed out are copies: no caller
can change what is kept. At most :data:`KEPT_RUNS` runs are kept, the oldest dropped first.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np

KEPT_RUNS = 4096
"""Most runs kept in a process (a run is at most CHAIN_LENGTH images; each image's corners a
few kB)."""
RECENT_NS = 200_000_000
"""[ns] A file changed less than this before the search is searched again next time."""

_KEPT: dict = {}


def _stamp(path: str, now_ns: int) -> tuple | None:
    """(path, size, mtime_ns, ctime_ns, inode, device) of a file, None when it is missing or
    changed within RECENT_NS of ``now_ns``."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    if now_ns - max(st.st_mtime_ns, st.st_ctime_ns) < RECENT_NS:
        return None
    return (path, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)


def run_key(board, job: list) -> tuple | None:
    """The key of a run [(key, image path, follows)] searched for ``board`` (a BoardSpec, or a
    tree's tuple of them), None when one of its files cannot be trusted by its times (or an
    image is no path: a recording's decoded frame)."""
    now = time.time_ns()
    stamps = []
    for _, image, follow in job:
        s = _stamp(image, now) if isinstance(image, str) else None
        if s is None:
            return None
        stamps.append((s, bool(follow)))
    return (board, tuple(stamps))


def _copy(c):
    """A copy of one image's result (Corners, a tree's tuple of them, or None)."""
    if c is None:
        return None
    if isinstance(c, tuple):
        return tuple(_copy(x) for x in c)
    return replace(c, pixels=np.array(c.pixels), ids=np.array(c.ids), std=np.array(c.std))


def kept(key: tuple | None) -> list | None:
    """The run's [(key, corners)] as found before (copies), None when not kept."""
    got = _KEPT.get(key) if key is not None else None
    return None if got is None else [(k, _copy(c)) for k, c in got]


def keep(key: tuple | None, found: list) -> None:
    """Keep a run's [(key, corners)] (copies) under ``key`` (nothing for None)."""
    if key is None:
        return
    _KEPT[key] = [(k, _copy(c)) for k, c in found]
    while len(_KEPT) > KEPT_RUNS:
        del _KEPT[next(iter(_KEPT))]


def forget() -> None:
    """Drop every run kept."""
    _KEPT.clear()
