"""Rendered images kept by what made them, so that the same render is made once.

The simulator is deterministic: an image is a function of the board, the camera, the look, the
board's pose, the occluder, the seed of its noise and the bodies drawn in it, and of the code
that draws it. :func:`key` hashes all of these (the code as the bytes of the modules that
render); :func:`rendered` writes the image at ``path`` from the cache when the key is there, and
otherwise renders it and keeps a copy.

The cache is off unless the environment names its folder (:data:`ENV`): a user's
``pincal simulate`` renders every image. The tests set it to a folder of their run (shared by
pytest-xdist's workers), where fixtures and tests that render the same capture read it once.
Entries are written under a temporary name and renamed, so that two processes rendering the
same image at once leave one whole file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ENV = "PINCAL_RENDER_CACHE"
"""The environment variable that names the cache folder (unset or empty: no cache)."""

_CODE = ("vision/render.py", "vision/bodies.py", "model/camera.py", "board.py",
         "body/meshes.py")
_code_hash: str | None = None


def _code() -> str:
    """A hash of the modules whose code shapes an image (a change to them is a new key)."""
    global _code_hash
    if _code_hash is None:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for rel in _CODE:
            p = root / rel
            h.update(p.read_bytes() if p.is_file() else rel.encode())
        _code_hash = h.hexdigest()
    return _code_hash


def folder() -> Path | None:
    """The cache folder, or None when the cache is off."""
    where = os.environ.get(ENV, "")
    return Path(where) if where else None


def _feed(h, part) -> None:
    if part is None:
        h.update(b"\x00none")
    elif isinstance(part, np.random.SeedSequence):
        h.update(repr((part.entropy, part.spawn_key, part.pool_size)).encode())
    elif isinstance(part, np.ndarray | np.generic):
        a = np.ascontiguousarray(part)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    elif isinstance(part, list | tuple):
        h.update(b"[" + str(len(part)).encode())
        for p in part:
            _feed(h, p)
        h.update(b"]")
    elif isinstance(part, dict):
        h.update(b"{")
        for k in sorted(part):
            _feed(h, str(k))
            _feed(h, part[k])
        h.update(b"}")
    else:  # numbers, strings and frozen dataclasses (Look, Realism, BoardSpec): their repr
        h.update(repr(part).encode())


def key(*parts) -> str:
    """The hex key of an image made from ``parts`` (arrays, numbers, strings, seeds, tuples,
    dicts and frozen dataclasses), by the current rendering code."""
    h = hashlib.sha256(_code().encode())
    _feed(h, parts)
    return h.hexdigest()


def rendered(path: Path, parts: tuple | None, make) -> None:
    """The image of ``parts`` at ``path``: copied from the cache when it holds it, else
    ``make(path)`` writes it and the cache keeps a copy. ``parts`` None: not cacheable (made
    every time)."""
    root = folder()
    if root is None or parts is None:
        make(path)
        return
    k = key(*parts)
    entry = root / k[:2] / f"{k}{Path(path).suffix}"
    if entry.is_file():
        shutil.copyfile(entry, path)
        return
    make(path)
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = entry.with_name(f"{entry.name}.{os.getpid()}.part")
    shutil.copyfile(path, tmp)
    os.replace(tmp, entry)


@contextmanager
def one_at_a_time(*parts):
    """Held while a batch of images is rendered: a second process rendering the same batch
    (the same ``parts``) waits, then finds every image in the cache. A no-op when the cache is
    off (or where file locks are not to be had)."""
    root = folder()
    if root is None:
        yield
        return
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    (root / "locks").mkdir(parents=True, exist_ok=True)
    with open(root / "locks" / f"{key(*parts)}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
