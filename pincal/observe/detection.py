"""Detection stage: images of a capture folder -> corners, intrinsics and board poses.

1. Corners in every robot and intrinsics image, over all CPU cores (OpenCV itself
   single-threaded in each worker so that two cores mean two images at once), in runs of
   consecutive images (:func:`runs`): a robot image a small joint step from the one before is
   searched first where that one's board was (:func:`capture_follows`), any other at half
   resolution first when the run's last board was close to the camera.
2. Intrinsics: K and dist from capture.yaml, or ``cv2.calibrateCamera`` on the intrinsics/ views
   joined by default by the robot views (many more views of the board: on the paper's protocol
   the focal length's error drops from ~1 px to ~0.1 px, and a focal length error scales every
   length the fit finds), with their RMS and per-intrinsic std.
3. Each robot image's board pose camera_T_board (solvePnP) and its reprojection RMS.

The result is a list of :class:`DetectionRecord`, which :mod:`pincal.observe.record` puts into the
observations record (observations.json), so that a fit can be rerun, inspected and tested
without the images.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..board import BoardSpec
from ..cores import processes
from ..errors import CaptureError, InputError
from ..inputs.captures import Capture
from ..vision import detect as _detect
from ..vision import intrinsics as _intrinsics
from ..vision import pnp as _pnp
from . import kept as _kept


@dataclass(frozen=True)
class DetectionRecord:
    """What was found in one image."""

    image: str
    """File name (under images/ or intrinsics/)."""
    found: bool
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Corner positions (M, 2) [px]."""
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """Board corner ids (M,)."""
    camera_T_board: np.ndarray | None = None
    """Board pose from solvePnP [m], robot images only."""
    rms_px: float = float("nan")
    """solvePnP reprojection RMS [px]."""
    reason: str = ""
    """Why the image is not used."""
    pixel_std: np.ndarray | None = None
    """(M,) [px]: each corner's predicted std from detection's model fit (NaN where the corner
    was not fitted), or None (observations written before it was kept)."""
    recovered: bool = False
    """The board was missed by the search and found where the first fit put it
    (:mod:`pincal.observe.recovery`)."""

    def to_dict(self) -> dict:
        d = {"image": self.image, "found": self.found, "reason": self.reason,
             "ids": self.ids.astype(int).tolist(), "pixels": self.pixels.tolist(),
             "camera_T_board": None if self.camera_T_board is None
             else self.camera_T_board.tolist(),
             "rms_px": None if not np.isfinite(self.rms_px) else float(self.rms_px)}
        if self.pixel_std is not None:
            d["pixel_std"] = [None if not np.isfinite(v) else float(v) for v in self.pixel_std]
        if self.recovered:
            d["recovered"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DetectionRecord:
        T = d.get("camera_T_board")
        std = d.get("pixel_std")
        return cls(d["image"], bool(d["found"]), np.array(d["pixels"], float).reshape(-1, 2),
                   np.array(d["ids"], int), None if T is None else np.array(T, float),
                   float("nan") if d.get("rms_px") is None else float(d["rms_px"]),
                   d.get("reason", ""),
                   None if std is None else np.array([np.nan if v is None else float(v)
                                                      for v in std]),
                   bool(d.get("recovered", False)))


def _std(c) -> np.ndarray | None:
    """The corners' predicted std (M,) [px] from detection, None if it gave none."""
    return c.std if len(c.std) == len(c.ids) and len(c.ids) else None


@dataclass(frozen=True)
class Detections:
    """The detection stage's output."""

    board: BoardSpec
    images: tuple[DetectionRecord, ...]
    intrinsics_images: tuple[DetectionRecord, ...]
    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    intrinsics_rms_px: float
    intrinsics_std: dict | None
    intrinsics_source: str
    """'capture.yaml', 'intrinsics images' or 'intrinsics and robot images'."""
    intrinsics_covariance: np.ndarray | None = None
    """(9, 9) of (fx, fy, cx, cy, k1, k2, p1, p2, k3) when calibrated from the images."""
    intrinsics_left_out: tuple = ()
    """Images whose board view calibrateCamera was run without: far worse than the others
    (:data:`pincal.vision.intrinsics.VIEW_K`)."""


# ------------------------------------------------------------------------------ corners
HINT_MAX_JOINT_STEP = float(np.radians(12.0))
"""[rad; m for a prismatic joint's column] A robot image whose joint readings differ from the
image before it by at most this in every column is searched first where that image's board
was (:func:`pincal.vision.detect.detect`'s ``hint``): a sweep's steps (10 degrees in the
paper's protocol) move the board by a fraction of its size. Larger steps (a new sweep, random
poses) search the whole image: a region that holds part of the board fails slowly (35-85 ms,
against 3-4 ms for a region that holds it and 19 ms for a whole 1080p image)."""
CHAIN_LENGTH = 8
"""Most images searched one after another in a worker, each where the one before found its
board when it follows it by a small joint step, else in the whole image (at half resolution
first when the run's last board was close): the runs are cut from the image list alone, so
the corners do not depend on how many workers there are."""


def small_steps(joint_table: np.ndarray) -> list[bool]:
    """For each row of joint readings (N, n): is it within ``HINT_MAX_JOINT_STEP`` of the row
    before in every column (False for the first row and next to a reading that is not
    finite)?"""
    Q = np.asarray(joint_table, float)
    return [False] + [bool(np.all(np.abs(Q[k] - Q[k - 1]) <= HINT_MAX_JOINT_STEP))
                      for k in range(1, len(Q))]


def capture_follows(capture: Capture) -> list[bool]:
    """For each robot image of a capture folder and then each intrinsics image: may its board
    be searched for first where the image before it had its board (:func:`small_steps`)? Never
    for the intrinsics images (no joint readings)."""
    return (small_steps(capture.joint_table)[:len(capture.images)]
            + [False] * len(capture.intrinsics_images))


TAIL_SHARE = 3
"""Near the end of a list of ``total`` images a run is at most 1 / TAIL_SHARE of the images
left (at least one): the last runs are short, so no worker waits long for the others at the
end (with runs of 8 one of two workers had waited 0.2 s)."""


def runs(items, follows, length: int = CHAIN_LENGTH, total: int | None = None):
    """The items, consumed one at a time, cut into runs [(item, follows the one before)] of
    ``length`` consecutive items, each with its flag from ``follows`` (one bool per item in
    the same order; False where it is shorter or None, and for a run's first item): each run
    is given as soon as it is complete. With ``total`` (how many items there are) the runs
    shrink near the end (``TAIL_SHARE``). An image that does not follow the one before starts
    no new run: it is searched in the whole image, at half resolution first when the run's
    last board was close (:func:`_chain`)."""
    flags = iter(follows or ())
    run: list = []
    cap, start = length, 0
    for k, item in enumerate(items):
        f = bool(next(flags, False))
        if len(run) >= cap:
            yield run
            run, start = [], k
        if not run and total is not None:
            cap = min(length, max(1, -(-(total - start) // TAIL_SHARE)))
        run.append((item, f and bool(run)))
    if run:
        yield run


def chains(follows: list[bool], length: int = CHAIN_LENGTH,
           total: int | None = None) -> list[list[int]]:
    """The image indices cut into :func:`runs`."""
    return [[k for k, _ in run] for run in runs(range(len(follows)), follows, length, total)]


_BOARD: list = []

HEAP_KEPT_BYTES = 64 * 2 ** 20
"""glibc's malloc hands blocks over 128 kB (a decoded image, the corner fit's arrays) back to
the system as soon as they are freed, and every image then faulted its memory in again: 0.55 s
of system time over 106 images of 1080p. Blocks up to this size are kept in the process' heap
instead (:func:`keep_heap`): 0.12 s. The fit's numeric stages do the same in the main process
(the fine stage's Jacobian factors are a few hundred kB an evaluation: 1.5-2 ms of its 26-30).
"""


def keep_heap() -> None:
    """Let glibc keep freed blocks up to ``HEAP_KEPT_BYTES`` for reuse (mallopt
    M_MMAP_THRESHOLD and M_TRIM_THRESHOLD) in this process (and those it forks); nothing where
    the C library is not glibc."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, HEAP_KEPT_BYTES)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 2 * HEAP_KEPT_BYTES)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def _init(board: BoardSpec):
    keep_heap()
    _BOARD[:] = [board]


def _chain(job: list) -> list:
    """[(key, Corners or None (unreadable image))] of a chain [(key, image, follows the image
    before)], the image a path (str) or decoded grey (None: undecodable), each image searched
    first where the one before found its board."""
    out, prev, scale = [], None, None
    for key, image, follow in job:
        gray = _detect.read_gray(image) if isinstance(image, str) else image
        if gray is None:
            out.append((key, None))
            prev = None
            continue
        if isinstance(_BOARD[0], tuple):  # a tree's boards: each found by its own marker ids
            size = (int(gray.shape[1]), int(gray.shape[0]))
            out.append((key, tuple(replace(_detect.detect(gray, b), image_size=size)
                                   for b in _BOARD[0])))
            continue
        c = _detect.detect(gray, _BOARD[0], prev if follow else None, scale)
        out.append((key, replace(c, image_size=(int(gray.shape[1]), int(gray.shape[0])))))
        prev = c.pixels if c.found and len(c.pixels) else None
        if prev is not None and len(prev) >= 3:
            scale = _detect.hint_spacing(prev, _BOARD[0])
    return out


class CornerSearch:
    """The corners of a list of images, searched in worker processes from the moment it is
    made: a fit starts it as soon as capture.yaml is read, and the solver's libraries import
    while the workers decode and search (on two cores that import then costs half its time).
    ``follows`` (one bool per image, default none): the images searched first where the image
    before found its board, in :func:`runs` (the same corners with any number of workers);
    ``groups``: the sizes of consecutive groups of the paths cut into runs separately
    (default: one).

    Use as a context manager (the workers stop on leaving it, also when the fit stops on bad
    input); :meth:`result` waits for every image."""

    def __init__(self, paths: list[Path], board: BoardSpec, workers: int = 0,
                 follows: list[bool] | None = None, groups: list[int] | None = None):
        self.paths = [Path(p) for p in paths]
        self.started = time.perf_counter()
        """When the search started (time.perf_counter)."""
        self._board = board
        self._pool = None
        self._results = None
        workers = processes(workers)
        # each group of consecutive paths (a capture's robot images, then its intrinsics
        # images) cut into runs of its own: the robot images' runs are then those of the same
        # frames in a recording
        flags = list(follows or ())  # runs() takes a missing flag for False
        self._jobs, start = [], 0
        for size in (groups or [len(self.paths)]):
            part = self.paths[start:start + size]
            self._jobs += [[(str(p), str(p), f) for p, f in run]
                           for run in runs(part, flags[start:start + size], total=len(part))]
            start += size
        # runs this process searched before, unchanged (pincal.observe.kept), are not searched
        self._done, self._todo = [], []
        for job in self._jobs:
            key = _kept.run_key(board, job)
            got = _kept.kept(key)
            if got is None:
                self._todo.append((key, job))
            else:
                self._done.append(got)
        jobs = [job for _, job in self._todo]
        if workers > 1 and len(jobs) > 1 and "fork" in mp.get_all_start_methods():
            self._pool = mp.get_context("fork").Pool(workers, initializer=_init,
                                                     initargs=(board,))
            self._results = self._pool.imap_unordered(_chain, jobs)

    def result(self, progress=None) -> dict:
        """{path: Corners or None (unreadable image)} for every image, in the order given."""
        out = {}
        if self._results is None:
            _init(self._board)
        key_of = {job[0][0]: key for key, job in self._todo}  # by a run's first image
        searched = (self._results if self._results is not None
                    else map(_chain, [job for _, job in self._todo]))
        for done in itertools.chain(self._done, searched):
            if done and done[0][0] in key_of:
                _kept.keep(key_of[done[0][0]], done)
            for path, c in done:
                out[path] = c
                if progress:
                    progress()
        return {p: out[str(p)] for p in self.paths}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> CornerSearch:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def capture_search(capture: Capture, workers: int = 0) -> CornerSearch | None:
    """The corner search of a capture folder's robot and intrinsics images, started now, each
    robot image that follows the one before by a small joint step (:func:`capture_follows`)
    searched first where that one's board was; None for a folder without images (measured
    poses or points) or a recording (whose frames are chosen by the chain's joints, known only
    once the URDF is read)."""
    if capture.observations != "images" or capture.recording is not None:
        return None
    paths = ([capture.image_path(n) for n in capture.images]
             + [capture.intrinsics_path(n) for n in capture.intrinsics_images])
    return CornerSearch(paths, _boards(capture), workers, capture_follows(capture),
                        [len(capture.images), len(capture.intrinsics_images)])


def _boards(capture: Capture):
    """What the corner search looks for: the board, or a tree's boards (a tuple)."""
    return tuple(capture.boards) if getattr(capture, "tree", None) is not None else capture.board


def find_corners(paths: list[Path], board: BoardSpec, workers: int = 0, progress=None,
                 follows: list[bool] | None = None, groups: list[int] | None = None) -> dict:
    """{path: Corners or None (unreadable image)} for every image, in parallel (``follows``
    and ``groups``: see :class:`CornerSearch`)."""
    with CornerSearch(paths, board, workers, follows, groups) as search:
        return search.result(progress)


def find_corners_in(frames, board: BoardSpec, workers: int = 0, progress=None,
                    follows: list[bool] | None = None, total: int | None = None) -> dict:
    """{key: Corners or None (undecodable)} of decoded images, (key, grey image or None) from
    an iterator consumed one at a time (a recording's frames), in :func:`runs` by ``follows``
    (one bool per frame, in the order they come) as :class:`CornerSearch` does: at
    most two chains per worker are ever in flight, so memory does not grow with the
    recording."""
    workers = processes(workers)
    out = {}
    jobs = ([(key, gray, f) for (key, gray), f in run]
            for run in runs(frames, follows, total=total))

    def take(done):
        for key, c in done:
            out[key] = c
            if progress:
                progress()

    if workers > 1 and "fork" in mp.get_all_start_methods():
        from collections import deque

        with mp.get_context("fork").Pool(workers, initializer=_init, initargs=(board,)) as pool:
            pending: deque = deque()
            for job in jobs:
                pending.append(pool.apply_async(_chain, (job,)))
                while len(pending) >= 2 * workers:
                    take(pending.popleft().get())
            while pending:
                take(pending.popleft().get())
    else:
        _init(board)
        for job in jobs:
            take(_chain(job))
    return out


def _recording_corners(capture: Capture, workers: int, progress, chain_joints) -> dict:
    """{frame name: Corners or None} of a recording: frames taken while the robot moved (or
    with no joint reading around them) are not decoded, their Corners say why."""
    from ..inputs.recording import frames

    sc = capture.scan
    still, reasons = capture.still(chain_joints if chain_joints is not None
                                   else sc.joint_names)
    wanted = np.flatnonzero(still)
    found = find_corners_in(((int(k), g) for k, g in frames(capture.recording, wanted)),
                            capture.board, workers, progress,
                            small_steps(np.asarray(capture.joint_table)[wanted]), len(wanted))
    out = {}
    for k, name in enumerate(sc.names):
        if still[k]:
            out[name] = found.get(k)
        else:
            out[name] = _detect.Corners(False, reason=reasons[k])
            if progress:
                progress()
    return out


# ------------------------------------------------------------------------------ the stage
def detect_capture(capture: Capture, workers: int = 0, progress_factory=None,
                   robot_images_join: bool = True, intrinsics=None,
                   max_views: int = 100, chain_joints=None,
                   search: CornerSearch | None = None) -> Detections:
    """Corners, intrinsics and board poses of a capture folder.

    ``intrinsics`` = (K, dist) overrides capture.yaml and the intrinsics images (evaluation with
    a calibration's own camera). ``max_views``: most views calibrateCamera is given (the
    intrinsics images first, then robot images evenly spread over the capture).
    ``chain_joints``: a recording's frames are used only while these joints stand still
    (default: every joint of its joint topic). ``search``: the :func:`capture_search` of this
    capture, already started."""
    board = capture.board
    rec = capture.recording is not None
    robot_paths = ([Path(n) for n in capture.images] if rec  # a recording: frame names
                   else [capture.image_path(n) for n in capture.images])
    intr_paths = [capture.intrinsics_path(n) for n in capture.intrinsics_images]
    bar = (progress_factory(len(robot_paths) + len(intr_paths), "detecting")
           if progress_factory else None)
    if search is not None and not rec and search.paths == robot_paths + intr_paths:
        found = search.result(bar.update if bar else None)
    elif rec:
        found = find_corners(intr_paths, board, workers, bar.update if bar else None)
    else:
        found = find_corners(robot_paths + intr_paths, _boards(capture), workers,
                             bar.update if bar else None, capture_follows(capture),
                             [len(robot_paths), len(intr_paths)])
    if rec:
        frames = _recording_corners(capture, workers, bar.update if bar else None,
                                    chain_joints)
        found.update({Path(k): c for k, c in frames.items()})
    if bar:
        bar.close()
    return detections_from(capture, found, robot_paths, intr_paths, robot_images_join,
                           intrinsics, max_views)


def _entries(capture: Capture, found: dict, robot_paths, intr_paths):
    """(robot entries [(row name, path, board, Corners)], intrinsics entries [(image name,
    board, Corners)]): one per robot image and board, a tree's image giving a row per target
    (``IMAGE@TARGET``), and one per intrinsics image (a tree's: the boards found in it)."""
    tree = getattr(capture, "tree", None)
    if tree is None:
        robot = [(n, p, capture.board, found[p])
                 for n, p in zip(capture.images, robot_paths, strict=True)]
        intr = [(p.name, capture.board, found[p]) for p in intr_paths]
        return robot, intr
    robot = [(f"{n}@{t.name}", p, b, found[p][k])
             for n, p in zip(capture.images, robot_paths, strict=True)
             for k, (t, b) in enumerate(zip(tree.targets, capture.boards, strict=True))]
    intr = []
    for p in intr_paths:
        seen = [(b, c) for b, c in zip(capture.boards, found[p], strict=True) if c.found]
        b, c = seen[0] if seen else (capture.boards[0], found[p][0])
        intr.append((p.name, b, c))
    return robot, intr


def detections_from(capture: Capture, found: dict, robot_paths=None, intr_paths=None,
                    robot_images_join: bool = True, intrinsics=None,
                    max_views: int = 100) -> Detections:
    """:func:`detect_capture`'s stage after the corner search: the corners ``found`` ({path:
    Corners or None}) of the capture's robot and intrinsics images checked, the intrinsics
    (given, capture.yaml's, or calibrated) and each robot image's board pose. ``watch`` calls
    it with the corners of the images arrived so far."""
    board = capture.board
    rec = capture.recording is not None
    if robot_paths is None:
        robot_paths = [capture.image_path(n) for n in capture.images]
    if intr_paths is None:
        intr_paths = [capture.intrinsics_path(n) for n in capture.intrinsics_images]
    for p, c in found.items():
        if c is None:
            if rec and p in robot_paths:
                raise CaptureError(str(capture.recording.path),
                                   f"frame {p} of {capture.recording.image_topic} cannot be "
                                   "decoded")
            where = capture.csv_path if p in robot_paths else p.parent
            raise CaptureError(str(p), f"unreadable or corrupt image (listed in {where})")
    w, h = capture.camera.image_size

    for p in robot_paths + intr_paths:  # the sizes of the images as decoded for detection
        c = found[p][0] if isinstance(found[p], tuple) else found[p]
        size = c.image_size
        if size is not None and size != (w, h):
            where = (f"frame {p} of {capture.recording.path}" if rec and p in robot_paths
                     else str(p))
            raise CaptureError(where, f"image size {size[0]}x{size[1]} differs from "
                               f"{w}x{h} ({capture.yaml_path})")
    robot, intr_entries = _entries(capture, found, robot_paths, intr_paths)

    def usable_view(c, b) -> bool:
        """Enough corners spread over a plane for calibrateCamera's homography start."""
        return c.found and _detect.spans_plane(c.ids, b)

    views_obj, views_px, views_name = [], [], []
    intr_records = []
    for name, b, c in intr_entries:
        intr_records.append(DetectionRecord(name, c.found, c.pixels, c.ids,
                                            reason=c.reason, pixel_std=_std(c)))
        if usable_view(c, b):
            views_obj.append(b.object_points(c.ids))
            views_px.append(c.pixels)
            views_name.append(f"intrinsics/{name}")
    robot_views = [(b.object_points(c.ids), c.pixels, name.split("@")[0])
                   for name, _, b, c in robot if usable_view(c, b)]
    left_out: tuple = ()
    if intrinsics is not None:
        K, dist = (np.asarray(v, float) for v in intrinsics)
        rms, std, source, cov = float("nan"), None, "given", None
    elif capture.camera.K is not None:
        K, dist = capture.camera.K, capture.camera.dist
        rms, std, source, cov = float("nan"), None, capture.camera.source, None
    else:
        source = "intrinsics images"
        if robot_images_join or not views_obj:
            room = max(max_views - len(views_obj), 0)
            if len(robot_views) > room:  # evenly spread over the capture, first and last in
                keep = np.unique(np.linspace(0, len(robot_views) - 1, room).round().astype(int))
                robot_views = [robot_views[k] for k in keep]
            views_obj += [o for o, _, _ in robot_views]
            views_px += [p for _, p, _ in robot_views]
            views_name += [n for _, _, n in robot_views]
            source = "intrinsics and robot images" if intr_paths else "robot images"
        if len(views_obj) < 3:
            raise InputError(f"{capture.root}: the board was found in {len(views_obj)} images "
                             "usable for the camera's intrinsics; at least 3 (better 10 or more, "
                             "tilted and spread over the view) are needed, or give camera.K and "
                             f"camera.dist in {capture.yaml_path}", culprit=str(capture.root))
        res = _intrinsics.calibrate(views_obj, views_px, (w, h))
        K, dist, rms, std, cov = res.K, res.dist, res.rms_px, res.std, res.covariance
        left_out = tuple(views_name[k] for k in res.left_out)
    records = []
    for name, _, b, c in robot:
        if not c.found:
            records.append(DetectionRecord(name, False, reason=c.reason))
            continue
        if len(np.unique(c.ids % b.cols)) < 2 or len(np.unique(c.ids // b.cols)) < 2:
            # a partial ChArUco view along one row or column: no plane, so no pose
            records.append(DetectionRecord(name, False, c.pixels, c.ids,
                                           reason="the corners found lie on one line",
                                           pixel_std=_std(c)))
            continue
        T, rms_i = _pnp.board_pose(b.object_points(c.ids), c.pixels, K, dist)
        if T is None:
            records.append(DetectionRecord(name, False, c.pixels, c.ids,
                                           reason="solvePnP failed", pixel_std=_std(c)))
            continue
        records.append(DetectionRecord(name, True, c.pixels, c.ids, T, rms_i,
                                       pixel_std=_std(c)))
    return Detections(board, tuple(records), tuple(intr_records), np.asarray(K, float),
                      np.asarray(dist, float).ravel(), (w, h), rms, std, source, cov, left_out)
