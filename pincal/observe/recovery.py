"""Boards the corner search missed, found where the first fit puts them.

``findChessboardCorners`` needs every inner corner of the board: a cable across it, a link of
the arm in front of part of it or a glare over a few squares, and the image is lost although
most of its corners are plainly there. The images lost are often a sweep's ends, the ones that
give a joint axis its leverage (on a realistic render of the UR5, three of five lost images were
joint 4's and joint 5's +-45 degree poses; with them back the fit's 3-D error fell from 0.0081
to 0.0066 mm).

After the fit, the calibrated model predicts each such board's corners: the board's corners
``p_k`` carried by sensor_T_target = camera_T_base . root_T_tool(q) . tool_T_board (the
mount's composition, :class:`pincal.model.placement.Mount`) at the image's joint readings q and
projected with the fitted intrinsics. On the realistic renders of ``benchmarks/realism.py`` the
predictions lay 0.003-0.006 px (mean) from the true corners. Each predicted corner is fitted to
the image from there and kept only where the image and the model agree
(:func:`pincal.vision.detect.guided`: within ``max(GUIDED_TOL_PX, RECOVERY_SIGMAS x sigma)`` of
the prediction, sigma the fit's residual std [px], and consistent with its neighbours); the fit
is then run again with the boards found (:func:`pincal.pipeline.fit_outcome`). A model that is
wrong predicts boards where the image has none of its corners, so nothing is recovered: the
search cannot confirm a wrong fit.

Only images whose board the search did not find are searched again (not corrupt images, nor a
recording's frames taken while the robot moved), and of those only the ones where the model
puts the whole board in front of the camera, at least ``MIN_GUIDED_CORNERS`` corners in the
image, and squares large enough for a measured corner (``MIN_GUIDED_HALF_PX``): the others are
not decoded again.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..inputs.captures import Capture
from ..model.camera import Intrinsics, project
from ..model.placement import Mount
from ..vision import detect as _detect
from ..vision import pnp as _pnp
from .detection import DetectionRecord
from .record import Observations

RECOVERY_SIGMAS = 5.0
"""A corner searched again may lie this many times the fit's residual std [px] from where the
fit puts it (and at least ``GUIDED_TOL_PX``, 0.25 px): a model that leaves larger residuals
predicts less well, and its corners are noisier (their predicted std may be a quarter of this
distance, ``GUIDED_STD_FRACTION``)."""
RECOVERY_STD_RATIO = 2.0
"""A board found again is used only if its corners' median predicted std [px] (detection's
model fit, ``pixel_std``) is at most this many times the median over the boards the search
found: the fit weighs every corner alike, and a board measured far worse than the others adds
more noise than information. On a realistic render of the UR5 with the arm drawn, a far,
defocused sweep end (squares of 12 px) came back with corners of 0.069 px std, 2.3x the
others', and the fit's 3-D error went from 0.0072 to 0.0133 mm with it."""


def candidates(obs: Observations) -> list[int]:
    """Rows whose board the search missed (:func:`pincal.vision.detect.missed`); none on a
    tree (its images show the boards in view, each searched by its own ids)."""
    if obs.kind != "images" or obs.tree is not None:
        return []
    return [i for i, r in enumerate(obs.images) if not r.found and _detect.missed(r.reason)]


def predicted_corners(fo, rows: list[int]) -> np.ndarray:
    """(len(rows), n_corners, 2) [px]: where the fit ``fo`` (a
    :class:`pincal.pipeline.FitOutcome`) puts every board corner in the images ``rows``; NaN
    for a corner behind the camera."""
    obs = fo.observations
    kin, S, G, iv = fo.model.state(fo.fine.x)
    intr = Intrinsics.from_vector(iv, obs.camera.image_size).vector()
    Q = obs.joint_values(fo.kin)[rows]
    T = Mount(obs.mount).compose(S, kin.forward(Q), G)
    P = obs.board.object_points()
    Pc = np.einsum("nij,kj->nki", T[:, :3, :3], P) + T[:, None, :3, 3]
    px = project(Pc.reshape(-1, 3), intr).reshape(len(rows), len(P), 2)
    px[Pc[..., 2] <= 0] = np.nan
    return px


def _in_view(px: np.ndarray, size: tuple[int, int]) -> int:
    w, h = size
    ok = np.isfinite(px).all(axis=1)
    ok[ok] &= ((px[ok, 0] >= 0) & (px[ok, 0] < w) & (px[ok, 1] >= 0) & (px[ok, 1] < h))
    return int(ok.sum())


def _grays(capture: Capture, names: list[str]):
    """(name, 8-bit grey image or None) of robot images or a recording's frames."""
    if capture.recording is None:
        for n in names:
            yield n, _detect.read_gray(capture.image_path(n))
        return
    from ..inputs.recording import frames

    index = {n: k for k, n in enumerate(capture.images)}
    name_of = {index[n]: n for n in names}
    for k, gray in frames(capture.recording, sorted(name_of)):
        yield name_of[int(k)], gray


def recover_boards(capture: Capture, fo) -> tuple[Observations, tuple[str, ...]]:
    """The observations of the fit ``fo`` with the boards the search missed that are found
    where ``fo`` puts them (records ``recovered``), and the names of their images."""
    obs = fo.observations
    rows = candidates(obs)
    if not rows:
        return obs, ()
    pred = predicted_corners(fo, rows)
    size = obs.camera.image_size
    tol = max(_detect.GUIDED_TOL_PX, RECOVERY_SIGMAS * float(fo.fine.sigma_px))
    wanted = {obs.images[i].image: (i, pred[k]) for k, i in enumerate(rows)
              if np.isfinite(pred[k]).all()
              and _in_view(pred[k], size) >= _detect.MIN_GUIDED_CORNERS
              and _detect.guided_window(pred[k], obs.board) >= _detect.MIN_GUIDED_HALF_PX}
    stds = [r.pixel_std for r in obs.images if r.found and r.pixel_std is not None]
    typical = float(np.nanmedian(np.concatenate(stds))) if stds else np.nan
    images = list(obs.images)
    found = []
    for name, gray in _grays(capture, list(wanted)):
        i, p = wanted[name]
        if gray is None or (gray.shape[1], gray.shape[0]) != tuple(size):
            continue
        c = _detect.guided(gray, obs.board, p, tol)
        if not c.found:
            continue
        std = float(np.nanmedian(c.std)) if np.isfinite(c.std).any() else np.nan
        if np.isfinite(typical) and not std <= RECOVERY_STD_RATIO * typical:
            images[i] = replace(images[i], reason=(
                f"{images[i].reason}; found where the fit puts it, but its corners' std "
                f"({std:.3f} px) is over {RECOVERY_STD_RATIO:g}x the other boards' "
                f"({typical:.3f} px)"))
            continue
        T, rms = _pnp.board_pose(obs.board.object_points(c.ids), c.pixels, obs.camera.K,
                                 obs.camera.dist)
        if T is None:
            continue
        images[i] = DetectionRecord(name, True, c.pixels, c.ids, T, rms, pixel_std=c.std,
                                    recovered=True)
        found.append(name)
    return (replace(obs, images=tuple(images)),
            tuple(sorted(found, key=lambda n: wanted[n][0])))
