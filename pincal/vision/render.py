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
from functools import lru_cache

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


_TABLES: dict = {}
"""The tables made in this process, by camera: a simulation's cameras are few and a table of
a 1920 x 1080 image takes about a second to make (one process renders many captures of one
camera in a test run or a benchmark)."""
_KEEP_TABLES = 4


class UndistortionTable:
    """Normalised undistorted coordinates (x, y) of every pixel centre of one camera, with their
    image gradients, so that a sub-pixel sample at (u + du, v + dv) is read as
    x + du dx/du + dv dx/dv (the lens is smooth: the error is below 1e-4 px within a pixel).
    Made once per camera and process (:data:`_TABLES`); the arrays are read-only."""

    def __new__(cls, intrinsics: np.ndarray, image_size: tuple[int, int]):
        k = (np.asarray(intrinsics, float).tobytes(), tuple(int(v) for v in image_size))
        table = _TABLES.get(k)
        if table is None:
            table = super().__new__(cls)
            table._make(intrinsics, image_size)
            if len(_TABLES) >= _KEEP_TABLES:
                _TABLES.pop(next(iter(_TABLES)))
            _TABLES[k] = table
        return table

    def _make(self, intrinsics: np.ndarray, image_size: tuple[int, int]) -> None:
        w, h = image_size
        self.size = (w, h)
        U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        self.x, self.y = undistort(U, V, intrinsics)
        self.xu, self.xv = np.gradient(self.x, axis=1), np.gradient(self.x, axis=0)
        self.yu, self.yv = np.gradient(self.y, axis=1), np.gradient(self.y, axis=0)
        for a in (self.x, self.y, self.xu, self.xv, self.yu, self.yv):
            a.flags.writeable = False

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
        img *= _vignette((w, h), look.vignetting)
    if realism is not None:
        uv = project(pc, intrinsics) if np.all(pc[:, 2] > 0) else np.array([[0, 0], [w, h]])
        depth = float((R @ board.centre() + t)[2])
        return realistic(img, uv, depth, realism, rng, look.noise_sigma)
    if look.noise_sigma:
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        noise *= np.float32(look.noise_sigma)
        img += noise
    np.round(img, out=img)
    np.clip(img, 0, 255, out=img)
    return img.astype(np.uint8)


_VIGNETTES: dict = {}


def _vignette(size: tuple[int, int], strength: float) -> np.ndarray:
    """1 - strength r^2 / 2 over the image (float32, read-only), r the distance from the centre
    in half-widths and half-heights; made once per size and strength."""
    k = (size, float(strength))
    if k not in _VIGNETTES:
        w, h = size
        uu = (np.arange(w, dtype=np.float32) - w / 2) / (w / 2)
        vv = (np.arange(h, dtype=np.float32) - h / 2) / (h / 2)
        v = 1.0 - strength * (uu[None, :] ** 2 + vv[:, None] ** 2) / 2.0
        v = v.astype(np.float32)
        v.flags.writeable = False
        if len(_VIGNETTES) >= _KEEP_TABLES:
            _VIGNETTES.pop(next(iter(_VIGNETTES)))
        _VIGNETTES[k] = v
    return _VIGNETTES[k]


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
    """Supersampled light of the pixels of one region (rows of bg), board over background.

    Only the pixels whose samples could differ are sampled. A chessboard's squares are averaged
    over each pixel exactly (:func:`_checker`), so its samples only place the two outlines (the
    squares' edge against the white margin, the board's edge against the scene); a ChArUco
    board's texture is read at every sample, but where the texels a pixel's samples read are
    all black or all white (inside a square or a marker cell), every sample reads the same. A
    pixel whose four corners lie on one side of both outlines (and, ChArUco, over texels of one
    colour) has the light all its samples would give: its samples lie in the convex hull of its
    corners, which the plane's homography keeps convex in front of the camera. Only the pixels
    an outline or a texture edge crosses are sampled."""
    hh, ww = bg.shape
    S = look.supersample
    offs = (np.arange(S) + 0.5) / S - 0.5
    # plane homography: normalised (x, y, 1) -> board (bx, by, 1)
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    Hb = np.column_stack([R[:, 0], R[:, 1], t])  # board (bx, by, 1) -> camera ray * depth
    Hinv = np.linalg.inv(Hb)
    X, Y, Xu, Xv, Yu, Yv = (a.ravel() for a in table.region(u0, v0, ww, hh))
    charuco = board.type == "charuco"
    x0, y0, x1, y1 = board.extent()
    m = s = board.square_size

    def at(x, y):
        """(in front, bx, by) of normalised points."""
        q = Hinv[:, 0, None] * x + Hinv[:, 1, None] * y + Hinv[:, 2, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return q[2] > 0, q[0] / q[2], q[1] / q[2]

    def texel(b):
        """Texture coordinate of board coordinate b (texel i centred at -s + (i + 0.5) s / T)."""
        return (b + s) / s * TEXELS - 0.5

    n = hh * ww
    front = np.ones(n, bool)
    # the extremes of the board coordinates of each pixel's four corners (NaN, where a corner
    # lies on the horizon, carries to the extremes and fails every test below, as it fails
    # each corner's own)
    b_lo = np.full((2, n), np.inf)
    b_hi = np.full((2, n), -np.inf)
    for du in (-0.5, 0.5):
        for dv in (-0.5, 0.5):
            f, bx, by = at(X + du * Xu + dv * Xv, Y + du * Yu + dv * Yv)
            front &= f
            for k, b in enumerate((bx, by)):
                np.minimum(b_lo[k], b, out=b_lo[k])
                np.maximum(b_hi[k], b, out=b_hi[k])
    (lx, ly), (hx, hy) = b_lo, b_hi
    # every corner left of, right of, below, above the squares (s) or the whole board (b)
    side = {"sl": hx < x0, "sr": lx >= x1, "sb": hy < y0, "st": ly >= y1,
            "bl": hx < x0 - m, "br": lx >= x1 + m, "bb": hy < y0 - m, "bt": ly >= y1 + m}
    inside_squares = (lx >= x0) & (hx < x1) & (ly >= y0) & (hy < y1)
    inside_board = (lx >= x0 - m) & (hx < x1 + m) & (ly >= y0 - m) & (hy < y1 + m)
    squares = front & inside_squares
    margin = front & inside_board & (side["sl"] | side["sr"] | side["sb"] | side["st"])
    scene = front & (side["bl"] | side["br"] | side["bb"] | side["bt"])
    flat = bg.ravel().astype(float)
    out = np.empty(n)
    out[margin] = WHITE
    out[scene] = flat[scene]
    if charuco:
        tex, white = _charuco_tables(board)
        th, tw = tex.shape
        k = np.flatnonzero(squares)
        t_lo, t_hi = texel(b_lo), texel(b_hi)  # texel() is monotonic, rounding included
        # the texels bilinear reads at any sample of the pixel: floor(lo) .. floor(hi) + 1
        i0 = np.clip(np.floor(t_lo[0, k]), 0, tw - 1).astype(int)
        i1 = np.clip(np.floor(t_hi[0, k]) + 1, 0, tw - 1).astype(int)
        j0 = np.clip(np.floor(t_lo[1, k]), 0, th - 1).astype(int)
        j1 = np.clip(np.floor(t_hi[1, k]) + 1, 0, th - 1).astype(int)
        count = (white[j1 + 1, i1 + 1] - white[j0, i1 + 1] - white[j1 + 1, i0]
                 + white[j0, i0])
        cells = (i1 - i0 + 1) * (j1 - j0 + 1)
        one = (count == 0) | (count == cells)
        out[k[one]] = tex[j0[one], i0[one]]  # every texel read the same
        squares = np.zeros(n, bool)
        squares[k[one]] = True
    else:  # the squares' light where a sample can fall on them (not the margin, the scene)
        checker = np.zeros(n)
        need = np.flatnonzero(~(margin | scene))
        checker[need] = _checker(Hinv, *(a[need] for a in (X, Y, Xu, Xv, Yu, Yv)), s)
        out[squares] = checker[squares]
    mixed = np.flatnonzero(~(squares | margin | scene))
    if len(mixed):
        Xm, Ym, Xum, Xvm, Yum, Yvm = (a[mixed] for a in (X, Y, Xu, Xv, Yu, Yv))
        acc = np.zeros(len(mixed))
        for du in offs:
            for dv in offs:
                f, bx, by = at(Xm + du * Xum + dv * Xvm, Ym + du * Yum + dv * Yvm)
                on_board = f & (bx >= x0 - m) & (bx < x1 + m) & (by >= y0 - m) & (by < y1 + m)
                on_squares = (bx >= x0) & (bx < x1) & (by >= y0) & (by < y1)
                val = np.where(on_board, WHITE, flat[mixed])
                if charuco:
                    inside = _read_texture(tex, texel(bx), texel(by))
                else:
                    inside = checker[mixed]
                acc += np.where(on_squares & on_board, inside, val)
        out[mixed] = acc / (S * S)
    return out.reshape(hh, ww).astype(np.float32)


REMAP_WIDTH = 4096
"""cv2.remap takes maps under 32767 columns: points are read in rows of this many."""


def _read_texture(tex: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    """The texture read bilinearly (cv2.remap, edges replicated) at texel coordinates (tx, ty)
    of any number of points."""
    n = len(tx)
    rows = max(1, -(-n // REMAP_WIDTH))
    mx = np.zeros(rows * REMAP_WIDTH, np.float32)
    my = np.zeros(rows * REMAP_WIDTH, np.float32)
    mx[:n], my[:n] = tx, ty
    out = cv2.remap(tex, mx.reshape(rows, REMAP_WIDTH), my.reshape(rows, REMAP_WIDTH),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n]


@lru_cache(maxsize=8)
def _charuco_tables(board: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """A ChArUco board's texture (:func:`_charuco_texture`) and the integral image of its white
    texels (cv2.integral: entry (j, i) counts the white texels above and left of it), made once
    per board; the texture holds two levels only, BLACK and WHITE."""
    tex = _charuco_texture(board)
    white = cv2.integral((tex > 0.5 * (BLACK + WHITE)).astype(np.uint8)).astype(np.int64)
    tex.flags.writeable = False
    white.flags.writeable = False
    return tex, white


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
    """The chessboard's light [grey levels] over pixels (arrays of any shape), its squares' pattern
    averaged over a box about the pixel's centre: 1 - 2 black = sx sy, with sx the square wave
    of bx / s averaged over the pixel's width in bx (the length of bx's gradient over (u, v),
    the width of a pixel's footprint along the board's x at φ = 0 and the same variance at any
    rotation φ against it), sy alike.

    Point samples of the pattern, however many, put an edge parallel to the pixel rows at one
    of S + 1 levels of light, a staircase in its position: on a board square to the image, the
    corners came out up to 0.18 px (0.10 px mean) from the truth with S = 4 on a render without
    noise, 0.012 px (0.020 px worst) with this average, whose light changes continuously with
    the edge's position (the rest is the corner fit's own pixel locking; 0.002 px at 7°)."""
    h0, h1, h2 = (Hinv[:, k].reshape((3,) + (1,) * np.ndim(X)) for k in range(3))
    q = h0 * X + h1 * Y + h2
    qu = h0 * Xu + h1 * Yu  # dq/du
    qv = h0 * Xv + h1 * Yv
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / q[2]
        b = (q[0] * inv, q[1] * inv)
        w = [np.nan_to_num(np.hypot((qu[k] - b[k] * qu[2]) * inv, (qv[k] - b[k] * qv[2]) * inv))
             for k in (0, 1)]
    sx = _square_wave(np.nan_to_num(b[0]) / s, w[0] / s)
    sy = _square_wave(np.nan_to_num(b[1]) / s, w[1] / s)
    return WHITE + (BLACK - WHITE) * 0.5 * (1.0 + sx * sy)


def write_png(path, image: np.ndarray) -> None:
    """An 8-bit PNG stored, not compressed (zlib level 0, no row filter): a render's sensor
    noise leaves zlib little to find, so compression costs time for a factor 2.3 in size.
    Measured on a 1920 x 1080 render: written in 2.3 ms and read in 3.1 ms (2.0 MB), where
    level 1 with the run-length strategy took 48 ms and 17 ms (0.9 MB) and OpenCV's default 79
    ms. The pixels are the same either way."""
    cv2.imwrite(str(path), image, [cv2.IMWRITE_PNG_COMPRESSION, 0,
                                   cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE])
