"""``python -m pincal`` with the corners of a simulated capture replaced by the truth's own.

Run as ``python benchmarks/_white.py SIGMA ARGS...``: the pincal command ARGS, with every
corner its detection found in a simulated capture folder (its robot images and its intrinsics
images; the folder as ``pincal simulate`` writes it, truth/ beside captures/) moved to where
the true rig projects it, plus white Gaussian noise of SIGMA px per axis, seeded by the
image's path, and each corner's std set to SIGMA. Which corners are found, and everything
after detection, is the product's own. What it tells apart: a fit's noise model (independent
corners of one std) from the renderer's and the detector's own systematic errors, which no
noise model of the fit holds (benchmarks/uncertainty.py ``--white-corners``).
"""

from __future__ import annotations

import json
import sys
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

_TRUTH: dict = {}


def _truth(sim: Path):
    """(truth.json, the true chain) of a simulated set, read once."""
    if sim not in _TRUTH:
        from pincal.model.chain import KinematicModel

        t = json.loads((sim / "truth" / "truth.json").read_text())
        _TRUTH[sim] = (t, KinematicModel.from_urdf(sim / "truth" / "truth.urdf",
                                                   t["tool_frame"]))
    return _TRUTH[sim]


def true_pixels(path: Path, ids: np.ndarray, board) -> np.ndarray:
    """Where the true rig projects the board corners ``ids`` in image ``path`` [px] (M, 2)."""
    from pincal.model.camera import Intrinsics, project

    sim = path.parent.parent.parent  # <set>/captures/{images,intrinsics}/<name>
    t, kin = _truth(sim)
    if path.parent.name == "intrinsics":
        T = np.array(t["intrinsics_images"][path.name])  # camera_T_board
    else:
        F = kin.forward(np.array(t["images"][path.name], float)[None])[0]
        if t["mount"] == "eye-in-hand":
            T = np.linalg.inv(F @ np.array(t["tool_T_camera"])) @ np.array(t["base_T_board"])
        else:
            T = np.array(t["camera_T_base"]) @ F @ np.array(t["tool_T_board"])
    P = board.object_points(np.asarray(ids, int))
    intr = Intrinsics(np.array(t["K"]), np.array(t["dist"]), tuple(t["image_size"]))
    return project(P @ T[:3, :3].T + T[:3, 3], intr.vector())


def whitened(found: dict, board, sigma: float) -> dict:
    """{path: Corners} with each found image's corners at the truth's plus N(0, sigma^2)."""
    out = {}
    for path, c in found.items():
        if c is not None and getattr(c, "found", False) and len(c.ids):
            p = Path(path)
            rng = np.random.default_rng(zlib.crc32(str(p).encode()))
            uv = true_pixels(p, c.ids, board)
            c = replace(c, pixels=uv + rng.normal(0.0, sigma, uv.shape),
                        std=np.full(len(uv), sigma) if len(c.std) else c.std)
        out[path] = c
    return out


def patch(sigma: float) -> None:
    """Every corner search of this process from now on: the truth's corners plus white noise
    (:func:`whitened`)."""
    import pincal.observe.detection as detection

    result = detection.CornerSearch.result
    find = detection.find_corners

    def search_result(self, progress=None):
        return whitened(result(self, progress), self._board, sigma)

    def find_corners(paths, board, *a, **k):
        return whitened(find(paths, board, *a, **k), board, sigma)

    detection.CornerSearch.result = search_result
    detection.find_corners = find_corners


def main(argv: list[str]) -> int:
    from pincal.cli import main as pincal_main

    patch(float(argv[0]))
    return pincal_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
