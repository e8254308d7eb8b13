"""The robot's own links in a rendered image: triangle meshes (the URDF's collision geometry at
a pose, in the camera frame) drawn flat-shaded, in front of the board where they pass between it
and the camera and behind it elsewhere.

Visibility against the board is exact for a flat board: every triangle is cut by the board's
plane (Sutherland-Hodgman against one plane), the part on the camera's side is drawn after the
board, the part beyond it before the board (so the board hides it). Among the links, polygons are
drawn far to near (the painter's algorithm, by mean depth), each shaded by the angle between its
normal and the viewing ray (Lambert, light from the camera). Vertices are projected through the
camera model with its distortion; polygon edges between them are straight in the image (the
triangles are small next to the lens' curvature).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..model.camera import project

DARK, SPAN = 60.0, 110.0
"""A link's grey level: DARK seen edge-on, DARK + SPAN facing the camera."""
NEAR_M = 0.02
"""[m] Polygons closer to the camera than this along its axis are not drawn."""


def _clip(poly: np.ndarray, s: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A convex polygon (k, 3) cut by a plane, ``s`` (k,) its vertices' signed distances:
    (the part where s > 0, the part where s <= 0), None for an empty part."""
    pos, neg = [], []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        sa, sb = s[i], s[(i + 1) % k]
        (pos if sa > 0 else neg).append(a)
        if (sa > 0) != (sb > 0):
            x = a + (b - a) * (sa / (sa - sb))
            pos.append(x)
            neg.append(x)
    return (np.array(pos) if len(pos) >= 3 else None, np.array(neg) if len(neg) >= 3 else None)


def split_at_board(bodies: list, camera_T_board: np.ndarray) -> tuple[list, list]:
    """(polygons on the camera's side of the board's plane, polygons beyond it): each polygon
    (k, 3) [m] in the camera frame, from ``bodies`` [(vertices (V, 3) [m, camera frame],
    triangles (T, 3))]."""
    R, t = camera_T_board[:3, :3], camera_T_board[:3, 3]
    n = R[:, 2]
    cam_side = -1.0 if float(n @ t) > 0 else 1.0  # the sign of the camera centre's side
    front, back = [], []
    for V, F in bodies:
        V = np.asarray(V, float)
        F = np.asarray(F, int)
        if len(F) == 0:
            continue
        s = ((V - t) @ n) * cam_side
        tri, st = V[F], s[F]
        pos = (st > 0).all(axis=1)
        neg = (st <= 0).all(axis=1)
        front += list(tri[pos])
        back += list(tri[neg])
        for k in np.flatnonzero(~(pos | neg)):
            a, b = _clip(tri[k], st[k])
            if a is not None:
                front.append(a)
            if b is not None:
                back.append(b)
    return front, back


def draw_polygons(img: np.ndarray, polys: list, intrinsics: np.ndarray) -> None:
    """Fill the polygons (k, 3) [m, camera frame] into ``img`` (float32 grey levels, in place),
    far to near, flat-shaded. Depths, normals, shades and pixels are computed for all the
    polygons at once (a link mesh has about a thousand); only the fills go one by one."""
    if not polys:
        return
    h, w = img.shape
    sizes = np.array([len(p) for p in polys])
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    flat = np.concatenate(polys)
    depth = np.add.reduceat(flat[:, 2], start) / sizes
    near = np.minimum.reduceat(flat[:, 2], start)
    p0 = flat[start]
    nrm = np.cross(flat[start + 1] - p0, flat[start + 2] - p0)
    view = np.add.reduceat(flat, start, axis=0) / sizes[:, None]
    lam = np.abs(np.einsum("ij,ij->i", nrm, view)) / np.maximum(
        np.linalg.norm(nrm, axis=1) * np.linalg.norm(view, axis=1), 1e-300)
    uv = project(flat, intrinsics)
    lo, hi = np.minimum.reduceat(uv, start), np.maximum.reduceat(uv, start)
    seen = (near >= NEAR_M) & (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < w) & (lo[:, 1] < h)
    pts = np.round(np.clip(uv, -4 * w, 4 * w) * 16).astype(np.int32)
    grey = DARK + SPAN * lam
    for k in np.argsort(-depth, kind="stable"):
        if seen[k]:
            cv2.fillConvexPoly(img, pts[start[k]:start[k] + sizes[k]], float(grey[k]),
                               cv2.LINE_8, 4)
