"""Rendering a board as the camera sees it (the simulator's image maker).

For every pixel of the board's region of interest, S x S sub-pixel samples at offsets
``(k + 0.5) / S - 0.5`` around the pixel centre (OpenCV's convention: pixel (u, v) is centred at
(u, v)). Each sample is undistorted to a normalised ray (Newton's method on the camera model of
:mod:`pincal.model.camera`, tabulated once per camera at pixel centres and interpolated bilinearly,
an error below 1e-4 px for mild lenses), the ray meets the board plane (a homography), and the
board's printed texture is read there:

* chessboard: analytic squares, their pattern averaged exactly over a box the size of the
  pixel's footprint on the board (:func:`_checker`), so that a pixel's light changes
  continuously with an edge's position (point samples make a staircase of it: up to 0.18 px of
  error in a corner on a board square to the image); the samples then only place the board's
  outer edge against the scene;
* ChArUco: OpenCV's board image (``CharucoBoard.generateImage``) at ``TEXELS`` per square, read
  bilinearly, with texel i centred at board coordinate ``-s + (i + 0.5) s / TEXELS``.

The mean of the samples is the pixel's light; then optical blur (Gaussian), vignetting, noise and
8-bit quantisation. Getting any of the half-pixel conventions wrong shows up as a 0.2 px bias in
every corner; ``tests/test_simulate.py`` checks there is none.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..board import BoardSpec
from ..model.camera import project, undistort
from .bodies import draw_polygons, split_at_board
from .detect import charuco_board

BLACK, WHITE = 30.0, 220.0
TEXELS = 96


@dataclass(frozen=True)
class Look:
    """How images look: optics and sensor."""

    supersample: int = 4
    """Samples per pixel along each axis."""
    blur_sigma: float = 0.6
    """Optical blur, Gaussian std [px]."""
    noise_sigma: float = 2.0
    """Sensor noise std [grey levels of 255]."""
    vignetting: float = 0.25
    """Relative light loss at the image corners."""
    background: float = 105.0
    """Mean grey level of the scene behind the board."""


@dataclass(frozen=True)
class Realism:
    """What a real camera adds (``simulate --realism``), each with its strength (0: off); every
    random choice from the image's seeded generator.

    * ``defocus_px``: Gaussian blur std [px] added per unit of relative focus error,
      |z - focus_m| / focus_m, z the board centre's depth (a thin lens' circle of confusion);
    * ``motion_px``: length [px] of a linear motion smear in a random direction (the arm's
      vibration during the exposure);
    * ``light_gradient``: the largest relative change of the light across the image, in a
      random direction (a window, a lamp to one side);
    * ``glare``: the peak [grey levels] of a specular spot, with probability ``glare_p``, of
      ``glare_radius_px``, somewhere on the board;
    * ``shot_noise``: signal-dependent noise, std = sqrt(shot_noise x level) [grey levels];
    * ``jpeg_quality``: JPEG compression at this quality (0: none);
    * ``cable_p``: the probability of a cable (a dark curve ``cable_px`` wide) across the
      board."""

    defocus_px: float = 1.5
    focus_m: float = 1.3
    motion_px: float = 1.0
    light_gradient: float = 0.3
    glare: float = 90.0
    glare_p: float = 0.3
    glare_radius_px: float = 40.0
    shot_noise: float = 0.5
    jpeg_quality: int = 90
    cable_p: float = 0.1
    cable_px: float = 9.0


def realistic(img: np.ndarray, board_uv: np.ndarray, depth: float, real: Realism,
              rng: np.random.Generator, read_noise: float = 0.0) -> np.ndarray:
    """``img`` (float32 grey levels, before noise) as a real camera takes it (see
    :class:`Realism`); ``board_uv`` (K, 2) [px] the board's outline in the image, ``depth``
    [m] its centre's distance along the optical axis; ``read_noise`` [grey levels] the
    sensor's constant noise, added with the shot noise after the blurs. Returns 8-bit grey."""
    h, w = img.shape
    out = img.astype(np.float32).copy()
    lo, hi = board_uv.min(axis=0), board_uv.max(axis=0)
    if real.cable_p and rng.random() < real.cable_p:  # a cable across the board
        a = lo + rng.random(2) * (hi - lo)
        b = lo + rng.random(2) * (hi - lo)
        side = np.array([a[1] - b[1], b[0] - a[0]])
        mid = 0.5 * (a + b) + 0.3 * side * rng.uniform(-1, 1)
        t = np.linspace(-0.3, 1.3, 60)[:, None]
        curve = (1 - t) ** 2 * a + 2 * (1 - t) * t * mid + t ** 2 * b
        cv2.polylines(out, [np.round(curve).astype(np.int32)], False, 35.0,
                      max(int(round(real.cable_px)), 1), cv2.LINE_AA)
    if real.light_gradient:
        ang = rng.uniform(0, 2 * np.pi)
        uu = (np.arange(w, dtype=np.float32) - w / 2) / w
        vv = (np.arange(h, dtype=np.float32) - h / 2) / h
        ramp = np.cos(ang) * uu[None, :] + np.sin(ang) * vv[:, None]
        out *= 1.0 + real.light_gradient * ramp
    if real.glare and rng.random() < real.glare_p:
        c = lo + rng.random(2) * (hi - lo)
        yy, xx = np.ogrid[:h, :w]
        r2 = ((xx - c[0]) ** 2 + (yy - c[1]) ** 2) / (2.0 * real.glare_radius_px ** 2)
        out += real.glare * np.exp(-r2).astype(np.float32)
    sigma = real.defocus_px * abs(depth - real.focus_m) / real.focus_m
    if sigma > 0.05:
        out = cv2.GaussianBlur(out, (0, 0), sigma)
    if real.motion_px > 0.5:
        n = int(np.ceil(real.motion_px)) | 1
        k = np.zeros((n, n), np.float32)
        ang = rng.uniform(0, np.pi)
        c = (n - 1) / 2
        for s_ in np.linspace(-real.motion_px / 2, real.motion_px / 2, 4 * n):
            x, y = c + s_ * np.cos(ang), c + s_ * np.sin(ang)
            k[int(round(y)), int(round(x))] += 1.0
        out = cv2.filter2D(out, -1, k / k.sum())
    var = read_noise ** 2 + real.shot_noise * np.clip(out, 0, 255)
    out += (rng.normal(0.0, 1.0, out.shape) * np.sqrt(var)).astype(np.float32)
    img8 = np.clip(np.round(out), 0, 255).astype(np.uint8)
    if real.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", img8, [cv2.IMWRITE_JPEG_QUALITY, int(real.jpeg_quality)])
        img8 = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return img8


class UndistortionTable:
    """Normalised undistorted coordinates (x, y) of every pixel centre of one camera, with their
    image gradients, so that a sub-pixel sample at (u + du, v + dv) is read as
    x + du dx/du + dv dx/dv (the lens is smooth: the error is below 1e-4 px within a pixel)."""

    def __init__(self, intrinsics: np.ndarray, image_size: tuple[int, int]):
        w, h = image_size
        self.size = (w, h)
        U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        self.x, self.y = undistort(U, V, intrinsics)
        self.xu, self.xv = np.gradient(self.x, axis=1), np.gradient(self.x, axis=0)
        self.yu, self.yv = np.gradient(self.y, axis=1), np.gradient(self.y, axis=0)

    def region(self, u0: int, v0: int, ww: int, hh: int):
        """The six tables over a region of interest."""
        sl = (slice(v0, v0 + hh), slice(u0, u0 + ww))
        return tuple(t[sl] for t in (self.x, self.y, self.xu, self.xv, self.yu, self.yv))


def _charuco_texture(board: BoardSpec) -> np.ndarray:
    sx, sy = board.squares
    img = charuco_board(board).generateImage((sx * TEXELS, sy * TEXELS), marginSize=0,
                                             borderBits=1)
    return (BLACK + (WHITE - BLACK) * (img.astype(np.float32) / 255.0)).astype(np.float32)


def board_outline(board: BoardSpec, per_edge: int = 16) -> np.ndarray:
    """Points (4 * per_edge, 3) on the board's outer edge, white margin included [m]."""
    return board.outline(per_edge)


def background(image_size: tuple[int, int], look: Look, rng: np.random.Generator) -> np.ndarray:
    """A smooth scene behind the board (float32, grey levels)."""
    w, h = image_size
    gx, gy = rng.uniform(-15, 15, 2)
    u = np.linspace(-1, 1, w, dtype=np.float32)
    v = np.linspace(-1, 1, h, dtype=np.float32)
    return (look.background + gx * u[None, :] + gy * v[:, None]).astype(np.float32)


def render(camera_T_board: np.ndarray, board: BoardSpec, intrinsics: np.ndarray,
           table: UndistortionTable, look: Look, rng: np.random.Generator,
           occluder: np.ndarray | None = None, realism: Realism | None = None,
           bodies: list | None = None, others=()) -> np.ndarray:
    """An 8-bit grey image of the board at camera_T_board [m] (board frame in camera frame);
    with ``realism``, as a real camera takes it (:func:`realistic`, after the optics' blur and
    the vignetting, before the sensor noise). ``bodies``: [(vertices (V, 3) [m, camera frame],
    triangles (T, 3))] of the robot's links, drawn where they are in view, in front of the
    board where they pass between it and the camera (:mod:`pincal.vision.bodies`).
    ``others``: more boards in the same image [(camera_T_board, BoardSpec)] (a tree's targets),
    each drawn over what lies behind it."""
    w, h = table.size
    img = background((w, h), look, rng)
    front = []
    if bodies:
        front, back = split_at_board(bodies, camera_T_board)
        draw_polygons(img, back, intrinsics)  # the board hides these where it is
    views = sorted([(camera_T_board, board), *others],
                   key=lambda v: -float((v[0][:3, :3] @ v[1].centre() + v[0][:3, 3])[2]))
    for T_b, b in views:  # the farthest first: a nearer board hides it
        _draw_board(img, T_b, b, intrinsics, table, look)
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    pc = board_outline(board) @ R.T + t
    if occluder is not None:
        cv2.fillPoly(img, [np.round(occluder).astype(np.int32)], 70.0)
    draw_polygons(img, front, intrinsics)
    if look.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), look.blur_sigma)
    if look.vignetting:
        uu = (np.arange(w, dtype=np.float32) - w / 2) / (w / 2)
        vv = (np.arange(h, dtype=np.float32) - h / 2) / (h / 2)
        r2 = (uu[None, :] ** 2 + vv[:, None] ** 2) / 2.0
        img *= 1.0 - look.vignetting * r2
    if realism is not None:
        uv = project(pc, intrinsics) if np.all(pc[:, 2] > 0) else np.array([[0, 0], [w, h]])
        depth = float((R @ board.centre() + t)[2])
        return realistic(img, uv, depth, realism, rng, look.noise_sigma)
    if look.noise_sigma:
        img += rng.normal(0.0, look.noise_sigma, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _draw_board(img, camera_T_board, board, intrinsics, table, look) -> None:
    """One board drawn into ``img`` where it is in view (in place)."""
    w, h = table.size
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    pc = board_outline(board) @ R.T + t
    if not np.all(pc[:, 2] > 0):
        return
    uv = project(pc, intrinsics)
    u0 = int(max(0, np.floor(uv[:, 0].min()) - 3))
    u1 = int(min(w - 1, np.ceil(uv[:, 0].max()) + 3))
    v0 = int(max(0, np.floor(uv[:, 1].min()) - 3))
    v1 = int(min(h - 1, np.ceil(uv[:, 1].max()) + 3))
    if u1 > u0 and v1 > v0:
        img[v0:v1 + 1, u0:u1 + 1] = _board_region(camera_T_board, board, table, look,
                                                  img[v0:v1 + 1, u0:u1 + 1], u0, v0)


def _board_region(camera_T_board, board, table, look, bg, u0, v0):
    """Supersampled light of the pixels of one region (rows of bg), board over background."""
    hh, ww = bg.shape
    S = look.supersample
    offs = (np.arange(S) + 0.5) / S - 0.5
    # plane homography: normalised (x, y, 1) -> board (bx, by, 1)
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    Hb = np.column_stack([R[:, 0], R[:, 1], t])  # board (bx, by, 1) -> camera ray * depth
    Hinv = np.linalg.inv(Hb)
    X, Y, Xu, Xv, Yu, Yv = table.region(u0, v0, ww, hh)
    acc = np.zeros((hh, ww))
    tex = _charuco_texture(board) if board.type == "charuco" else None
    x0, y0, x1, y1 = board.extent()
    m = board.square_size
    s = board.square_size
    if tex is None:  # the squares' light over each whole pixel, once
        checker = _checker(Hinv, X, Y, Xu, Xv, Yu, Yv, s)
    for du in offs:
        for dv in offs:
            x = X + du * Xu + dv * Xv
            y = Y + du * Yu + dv * Yv
            q = Hinv[:, 0, None, None] * x + Hinv[:, 1, None, None] * y + Hinv[:, 2, None, None]
            front = q[2] > 0  # the ray meets the plane in front of the camera
            bx, by = q[0] / q[2], q[1] / q[2]
            on_board = front & (bx >= x0 - m) & (bx < x1 + m) & (by >= y0 - m) & (by < y1 + m)
            on_squares = (bx >= x0) & (bx < x1) & (by >= y0) & (by < y1)
            val = np.where(on_board, WHITE, bg)
            if tex is None:
                val = np.where(on_squares & on_board, checker, val)
            else:
                mapx = ((bx + s) / s * TEXELS - 0.5).astype(np.float32)
                mapy = ((by + s) / s * TEXELS - 0.5).astype(np.float32)
                sampled = cv2.remap(tex, mapx, mapy, cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE)
                val = np.where(on_squares & on_board, sampled, val)
            acc += val
    return (acc / (S * S)).astype(np.float32)


def _square_wave(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(-1)^floor(t) (+1 on the board's first square, whose squares are black where both
    axes' waves are +1) averaged over [t - w/2, t + w/2], w > 0 in squares: the difference of
    its integral, the triangle wave G(t) = |((t + 1) mod 2) - 1|, over w (the value itself where
    w is under 1e-9)."""
    def G(u):
        return np.abs(np.mod(u + 1.0, 2.0) - 1.0)
    sign = 1.0 - 2.0 * np.mod(np.floor(t), 2.0)
    wide = w > 1e-9
    ws = np.where(wide, w, 1.0)
    return np.where(wide, (G(t + 0.5 * ws) - G(t - 0.5 * ws)) / ws, sign)


def _checker(Hinv, X, Y, Xu, Xv, Yu, Yv, s):
    """The chessboard's light [grey levels] over each pixel of a region, its squares' pattern
    averaged over a box about the pixel's centre: 1 - 2 black = sx sy, with sx the square wave
    of bx / s averaged over the pixel's width in bx (the length of bx's gradient over (u, v),
    the width of a pixel's footprint along the board's x at φ = 0 and the same variance at any
    rotation φ against it), sy alike.

    Point samples of the pattern, however many, put an edge parallel to the pixel rows at one
    of S + 1 levels of light, a staircase in its position: on a board square to the image, the
    corners came out up to 0.18 px (0.10 px mean) from the truth with S = 4 on a render without
    noise, 0.012 px (0.020 px worst) with this average, whose light changes continuously with
    the edge's position (the rest is the corner fit's own pixel locking; 0.002 px at 7°)."""
    q = Hinv[:, 0, None, None] * X + Hinv[:, 1, None, None] * Y + Hinv[:, 2, None, None]
    qu = Hinv[:, 0, None, None] * Xu + Hinv[:, 1, None, None] * Yu  # dq/du
    qv = Hinv[:, 0, None, None] * Xv + Hinv[:, 1, None, None] * Yv
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / q[2]
        b = (q[0] * inv, q[1] * inv)
        w = [np.nan_to_num(np.hypot((qu[k] - b[k] * qu[2]) * inv, (qv[k] - b[k] * qv[2]) * inv))
             for k in (0, 1)]
    sx = _square_wave(np.nan_to_num(b[0]) / s, w[0] / s)
    sy = _square_wave(np.nan_to_num(b[1]) / s, w[1] / s)
    return WHITE + (BLACK - WHITE) * 0.5 * (1.0 + sx * sy)


def write_png(path, image: np.ndarray) -> None:
    cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
