"""Board corners in one image: chessboard (findChessboardCorners + cornerSubPix) or ChArUco,
each corner then fitted to the image's grey levels (:mod:`pincal.vision.subpixel`).

Pixel convention: OpenCV's, pixel (u, v) has its centre at (u, v); the camera model of
:mod:`pincal.model.camera` uses the same.

Chessboard: ``findChessboardCorners`` with ``CALIB_CB_FAST_CHECK`` (an image without a board is
rejected in milliseconds instead of seconds) on a lightly smoothed copy (``SEARCH_BLUR_PX``), then
``cornerSubPix`` on the same copy with a window of half the square's size in the image
(:func:`refine_half_window`), then the model fit on the raw image in a disc of that radius
(:func:`model_fitted`: corners the model does not describe are left out), then the check of
each corner against its neighbours (:func:`local_outliers`). OpenCV returns the corners row by
row but may start from either end; the board's colours decide (see :mod:`pincal.board`): the
square diagonally outside corner 0 is black, the one outside the last corner white. ChArUco:
``cv2.aruco.CharucoDetector``, then the model fit on the same half square's disc, on the pixels
along the corner's two lines that no marker reaches (the white margins between the squares'
edges and their markers, :func:`pincal.vision.subpixel.refine`'s strips); partial views are kept
with their corner ids.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from ..board import BoardSpec
from . import subpixel as _subpixel

MIN_CHARUCO_CORNERS = 6
NOT_FOUND = "no chessboard found"
"""The reason of a chessboard image whose search found no board."""


@dataclass(frozen=True)
class Corners:
    """The corners found in one image."""

    found: bool
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """Corner positions (M, 2) [px]."""
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """Corner ids (M,): index k of the board's inner corners."""
    reason: str = ""
    """Why nothing was found."""
    image_size: tuple | None = None
    """(width, height) [px] of the image searched (set by the caller that decoded it)."""
    std: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(M,) [px]: each corner's predicted std from the model fit (NaN where not fitted)."""


def read_gray(path) -> np.ndarray | None:
    """The image as 8-bit grey, or None if it cannot be decoded."""
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


ENCODINGS = ("mono8", "bgr8", "rgb8", "bgra8", "rgba8")
"""sensor_msgs/Image encodings a recording's frames may have."""


def gray_from_raw(data, height: int, width: int, step: int, encoding: str) -> np.ndarray:
    """8-bit grey of a sensor_msgs/Image's pixels (ValueError for another encoding)."""
    buf = np.frombuffer(memoryview(data), dtype=np.uint8)
    channels = {"mono8": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}.get(encoding)
    if channels is None:
        raise ValueError(f"image encoding '{encoding}' (pincal reads {', '.join(ENCODINGS)})")
    rows = buf[: height * step].reshape(height, step)[:, : width * channels]
    img = rows.reshape(height, width, channels) if channels > 1 else rows.reshape(height, width)
    code = {"bgr8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_RGB2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY}.get(encoding)
    return np.ascontiguousarray(img) if code is None else cv2.cvtColor(img, code)


def gray_from_encoded(data) -> np.ndarray | None:
    """8-bit grey of an encoded image (a sensor_msgs/CompressedImage's JPEG or PNG bytes), or
    None if it cannot be decoded."""
    buf = np.frombuffer(memoryview(data), dtype=np.uint8)
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if buf.size else None


def encode_png(gray: np.ndarray) -> bytes:
    """PNG bytes of an 8-bit image (a CompressedImage's data)."""
    ok, buf = cv2.imencode(".png", gray)
    return buf.tobytes()


def detect(gray: np.ndarray, board: BoardSpec, hint: np.ndarray | None = None,
           scale: float | None = None) -> Corners:
    """Corners of ``board`` in a grey image. ``hint``: the corners (M, 2) [px] of the board in
    an image taken just before from nearly the same pose; a chessboard is then searched for
    first in the region about them (:func:`hint_region`), and in the whole image if it is not
    found there. ``scale``: the corner spacing [px] (:func:`hint_spacing`) of a board seen in
    an image a little before, from any pose: at ``HALF_RES_SPACING_PX`` or more the whole
    image is searched at half resolution first (a close board; the camera on the wrist sees
    it close in every pose), then at full resolution if it is not found. ChArUco boards
    ignore both."""
    if board.type == "chessboard":
        return _chessboard(gray, board, hint, scale)
    return _charuco(gray, board)


SEARCH_BLUR_PX = 1.0
"""[px] Gaussian std of the copy the board is searched in and its corners refined on: sensor
noise, JPEG blocks and glare made the search on the raw image run 30-40 s and fail on a
realistic render (``simulate --realism``) that a 1-px blur finds in 10-20 ms; and the blur,
symmetric about a corner, averages the noise out of cornerSubPix without moving the corner
(with the wider window below, the mean error against the truth went from 0.046-0.056 px to
0.024-0.034 px on clean renders, from 0.084-0.088 to 0.066-0.073 px on realistic ones)."""


def refine_half_window(grid: np.ndarray) -> int:
    """cornerSubPix's half window [px] for corners on a grid (rows, cols, 2): half of the
    board's short spacing (the 10th percentile of the distances between neighbouring corners,
    so that a window stays inside its four squares where perspective shrinks them), between 2
    and 20. A wider window than a third of a square (the earlier rule) takes more of the
    blurred edges into the fit; half a square is the most that holds no other corner."""
    return int(np.clip(_short_spacing(grid) / 2.0, 2, 20))


def _grid(pixels: np.ndarray, ids: np.ndarray, board: BoardSpec) -> np.ndarray:
    """The corners (M, 2) [px] with ids ``ids`` on the board's grid (rows, cols, 2), NaN for
    those not found."""
    full = np.full((board.n_corners, 2), np.nan)
    full[ids] = pixels
    return full.reshape(board.rows, board.cols, 2)


def _short_spacing(grid: np.ndarray) -> float:
    """[px] The 10th percentile of the distances between neighbouring corners of a grid
    (rows, cols, 2), missing corners (NaN) left out; NaN if no two neighbours were found."""
    d = np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                        np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel()])
    d = d[np.isfinite(d)]
    return float(np.percentile(d, 10)) if d.size else float("nan")


HINT_GROW = 1.0
"""The region searched first for a board seen just before (:func:`hint_region`): that board's
bounding box grown on every side by this many times its width and height, and
``HINT_MARGIN_PX``. findChessboardCorners' time follows the area searched (19 ms on a 1080p
image, 3-4 ms on such a region of the Panda's rig): sweeps of one joint at a time move the
board by a fraction of its size between images."""
HINT_MARGIN_PX = 40


def hint_region(hint: np.ndarray, shape: tuple) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1) [px], the part of an image (of ``shape`` (height, width)) searched
    first for the board whose corners in an image just before were ``hint`` (M, 2) [px]."""
    lo, hi = np.min(hint, axis=0), np.max(hint, axis=0)
    grow = HINT_GROW * (hi - lo) + HINT_MARGIN_PX
    u0, v0 = np.maximum(np.floor(lo - grow).astype(int), 0)
    u1, v1 = np.minimum(np.ceil(hi + grow).astype(int) + 1, (shape[1], shape[0]))
    return int(u0), int(v0), int(u1), int(v1)


BLUR_REACH_PX = 4
"""[px] How far the search copy's blur reaches (``SEARCH_BLUR_PX`` 1: a 7-px kernel); a corner
found in a region keeps cornerSubPix's window this much more away from the region's edge, where
the region's blur differs from the whole image's."""


HALF_RES_SPACING_PX = 36.0
"""[px] A board seen just before with corners this far apart (squares of 18 px and more at half
resolution: the camera on the wrist, a board close to it) is searched for in the region at half
resolution (cv2.pyrDown, a quarter of the pixels; its corners doubled are where cornerSubPix
starts at full resolution)."""


def hint_spacing(hint: np.ndarray, board: BoardSpec) -> float:
    """[px] The mean spacing of a board's corners from their convex hull's area over the
    grid's (cols - 1) (rows - 1) squares: how large the board seen just before was."""
    hull = cv2.convexHull(np.asarray(hint, np.float32).reshape(-1, 1, 2))
    cells = max((board.cols - 1) * (board.rows - 1), 1)
    return float(np.sqrt(cv2.contourArea(hull) / cells))


def _smoothed(part: np.ndarray) -> np.ndarray:
    """The copy the board is searched in and refined on (``SEARCH_BLUR_PX``)."""
    return cv2.GaussianBlur(part, (0, 0), SEARCH_BLUR_PX) if SEARCH_BLUR_PX > 0 else part


def _find(gray: np.ndarray, board: BoardSpec, region=None, half_res: bool = False,
          search: np.ndarray | None = None):
    """findChessboardCorners in the smoothed copy of the image or of a region of it
    (u0, v0, u1, v1), or at half resolution (``half_res``); (smoothed copy at full resolution,
    its offset (u0, v0), corners (N, 2) [px] in the copy, cornerSubPix's half window) or None.
    A board found in a region with a corner's window within ``BLUR_REACH_PX`` of the region's
    edge counts as not found there. ``search``: the smoothed copy of the part, if made
    before."""
    flags = (cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
             | cv2.CALIB_CB_FAST_CHECK)
    u0, v0, u1, v1 = region or (0, 0, gray.shape[1], gray.shape[0])
    part = gray[v0:v1, u0:u1]
    if search is None and not half_res:
        search = _smoothed(part)
    ok, c = cv2.findChessboardCorners(cv2.pyrDown(part) if half_res else search,
                                      (board.cols, board.rows), flags=flags)
    if not ok:
        return None
    if search is None:  # a half-resolution find: the smoothed copy only once it is needed
        search = _smoothed(part)
    # pyrDown's pixel k lies on pixel 2k of its source
    c = c.reshape(-1, 2).astype(np.float32) * (2.0 if half_res else 1.0)
    half = refine_half_window(c.reshape(board.rows, board.cols, 2))
    if region is not None:
        room = half + 1 + BLUR_REACH_PX
        far = np.array([u1 - u0 - 1, v1 - v0 - 1]) - room
        if c.min() < room or np.any(c.max(axis=0) > far):
            return None
    return search, (u0, v0), c, half


def _chessboard(gray: np.ndarray, board: BoardSpec, hint: np.ndarray | None = None,
                scale: float | None = None) -> Corners:
    found = None
    if hint is not None and len(hint):
        hint = np.asarray(hint, float)
        found = _find(gray, board, hint_region(hint, gray.shape),
                      half_res=hint_spacing(hint, board) >= HALF_RES_SPACING_PX)
    if found is None and scale is not None and scale >= HALF_RES_SPACING_PX:
        whole = _smoothed(gray)  # made once for both searches of the whole image
        found = (_find(gray, board, half_res=True, search=whole)
                 or _find(gray, board, search=whole))
    elif found is None:
        found = _find(gray, board)
    if found is None:
        return Corners(False, reason=NOT_FOUND)
    search, offset, c, half = found
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    c = cv2.cornerSubPix(search, c.reshape(-1, 1, 2), (half, half), (-1, -1),
                         crit).reshape(-1, 2) + np.asarray(offset, np.float32)
    if _mirrored(c, board):
        # rows listed in the wrong order: the board frame would be left-handed in the image
        c = c.reshape(board.rows, board.cols, 2)[::-1].reshape(-1, 2).copy()
    if _starts_at_wrong_end(gray, c, board):
        c = c[::-1].copy()
    ids = np.arange(board.n_corners)
    c, good, std = model_fitted(gray, c.astype(np.float64), ids, board, half)
    keep = good & ~local_outliers(c, ids, board)
    return Corners(True, c[keep], ids[keep], std=std[keep])


MODEL_RMS_RATIO = 3.0
"""A corner whose model fit leaves residuals (RMS, grey levels) above this many times the
median of the image's corners is left out: the model of two lines and four squares does not
describe its window (a cable, the arm's edge or a glare across it)."""


def model_fitted(gray: np.ndarray, pixels: np.ndarray, ids: np.ndarray, board: BoardSpec,
                 half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners (M, 2) [px] with ids ``ids`` refined by :func:`pincal.vision.subpixel.refine`
    on discs of radius ``half`` [px] (on a ChArUco board, the disc's pixels along the corner's
    two lines that no marker reaches, :func:`charuco_margin`), which to keep (bool (M,)): not
    those whose fit failed or left more than ``MODEL_RMS_RATIO`` x the median residual, and
    their predicted std (M,) [px].
    A corner without a neighbour on one of its lines (nothing to start that line's direction
    from) or whose window leaves the image keeps its position, is kept, and has std NaN."""
    steps = _subpixel.line_steps(_grid(pixels, ids, board)).reshape(-1, 2, 2)[ids]
    dirs = _subpixel.unit(steps)
    can = np.isfinite(dirs).all(axis=(1, 2))
    out, good = pixels.copy(), np.ones(len(pixels), bool)
    std = np.full(len(pixels), np.nan)
    if not can.any():
        return out, good, std
    strip = charuco_margin(board) if board.type == "charuco" else 0.0
    fit = _subpixel.refine(gray, pixels[can], dirs[can], half, steps=steps[can], strip=strip)
    out[can], std[can] = fit.pixels, fit.std
    typical = np.median(fit.rms[fit.fitted]) if fit.fitted.any() else np.inf
    good[can] = ~(fit.fitted & (~fit.ok | (fit.rms > MODEL_RMS_RATIO * typical)))
    return out, good, std


LOCAL_CHECK_PX = 0.5
"""[px] A corner farther than this from where its neighbours put it (a homography through the
up to eight corners around it, which follows the lens' distortion over two squares) is left
out: a cable, a glare or an edge of an occluder across it has pulled it. 0 turns the check off."""


LOCAL_FAR_CHECK_PX = 1.0
"""[px] The same check for a corner with fewer than five of its eight neighbours (a corner of
the grid, or one beside corners left out: an occluder's edge): the homography of the corners
up to two squares away, extrapolated to it by a square (looser: the extrapolation carries
their noise and the distortion further). Before it such corners were kept unjudged, and one
of a board's grid corners, its three neighbours under the arm, was kept 19.9 px off."""


def local_outliers(pixels: np.ndarray, ids: np.ndarray, board: BoardSpec,
                   tol_px: float = LOCAL_CHECK_PX,
                   far_tol_px: float = LOCAL_FAR_CHECK_PX) -> np.ndarray:
    """bool (M,): the corners whose position disagrees by more than ``tol_px`` with the
    homography of their up to eight neighbours; those with fewer than five of these, by more
    than ``far_tol_px`` with the homography of the corners within two squares (if five or more
    of them are found; else kept: too few to judge)."""
    ids = np.asarray(ids, int)
    M = len(ids)
    if tol_px <= 0 or M < 6:
        return np.zeros(M, bool)

    # a corner's neighbours whose homographies it pulls may be named with it: left out too
    # (judged again without the named ones, a corner of a cable's cluster, 0.25 px off, passed)
    err, n = _neighbour_homography_errors(pixels, ids, board, np.arange(M), reach=1)
    out = (n >= 5) & np.isfinite(err) & (err > tol_px)
    few = np.flatnonzero(n < 5)
    if len(few) and far_tol_px > 0:
        err2, n2 = _neighbour_homography_errors(pixels, ids, board, few, reach=2)
        out[few] = (n2 >= 5) & np.isfinite(err2) & (err2 > far_tol_px)
    return out


def _neighbour_homography_errors(pixels: np.ndarray, ids: np.ndarray, board: BoardSpec,
                                 which: np.ndarray, reach: int) -> tuple[np.ndarray, np.ndarray]:
    """For the corners ``which`` (indices into ``ids``): the distance [px] between each and the
    point where the homography of its neighbours within ``reach`` squares (up to (2 reach + 1)^2
    - 1 of them) puts it, and how many neighbours were found.

    Every corner's homography at once: the DLT rows of its neighbours (board coordinates in
    squares about the corner, pixels about the neighbours' mean and in units of their spread; a
    missing neighbour's rows are zero), the null vector of each system by one batched
    eigendecomposition of its normal matrix."""
    cols, rows = board.cols, board.rows
    slot = np.full(cols * rows, -1)
    slot[ids] = np.arange(len(ids))
    gi, gj = ids[which] % cols, ids[which] // cols
    span = range(-reach, reach + 1)
    di, dj = np.array([(a, b) for b in span for a in span if (a, b) != (0, 0)]).T
    ni, nj = gi[:, None] + di, gj[:, None] + dj  # (m, k)
    inside = (ni >= 0) & (ni < cols) & (nj >= 0) & (nj < rows)
    nb = np.where(inside, slot[np.clip(nj, 0, rows - 1) * cols + np.clip(ni, 0, cols - 1)], -1)
    have = nb >= 0
    px = np.asarray(pixels, np.float64)
    P = px[np.where(have, nb, 0)]  # (m, k, 2)
    w = have[:, :, None].astype(float)
    n = have.sum(axis=1)
    mean = (P * w).sum(axis=1) / np.maximum(n, 1)[:, None]
    spread = np.sqrt((((P - mean[:, None]) ** 2).sum(axis=2) * have).sum(axis=1)
                     / np.maximum(n, 1)) + 1e-12
    u = (P[:, :, 0] - mean[:, None, 0]) / spread[:, None]
    v = (P[:, :, 1] - mean[:, None, 1]) / spread[:, None]
    x, y, one, z = di[None].astype(float) * have, dj[None].astype(float) * have, \
        have.astype(float), np.zeros(have.shape)
    A = np.zeros((len(which), 2 * len(di), 9))
    A[:, 0::2] = np.stack([x, y, one, z, z, z, -u * x, -u * y, -u * one], axis=2)
    A[:, 1::2] = np.stack([z, z, z, x, y, one, -v * x, -v * y, -v * one], axis=2)
    # the null vector: the eigenvector of A^T A (9 x 9) of the smallest eigenvalue, on
    # coordinates normalised as above (a batched SVD of the 16 x 9 systems took 2 ms an image);
    # h (m, 9), the corner's own board point being (0, 0, 1)
    h = np.linalg.eigh(np.transpose(A, (0, 2, 1)) @ A)[1][:, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        pu = h[:, 2] / h[:, 8] * spread + mean[:, 0]
        pv = h[:, 5] / h[:, 8] * spread + mean[:, 1]
    return np.hypot(pu - px[which, 0], pv - px[which, 1]), n


def missed(reason: str) -> bool:
    """True if ``reason`` is one :func:`detect` gives for a board it did not find (no
    chessboard, too few ChArUco corners): an image :func:`guided` may search again."""
    return reason == NOT_FOUND or "ChArUco corners" in reason


GUIDED_TOL_PX = 0.25
"""[px] How far a corner fitted from its predicted position may move from it and be kept
(:func:`guided`; its caller may allow more, from its model's residuals:
:mod:`pincal.observe.recovery`). The model fit starts at the prediction and converges to the
image's corner within its window (half a square); this bound keeps only corners where the image and
the model agree, so that a texture, an occluder's edge or a cable's crossing, which the fit may
also converge to, is not taken for one. On the realistic renders of ``benchmarks/realism.py`` a
fitted model's predictions of the boards the search missed lay 0.003-0.006 px (mean) from the true
corners; 0.25 px is also the distance within which the fit never rejects a corner
(``corner_k`` x ``corner_sigma_floor`` x sqrt(2)): at 0.5 px, one corner 0.40 px off the truth
came back on a realistic render."""
MIN_GUIDED_HALF_PX = 4
"""[px] The smallest window :func:`guided` fits a corner on (a disc of 49 pixels for the model's
ten parameters). On smaller ones the fit hardly moves from where it starts: on far ChArUco
boards (windows of 2-3 px) started 0.25 px off the truth, the fitted corners stayed 0.19-0.24 px
off, so a corner "found" there would be the prediction given back, not a measurement."""
GUIDED_STD_FRACTION = 0.25
"""A corner :func:`guided` keeps must be measured to a predicted std (detection's model fit) of at
most this fraction of the distance it may lie from its prediction: the image, not the start,
must decide where it is."""
GUIDED_STD_RATIO = 2.0
"""... and at most this many times the median predicted std of the board's fitted corners: a
corner beside a cable, its window partly covered, is measured worse than its neighbours (one,
2.5x the median, lay 0.19 px from the truth, 3.7 times its std) and pulled by what covers it."""
MIN_GUIDED_CORNERS = 8
"""Fewest corners an image searched by :func:`guided` must give, over three rows and three
columns of the board (a plane's worth for its pose, :func:`spans_plane`), to be used."""


def spans_plane(ids: np.ndarray, board: BoardSpec, least: int = 8) -> bool:
    """At least ``least`` corners (ids into the board's inner corners) over three rows and
    three columns: enough spread over the plane for a homography start (calibrateCamera) or a
    pose (a partial view along one row is not)."""
    ids = np.asarray(ids, int)
    return (len(ids) >= least and len(np.unique(ids % board.cols)) >= 3
            and len(np.unique(ids // board.cols)) >= 3)


def guided_window(predicted: np.ndarray, board: BoardSpec) -> int:
    """[px] The window :func:`guided` judges a board's squares by (under ``MIN_GUIDED_HALF_PX``
    it does not fit them), for the corners ``predicted`` (n_corners, 2) [px]:
    :func:`refine_half_window` on a chessboard, :func:`charuco_half_window` (the marker-free
    disc) on a ChArUco board. The fit itself is on half a square, as :func:`detect`'s."""
    pred = np.asarray(predicted, np.float64).reshape(board.n_corners, 2)
    if board.type == "chessboard":
        return refine_half_window(pred.reshape(board.rows, board.cols, 2))
    return charuco_half_window(pred, np.arange(board.n_corners), board)


def guided(gray: np.ndarray, board: BoardSpec, predicted: np.ndarray,
           tol_px: float = GUIDED_TOL_PX) -> Corners:
    """The corners of a board that :func:`detect` did not find, searched where a model puts
    them: ``predicted`` (n_corners, 2) [px], every corner of the board in id order (from a
    fitted calibration: the camera, the kinematics at the image's joint readings, the board on
    the tool).

    Each corner whose window (half a square about it, as :func:`refine_half_window`; on a
    ChArUco board, its pixels that no marker reaches) lies in the image is fitted to the
    grey levels from its prediction (:func:`model_fitted`: two lines and four squares, the
    fit's RMS against the image's other corners), and kept if the fit converged within
    ``tol_px`` of the prediction, to a predicted std of at most ``GUIDED_STD_FRACTION`` x
    ``tol_px`` and ``GUIDED_STD_RATIO`` x the board's median, and agrees with its neighbours
    (:func:`local_outliers`); windows under ``MIN_GUIDED_HALF_PX`` are not fitted (the fit
    would give its start back). A board partly hidden (a cable, a link of the arm, the image's
    edge) gives the corners that are plainly there; an image with fewer than
    ``MIN_GUIDED_CORNERS`` over three rows and three columns gives none (found False)."""
    pred = np.asarray(predicted, np.float64).reshape(board.n_corners, 2)
    ids = np.arange(board.n_corners)
    h, w = gray.shape[:2]
    if not np.isfinite(pred).all():
        return Corners(False, reason="the board's predicted corners are not finite")
    half = refine_half_window(pred.reshape(board.rows, board.cols, 2))  # the fit's window
    inside = ((pred[:, 0] >= half + 1) & (pred[:, 0] <= w - half - 2)
              & (pred[:, 1] >= half + 1) & (pred[:, 1] <= h - half - 2))
    few = Corners(False, reason=f"fewer than {MIN_GUIDED_CORNERS} corners where the "
                                "calibration puts the board")
    if inside.sum() < MIN_GUIDED_CORNERS:
        return few
    small = guided_window(pred, board)
    if small < MIN_GUIDED_HALF_PX:
        return Corners(False, reason=f"the board's squares are too small where the calibration "
                                     f"puts them (a window of {small} px)")
    sel = ids[inside]
    px, good, std = model_fitted(gray, pred[sel], sel, board, half)
    fitted = np.isfinite(std)
    typical = np.median(std[fitted]) if fitted.any() else np.nan
    keep = (good & (std <= GUIDED_STD_FRACTION * tol_px)  # NaN (not fitted) is not kept
            & (std <= GUIDED_STD_RATIO * typical)
            & (np.linalg.norm(px - pred[sel], axis=1) <= tol_px))
    px, sel, std = px[keep], sel[keep], std[keep]
    keep = ~local_outliers(px, sel, board)
    px, sel, std = px[keep], sel[keep], std[keep]
    if not spans_plane(sel, board, MIN_GUIDED_CORNERS):
        return few
    return Corners(True, px, sel, std=std)


def _mirrored(c: np.ndarray, board: BoardSpec) -> bool:
    """True if x (along a row) turned to y (down the columns) is left-handed in the image.

    The printed face is seen from the camera, and the board's z points away from the camera, so
    x cross y, drawn in image coordinates (u right, v down), must be positive.
    """
    ex = c[board.cols - 1] - c[0]
    ey = c[-board.cols] - c[0]
    return float(ex[0] * ey[1] - ex[1] * ey[0]) < 0.0


def _starts_at_wrong_end(gray: np.ndarray, c: np.ndarray, board: BoardSpec) -> bool:
    """True if the square outside corner 0 is lighter than the one outside the last corner."""
    s = board.square_size
    obj = board.object_points()[:, :2]
    H, _ = cv2.findHomography(obj, c, 0)
    probes = np.array([[-0.5 * s, -0.5 * s], [(board.cols - 0.5) * s, (board.rows - 0.5) * s]])
    # a small patch in each probe square
    offs = np.array([[dx, dy] for dx in (-0.15, 0, 0.15) for dy in (-0.15, 0, 0.15)]) * s
    vals = []
    for p in probes:
        pts = cv2.perspectiveTransform((p + offs).reshape(-1, 1, 2), H).reshape(-1, 2)
        u = np.clip(np.round(pts[:, 0]).astype(int), 0, gray.shape[1] - 1)
        v = np.clip(np.round(pts[:, 1]).astype(int), 0, gray.shape[0] - 1)
        vals.append(float(np.mean(gray[v, u])))
    return vals[0] > vals[1]


@lru_cache(maxsize=8)
def charuco_board(board: BoardSpec):
    """OpenCV's board: its markers first_id, first_id + 1, ... of the dictionary."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    ids = np.arange(board.first_id, board.first_id + board.n_markers, dtype=np.int32)
    if ids[-1] >= dictionary.bytesList.shape[0]:
        raise ValueError(f"markers {ids[0]}..{ids[-1]} are beyond {board.dictionary}'s "
                         f"{dictionary.bytesList.shape[0]}")
    return cv2.aruco.CharucoBoard(board.squares, board.square_size, board.marker_size,
                                  dictionary, ids)


@lru_cache(maxsize=8)
def _charuco_detector(board: BoardSpec):
    return cv2.aruco.CharucoDetector(charuco_board(board))


def charuco_margin(board: BoardSpec) -> float:
    """The white margin between a ChArUco square's edge and its marker, in squares: the
    corner's model is fitted on the pixels within it of either line through the corner (the
    board's grid lines), less ``pincal.vision.subpixel.STRIP_MARGIN_PX`` for the blur of the
    marker's edge. On the ChArUco speed rig (benchmarks/fit.py --speed, 94 images, 2,731
    corners), against the truth, from the marker-free disc (:func:`charuco_half_window`, the
    window before) to these strips: 0.062 -> 0.022 px mean, 0.66 -> 0.19 px worst; held-out
    0.044 -> 0.017 px and 3-D error 0.027 -> 0.020 mm."""
    return (board.square_size - board.marker_size) / (2.0 * board.square_size)


def charuco_half_window(pixels: np.ndarray, ids: np.ndarray, board: BoardSpec) -> int:
    """[px] The disc about a ChArUco corner that holds no marker (what the model fit's window
    was before it took the strips along the lines; :func:`guided` still skips a board whose
    disc is under ``MIN_GUIDED_HALF_PX``): sqrt(2) x the white margin about a marker (the
    nearest point of a marker is its corner, diagonally away) in units of the board's short
    corner spacing in the image, between 2 and 20 px (on the 30 mm / 22 mm board, a fifth of a
    square)."""
    spacing = _short_spacing(_grid(pixels, ids, board))
    if not np.isfinite(spacing):
        return 2
    return int(np.clip(np.sqrt(2.0) * charuco_margin(board) * spacing, 2, 20))


def _charuco(gray: np.ndarray, board: BoardSpec) -> Corners:
    corners, ids, _, _ = _charuco_detector(board).detectBoard(gray)
    if corners is None or ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        n = 0 if ids is None else len(ids)
        return Corners(False, reason=f"{n} ChArUco corners found (at least "
                                     f"{MIN_CHARUCO_CORNERS} needed)")
    ids = ids.ravel().astype(int)
    order = np.argsort(ids)
    px, ids = corners.reshape(-1, 2)[order].astype(float), ids[order]
    px, good, std = model_fitted(gray, px, ids, board,
                                 refine_half_window(_grid(px, ids, board)))
    keep = good & ~local_outliers(px, ids, board)
    if keep.sum() < MIN_CHARUCO_CORNERS:
        return Corners(False, reason=f"{int(keep.sum())} ChArUco corners agree with their "
                                     f"neighbours (at least {MIN_CHARUCO_CORNERS} needed)")
    return Corners(True, px[keep], ids[keep], std=std[keep])
