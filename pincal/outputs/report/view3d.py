"""view3d.html: an interactive 3-D view of a fit (one self-contained file, plotly.js inside, that
works from disk with no network; report.html draws the same figure).

Everything is drawn in the robot's root frame [mm]:

* the arm at a few captured poses (home and the poses farthest from it): the joint origins
  joined, nominal chain against calibrated chain; and its collision geometry at home (the URDF's
  meshes or primitives), nominal against calibrated, translucent;
* the joint axes the rough stage measured (moved into the root frame by the calibrated
  sensor placement), beside the calibrated chain's axes;
* the camera: its frustum (the image corners back-projected through K to 0.3 m);
* the measured target at every used row (the board's outline, or the target frame's origin)
  against the calibrated model's prediction, and the residual from predicted to measured
  scaled up ``RESIDUAL_SCALE`` times so that a tenth of a millimetre shows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...model.geometry import invert
from ...model.placement import Mount
from .plotly_page import SCRIPT, draw_calls, write_page

RESIDUAL_SCALE = 100.0
"""How many times the measured-minus-predicted offsets are drawn longer than they are."""
POSES = 4
"""Arm poses drawn."""


def _line(P, name, color, width=4, dash=None, group=None, show=True):
    P = np.asarray(P) * 1e3
    return {"type": "scatter3d", "x": P[:, 0].tolist(), "y": P[:, 1].tolist(),
            "z": P[:, 2].tolist(), "mode": "lines+markers",
            "line": {"color": color, "width": width, "dash": dash},
            "marker": {"size": 2, "color": color}, "name": name,
            "legendgroup": group or name, "showlegend": show}


def _segments(pairs, name, color, width=2):
    """Many segments as one trace (None between them)."""
    xs, ys, zs = [], [], []
    for a, b in pairs:
        xs += [a[0] * 1e3, b[0] * 1e3, None]
        ys += [a[1] * 1e3, b[1] * 1e3, None]
        zs += [a[2] * 1e3, b[2] * 1e3, None]
    return {"type": "scatter3d", "x": xs, "y": ys, "z": zs, "mode": "lines",
            "line": {"color": color, "width": width}, "name": name}


def chain_lines(kin, q: np.ndarray) -> list[np.ndarray]:
    """The arm at joint values ``q`` as polylines (K, 3) [m, root frame], one per chain of a
    tree (root to each frame): the root, the joint origins that move the frame, the frame."""
    J = kin.joint_frames(q)[:, :3, 3]
    return [np.vstack([[0.0, 0.0, 0.0], J[kin.supports(frame)],
                       kin.forward(q[None], frame)[0][:3, 3]])
            for frame in (kin.tool_frame, *kin.frames)]


def _poses_to_draw(Q: np.ndarray, home: np.ndarray) -> list[int]:
    """Home (the row nearest it) and the rows farthest from it and from each other."""
    d = np.linalg.norm(Q - home, axis=1)
    chosen = [int(np.argmin(d))]
    while len(chosen) < min(POSES, len(Q)):
        gap = np.min([np.linalg.norm(Q - Q[c], axis=1) for c in chosen], axis=0)
        chosen.append(int(np.argmax(gap)))
    return chosen


def _bodies(nominal, cal, home: np.ndarray) -> list:
    """The robot's collision geometry at home, nominal (grey) and calibrated (red), as
    translucent meshes; none when the URDF's meshes cannot be loaded."""
    from ...body.collision import link_meshes
    from ...errors import InputError

    try:
        both = link_meshes(nominal.source, nominal.joint_names,
                           np.stack([np.zeros((nominal.n, 6)), cal.corrections]), home)
    except InputError:
        return []
    traces = []
    for meshes, label, color, opacity in zip(both, ("nominal links", "calibrated links"),
                                             ("#9e9e9e", "#d32f2f"), (0.18, 0.22),
                                             strict=True):
        for k, (_, V, F) in enumerate(meshes):
            P = np.round(V * 1e3, 2)
            traces.append({"type": "mesh3d", "x": P[:, 0].tolist(), "y": P[:, 1].tolist(),
                           "z": P[:, 2].tolist(), "i": F[:, 0].tolist(),
                           "j": F[:, 1].tolist(), "k": F[:, 2].tolist(), "color": color,
                           "opacity": opacity, "name": label, "legendgroup": label,
                           "showlegend": k == 0, "hoverinfo": "name"})
    return traces


def view3d_figure(fo, report: dict) -> dict:
    """The 3-D view of a fit (:class:`pincal.pipeline.FitOutcome`) as a plotly figure dict."""
    obs, data = fo.observations, fo.data
    tree = obs.tree
    mount = Mount(obs.mount) if tree is None else None
    in_hand = tree.carried if tree is not None else mount.in_hand
    carrier = tree.sensor_frame if tree is not None else None  # the frame carrying the sensor
    cal, S, G, _ = fo.model.state(fo.fine.x)
    nominal = fo.kin
    Q = data.observations.joint_values
    home = fo.rough.sweeps.home if fo.rough is not None else np.median(Q, axis=0)
    traces = []
    for k, i in enumerate(_poses_to_draw(Q, home)):
        for kin, label, color in ((nominal, "nominal chain", "#9e9e9e"),
                                  (cal, "calibrated chain", "#d32f2f")):
            for e, P in enumerate(chain_lines(kin, Q[i])):
                traces.append(_line(P, label, color, group=label, show=k == 0 and e == 0,
                                    dash="dot" if kin is nominal else None))
    traces += _bodies(nominal, cal, home)
    # the sensor in the root frame: fixed eye-to-hand, on the tool (or a tree's sensor frame)
    # eye-in-hand (at home)
    F_home = cal.forward(home[None], carrier)[0]
    root_T_sensor = (F_home @ invert(S)) if in_hand else invert(S)
    if obs.kind == "images":
        K = obs.camera.K
        w, h = obs.camera.image_size
        corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
        rays = np.column_stack([(corners - K[:2, 2]) / np.diag(K)[:2], np.ones(4)]) * 0.3
        c = root_T_sensor[:3, 3]
        ends = rays @ root_T_sensor[:3, :3].T + c
        traces.append(_segments([(c, e) for e in ends]
                                + [(ends[j], ends[(j + 1) % 4]) for j in range(4)],
                                "camera (frustum to 0.3 m)", "#1565c0"))
    # what the poses cannot show: with every axis parallel, where along it the sensor sits
    # (report.json identifiability.cannot_tell, kind common_axis)
    for entry in report.get("identifiability", {}).get("cannot_tell") or []:
        if entry["kind"] == "common_axis":
            u = np.asarray(entry["direction"], float)
            c = root_T_sensor[:3, 3]
            traces.append(_segments([(c - 0.25 * u, c + 0.25 * u)],
                                    "not seen: the sensor's place along the common axis (held "
                                    "at its start)", "#ff8f00", 4))
    # measured rough axes (in the sensor's frame, eye-to-hand) against the calibrated axes
    if fo.rough is not None and not in_hand:
        pts, dirs = cal.joint_axes(home)
        mine = [(p - 0.15 * u, p + 0.15 * u) for p, u in zip(pts, dirs, strict=True)]
        traces.append(_segments(mine, "calibrated joint axes", "#ef9a9a", 3))
        measured = []
        for j, a in enumerate(fo.rough.axes):
            if a is None:
                continue
            p = root_T_sensor[:3, :3] @ a.point + root_T_sensor[:3, 3]
            u = root_T_sensor[:3, :3] @ a.direction
            p = p + ((pts[j] - p) @ u) * u  # centred where the calibrated joint's origin is
            measured.append((p - 0.15 * u, p + 0.15 * u))
        traces.append(_segments(measured, "measured axes (rough stage)", "#2e7d32", 5))
    # targets: measured against predicted, residuals scaled up
    sensor_T_meas = obs.measured_sensor_T_target()
    ses, tgt = data.observations.session, data.observations.target
    pred = fo.model.sensor_T_target(fo.fine.x, Q, ses, tgt)
    Fq = cal.forward(Q, carrier)
    S_all = fo.model.placements(fo.model.full_vector(fo.fine.x))[0]
    S_row = S_all[np.zeros(len(Q), int) if ses is None else ses]  # each row's session's
    boards = (obs.boards if tree is not None and obs.kind == "images" else
              [obs.board] if obs.kind == "images" else [None])
    tgt = np.zeros(len(Q), int) if tgt is None else np.asarray(tgt, int)
    outlines, residuals = [], []
    for k, i in enumerate(data.rows):
        if sensor_T_meas[i] is None:
            continue
        board = boards[tgt[k]] if obs.kind == "images" else None
        pts = board.outline(4) if board is not None else np.zeros((1, 3))
        centre = board.centre() if board is not None else np.zeros(3)
        root_T_s = Fq[k] @ invert(S_row[k]) if in_hand else invert(S_row[k])
        m = root_T_s @ sensor_T_meas[i]
        p = root_T_s @ pred[k]
        cm = m[:3, :3] @ centre + m[:3, 3]
        cp = p[:3, :3] @ centre + p[:3, 3]
        residuals.append((cp, cp + RESIDUAL_SCALE * (cm - cp)))
        if obs.kind == "images":
            o = pts @ m[:3, :3].T + m[:3, 3]
            outlines += [(o[j], o[(j + 1) % len(o)]) for j in range(len(o))]
    if outlines:
        traces.append(_segments(outlines, "boards as measured (solvePnP)", "#616161", 1))
    if residuals:
        traces.append(_segments(residuals, f"measured - predicted, x{RESIDUAL_SCALE:g}",
                                "#ff6f00", 3))
    return {"data": traces,
            "layout": {"title": {"text": f"pincal: {Path(report['robot']).stem} ({obs.kind}, "
                                         f"{obs.mount}), "
                                         "root frame [mm]"},
                       "scene": {"aspectmode": "data"}, "legend": {"itemsizing": "constant"},
                       "margin": {"l": 0, "r": 0, "b": 0, "t": 40}}}


def write_view3d(fo, report: dict, path: Path, figure=None) -> Path:
    """view3d.html: the 3-D view (``figure``: a figure dict or its
    :func:`pincal.outputs.report.plotly_page.figure_script`; by default :func:`view3d_figure` of the
    fit) alone on a page, plotly.js inside."""
    fig = figure if figure is not None else view3d_figure(fo, report)
    page = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>pincal 3-D view</title>",
            "<style>html,body{margin:0;height:100%}</style>", SCRIPT, "</head><body>",
            "<div id='view3d' style='width:100%;height:100vh'></div>",
            draw_calls({"view3d": fig}), "</body></html>"]
    return write_page(Path(path), page)


def next_poses_figure(fo, report: dict, Q_next: np.ndarray) -> dict:
    """The 3-D view of a fit with the calibrated arm drawn at the next poses to take
    (``Q_next`` (K, n) chain joint values): the first bold, the others thin, in green (the
    live page of ``pincal watch``)."""
    fig = view3d_figure(fo, report)
    cal = fo.model.state(fo.fine.x)[0]
    for k, q in enumerate(np.atleast_2d(np.asarray(Q_next, float))):
        label = "next pose" if k == 0 else "poses after it"
        for e, P in enumerate(chain_lines(cal, q)):
            fig["data"].append(_line(P, label, "#2e7d32" if k == 0 else "#81c784",
                                     width=8 if k == 0 else 3, group=label,
                                     show=e == 0 and k <= 1))
    fig["layout"]["title"]["text"] = (f"next poses (green) on the calibration as it stands, "
                                      f"{len(np.atleast_2d(Q_next))} in all; root frame [mm]")
    return fig
