"""The simulator's images: every (path, camera_T_board, occluder, seed[, scene]) job rendered
(:mod:`pincal.vision.render`) and written, in forked processes (one per core by default), each
image taken from the render cache when it holds it (:mod:`pincal.simulate.cache`); the jobs of
a capture (its robot images, held-out images, intrinsics images, a recording's frames taken
while the arm moves) and an occluder across a board.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np

from ..board import BoardSpec
from ..cores import processes
from ..model.camera import Intrinsics, project
from ..model.chain import invert
from ..model.placement import Mount
from ..vision import render as _render
from .cache import one_at_a_time, rendered

_WORK: dict = {}


def _init_worker(state):
    _WORK.clear()
    _WORK.update(state)


def _render_one(job):
    path, camera_T_board, occluder, seed = job[:4]
    scene = job[4] if len(job) > 4 else None
    bodies = None
    if scene is not None and _WORK.get("links") is not None:  # (joint values, camera_T_root)
        q, camera_T_root = scene
        R, t = camera_T_root[:3, :3], camera_T_root[:3, 3]
        at = dict(zip(_WORK["joint_names"], q, strict=True))
        bodies = [(V @ R.T + t, F) for _, V, F in _WORK["links"].at(at, _WORK["corrections"])]

    def make(where):
        img = _render.render(camera_T_board, _WORK["board"], _WORK["intr"], _WORK["table"],
                             _WORK["look"], np.random.default_rng(seed), occluder,
                             _WORK.get("realism"), bodies)
        _render.write_png(where, img)

    rendered(Path(path), ("board", _WORK["board"], _WORK["intr"], _WORK["table"].size,
                          _WORK["look"], _WORK.get("realism"), camera_T_board, occluder, seed,
                          bodies), make)
    return str(path)


def render_all(jobs, board, intrinsics: Intrinsics, look, workers: int, progress=None,
               realism=None, links=None):
    """Render and write every (path, camera_T_board, occluder, seed[, (joint values,
    camera_T_root)]) job, in parallel. ``links``: (:class:`pincal.body.meshes.RobotMeshes`, the
    actual robot's corrections {joint: twist}) to draw the robot in the jobs that place it."""
    table = _render.UndistortionTable(intrinsics.vector(), intrinsics.image_size)
    state = {"board": board, "intr": intrinsics.vector(), "table": table, "look": look,
             "realism": realism, "links": links[0] if links else None,
             "corrections": links[1] if links else None,
             "joint_names": list(links[1]) if links else None}
    workers = processes(workers)
    batch = ("batch", board, intrinsics.vector(), intrinsics.image_size, look, realism,
             links is not None, [(Path(j[0]).name, *j[1:]) for j in jobs])
    with one_at_a_time(*batch):
        if workers > 1 and len(jobs) > 1 and "fork" in mp.get_all_start_methods():
            ctx = mp.get_context("fork")
            _init_worker(state)  # inherited by the forked workers
            with ctx.Pool(workers) as pool:
                for _ in pool.imap_unordered(_render_one, jobs, chunksize=2):
                    if progress:
                        progress()
        else:
            _init_worker(state)
            for job in jobs:
                _render_one(job)
                if progress:
                    progress()
    _WORK.clear()


def occluder(camera_T_board, board: BoardSpec, intr: np.ndarray) -> np.ndarray:
    """An image polygon hiding the middle third of the board (a cable, a hand)."""
    s = board.square_size
    x0, x1 = board.cols * s / 3.0, 2.0 * board.cols * s / 3.0
    y0, y1 = -2.0 * s, (board.rows + 1) * s
    corners = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]])
    pc = corners @ camera_T_board[:3, :3].T + camera_T_board[:3, 3]
    return project(pc, intr)


def render_captures(opts, rig, captures, heldout, freehand, occluded_names, cap_dir,
                     held_dir, progress_factory, moving=()) -> None:
    board, intr = opts.board, rig.intrinsics
    iv = intr.vector()

    def camera_T_board(q):
        return rig.camera_T_board(q)[0]

    links = None
    if opts.draw_links:
        from ..body.collision import package_dirs
        from ..body.meshes import RobotMeshes

        links = (RobotMeshes(rig.actual.source, package_dirs()),
                 dict(zip(rig.actual.joint_names, np.asarray(rig.actual.corrections),
                          strict=True)))
    mount = Mount(rig.mount)

    def scene(q):
        """(joint values, camera_T_root) for drawing the robot, or None."""
        if links is None:
            return None
        F = rig.actual.forward(rig.joints(q))[0]
        return (rig.joints(q)[0],
                rig.sensor @ invert(F) if mount.in_hand else np.asarray(rig.sensor))

    jobs = []
    seeds = np.random.SeedSequence(
        [opts.seed, 1] + ([] if opts.noise_seed is None else [opts.noise_seed])).spawn(
        len(captures) + len(heldout) + len(freehand))
    for k, (name, q) in enumerate(captures):
        T = camera_T_board(q)
        occ = occluder(T, board, iv) if name in occluded_names else None
        jobs.append((cap_dir / "images" / name, T, occ, seeds[k], scene(q)))
    for k, (name, q) in enumerate(heldout):
        jobs.append((held_dir / "images" / name, camera_T_board(q), None,
                     seeds[len(captures) + k], scene(q)))
    for k, T in enumerate(freehand):
        jobs.append((cap_dir / "intrinsics" / f"i{k:02d}.png", T, None,
                     seeds[len(captures) + len(heldout) + k]))
    if moving:  # a recording's frames taken while the arm moves (seeded apart)
        (cap_dir / "moving").mkdir(parents=True, exist_ok=True)
        more = np.random.SeedSequence([opts.seed, 3]).spawn(len(moving))
        for (k, q), seed in zip(moving, more, strict=True):
            jobs.append((cap_dir / "moving" / f"m{k:03d}.png", camera_T_board(q), None, seed,
                         scene(q)))
    progress = progress_factory(len(jobs), "rendering") if progress_factory else None
    render_all(jobs, board, intr, opts.look, opts.workers, progress.update if progress else None,
               opts.realism, links)
    if progress:
        progress.close()
