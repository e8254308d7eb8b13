"""The report's figures as plotly figures that report.html draws in the browser (plotly.js,
embedded once): plain dicts and lists, no plotly Python objects and no matplotlib.

Each function takes what :func:`pincal.outputs.report.painter.figure_jobs` hands the PNG figures of
:mod:`pincal.outputs.report.figures` (the same data, the same titles and units: mm, px, mrad) and
returns ``{"data": [...], "layout": {...}}``:

* ``pixel_error``: per-image RMS corner error, classic model against calibrated, rejected images
  marked (paper Fig. 9); ``position_error`` the same per measured row [mm];
* ``board_positions``: board centres in the camera frame seen from above, measured (solvePnP)
  against predicted, and each prediction's distance from the measured centre (paper Fig. 10);
* ``convergence``: RMS residual at every evaluation of the fine stage, solves marked (Fig. 6);
* ``axes``: corner tracks, fitted circles and joint axes of the rough stage (Fig. 3);
* ``corrections``: identified joint placement corrections with 1-sigma error bars.

Drawing them in the browser is what keeps a fit from observations.json near a second: the
matplotlib PNGs (``fit --png``) cost 0.6 s of import and 0.15-0.35 s a figure.
"""

from __future__ import annotations

import numpy as np

BLUE, RED, BLACK = "#1f77b4", "#d62728", "#000000"
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
         "#7f7f7f", "#bcbd22", "#17becf")
HEIGHT = 460


def nums(a, digits: int = 5) -> list:
    """A flat list of floats rounded to ``digits`` decimals, None where not finite (a gap in
    a plotly line; JSON has no NaN)."""
    a = np.round(np.asarray(a, float).ravel(), digits)
    ok = np.isfinite(a)
    if ok.all():
        return a.tolist()
    return [v if k else None for v, k in zip(a.tolist(), ok.tolist(), strict=True)]


def _layout(title: str, **kw) -> dict:
    out = {"title": {"text": title, "font": {"size": 15}}, "height": HEIGHT,
           "margin": {"l": 70, "r": 20, "t": 60, "b": 60},
           "legend": {"font": {"size": 11}}, "hovermode": "closest"}
    out.update(kw)
    return out


def _axis(title: str, log: bool = False, **kw) -> dict:
    out = {"title": {"text": title}, "showgrid": True, "gridcolor": "#e5e5e5",
           "zeroline": False}
    if log:  # decades only: the minor labels crowded the axis
        out.update(type="log", dtick=1)
    out.update(kw)
    return out


def _per_row(imgs: list, before: list, after: list, unit: str, ylabel: str, title: str,
             log: bool, totals: tuple[float, float], digits: int) -> dict:
    names = [i["image"] for i in imgs]
    data = [{"type": "scatter", "mode": "lines+markers", "x": names, "y": nums(before, digits),
             "name": f"classic (nominal): mean {totals[0]:.3f} {unit}",
             "marker": {"size": 5, "color": BLUE}, "line": {"width": 1.5}},
            {"type": "scatter", "mode": "lines+markers", "x": names, "y": nums(after, digits),
             "name": f"calibrated: mean {totals[1]:.3f} {unit} (rows kept)",
             "marker": {"size": 5, "color": "#ff7f0e"}, "line": {"width": 1.5}}]
    bad = [k for k, i in enumerate(imgs) if not i["used"]]
    if bad:
        data.append({"type": "scatter", "mode": "markers", "x": [names[k] for k in bad],
                     "y": nums(np.array(after, float)[bad], digits), "name": "rejected",
                     "marker": {"symbol": "x", "size": 10, "color": RED}})
    return {"data": data, "layout": _layout(
        title, xaxis=_axis("", tickangle=-60, tickfont={"size": 9}, type="category"),
        yaxis=_axis(ylabel, log=log), legend={"x": 0.01, "y": 0.99, "bgcolor": "#ffffffcc"})}


def pixel_error(report: dict) -> dict:
    imgs = [i for i in report["images"] if i["rms_px_before"] is not None]
    r = report["residuals_px"]
    return _per_row(imgs, [i["rms_px_before"] for i in imgs],
                    [i["rms_px_after"] for i in imgs], "px", "RMS corner error per image [px]",
                    "Pixel error per image (paper Fig. 9)", True,
                    (r["mean_before"], r["mean_after"]), 5)


def position_error(report: dict) -> dict:
    imgs = report["images"]
    e = report["errors"]
    return _per_row(imgs, [i["position_mm_before"] for i in imgs],
                    [i["position_mm_after"] for i in imgs], "mm", "position error [mm]",
                    "Position error per measured row", False,
                    (e["before"]["position_mm"]["mean"], e["after"]["position_mm"]["mean"]), 6)


def board_positions(measured: np.ndarray, classic: np.ndarray, calibrated: np.ndarray) -> dict:
    """Board centres (N, 3) [m] in the camera frame: x against the depth z, and each
    prediction's distance from the measured centre [mm]."""
    data = []
    for P, sym, color, lab in ((measured, "circle", BLACK, "measured (solvePnP)"),
                               (classic, "triangle-up", BLUE, "classic model"),
                               (calibrated, "cross-thin", RED, "calibrated model")):
        data.append({"type": "scatter", "mode": "markers", "x": nums(P[:, 0] * 1e3, 3),
                     "y": nums(P[:, 2] * 1e3, 3), "name": lab, "legendgroup": lab,
                     "marker": {"symbol": sym, "size": 6, "color": color,
                                "line": {"color": color, "width": 1.5}}})
    idx = list(range(len(measured)))
    for P, sym, color, lab in ((classic, "triangle-up", BLUE, "classic model"),
                               (calibrated, "cross-thin", RED, "calibrated model")):
        data.append({"type": "scatter", "mode": "lines+markers", "x": idx,
                     "y": nums(np.linalg.norm(P - measured, axis=1) * 1e3, 5),
                     "xaxis": "x2", "yaxis": "y2", "name": lab, "legendgroup": lab,
                     "showlegend": False, "line": {"width": 1, "color": color},
                     "marker": {"symbol": sym, "size": 5, "color": color,
                                "line": {"color": color, "width": 1.5}}})
    return {"data": data, "layout": _layout(
        "Measured against predicted board positions (paper Fig. 10)",
        xaxis=_axis("x [mm] (camera frame)", domain=[0, 0.44]),
        yaxis=_axis("z: depth [mm]"),
        xaxis2=_axis("image", domain=[0.56, 1], anchor="y2"),
        yaxis2=_axis("distance to measured [mm]", log=True, anchor="x2"),
        annotations=[_subtitle("Board centres in the camera frame, from above", 0.22),
                     _subtitle("Distance of each prediction from the measured centre", 0.78)],
        legend={"orientation": "h", "y": -0.18})}


def _subtitle(text: str, x: float) -> dict:
    return {"text": text, "x": x, "y": 1.02, "xref": "paper", "yref": "paper",
            "showarrow": False, "xanchor": "center", "yanchor": "bottom",
            "font": {"size": 12}}


def convergence(history: list, unit: str = "RMS pixel residual [px]", solves: list = ()) -> dict:
    """RMS residual at every evaluation, each solve of the fine stage marked."""
    h = np.array(history, float).reshape(-1, 2)
    shapes, notes = [], []
    start = 0
    for k, (stage, nfev, _) in enumerate(solves):
        end = start + int(nfev)
        shapes.append({"type": "line", "xref": "x", "yref": "paper", "x0": end + 0.5,
                       "x1": end + 0.5, "y0": 0, "y1": 1,
                       "line": {"color": "grey", "width": 1, "dash": "dash"}})
        notes.append({"text": f"{stage} {k + 1}" if stage == "robust" else stage,
                      "x": (start + end) / 2 + 0.5, "y": 1.0, "xref": "x", "yref": "paper",
                      "showarrow": False, "yanchor": "bottom", "font": {"size": 10}})
        start = end
    if len(h):
        notes.append({"text": f"{h[-1, 1]:.3f}", "x": float(h[-1, 0]),
                      "y": float(np.log10(max(h[-1, 1], 1e-300))), "xref": "x", "yref": "y",
                      "showarrow": False, "yanchor": "bottom", "xanchor": "right",
                      "font": {"size": 11}})
    return {"data": [{"type": "scatter", "mode": "lines+markers", "x": nums(h[:, 0], 0),
                      "y": nums(h[:, 1], 6), "name": "RMS", "marker": {"size": 5},
                      "showlegend": False}],
            "layout": _layout("Fine identification convergence (paper Fig. 6)",
                              xaxis=_axis("residual evaluation"),
                              yaxis=_axis(unit.replace("\n", "<br>"), log=True),
                              shapes=shapes, annotations=notes,
                              margin={"l": 80, "r": 20, "t": 80, "b": 60})}


def circle_lines(circles, points: int, most: int = 6) -> np.ndarray | None:
    """A few (``most``) of a joint's fitted circles [m] as one polyline (K, 3), the circles
    apart by NaN rows; None without circles."""
    chosen = circles[:: max(1, len(circles) // most)]
    if not len(chosen):
        return None
    n = np.array([c.normal for c in chosen], float)  # (C, 3) unit normals
    # e1 = n x x-axis (n x y-axis for a normal along x), e2 = n x e1: the circle's plane
    e1 = np.stack([np.zeros(len(n)), n[:, 2], -n[:, 1]], axis=1)
    along_x = np.linalg.norm(e1, axis=1) < 1e-6
    e1[along_x] = np.stack([-n[along_x, 2], np.zeros(along_x.sum()), n[along_x, 0]], axis=1)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    t = np.linspace(0, 2 * np.pi, points)
    centre = np.array([c.center for c in chosen], float)
    radius = np.array([c.radius for c in chosen], float)
    ring = (centre[:, None] + radius[:, None, None] * (np.cos(t)[None, :, None] * e1[:, None]
                                                       + np.sin(t)[None, :, None] * e2[:, None]))
    gap = np.full((len(chosen), 1, 3), np.nan)
    return np.concatenate([ring, gap], axis=1).reshape(-1, 3)


def axes_figure(axes, tracks: list) -> dict:
    """axes: the rough stage's axes (or None) per joint; tracks: per joint {corner: (N, 3)}
    [m] or None. Two views of the camera frame, x-y as the camera sees it and x-z from above
    [mm]."""
    data = []
    for view, (i, k) in enumerate(((0, 1), (0, 2))):
        xa, ya = ("x", "y") if view == 0 else ("x2", "y2")
        for j, (a, tr) in enumerate(zip(axes, tracks, strict=True)):
            if a is None or tr is None:
                continue
            c = TAB10[j % 10]
            pts = np.vstack(list(tr.values()))
            common = {"xaxis": xa, "yaxis": ya, "legendgroup": a.joint}
            data.append({"type": "scattergl", "mode": "markers", "x": nums(pts[:, i] * 1e3, 2),
                         "y": nums(pts[:, k] * 1e3, 2), "marker": {"size": 2, "color": c},
                         "name": f"{a.joint} corners", "showlegend": False,
                         "hoverinfo": "skip", **common})
            rings = circle_lines(a.circles, 60)
            if rings is not None:
                C = rings
                data.append({"type": "scatter", "mode": "lines", "x": nums(C[:, i] * 1e3, 2),
                             "y": nums(C[:, k] * 1e3, 2), "line": {"width": 0.8, "color": c},
                             "name": f"{a.joint} circles", "showlegend": False,
                             "hoverinfo": "skip", **common})
            L = np.asarray(a.point) + np.outer([-0.3, 0.3], a.direction)
            data.append({"type": "scatter", "mode": "lines", "x": nums(L[:, i] * 1e3, 2),
                         "y": nums(L[:, k] * 1e3, 2), "line": {"width": 3, "color": c},
                         "name": a.joint, "showlegend": view == 0, **common})
    return {"data": data, "layout": _layout(
        "Rough identification: corner circles and joint axes, camera frame (paper Fig. 3)",
        xaxis=_axis("x [mm]", domain=[0, 0.45]),
        yaxis=_axis("y [mm]", scaleanchor="x", autorange="reversed"),
        xaxis2=_axis("x [mm]", domain=[0.55, 1], anchor="y2"),
        yaxis2=_axis("z: depth [mm]", anchor="x2", scaleanchor="x2"),
        annotations=[_subtitle("as the camera sees it (x right, y down)", 0.22),
                     _subtitle("from above (x against the depth z)", 0.78)])}


def corrections(report: dict) -> dict:
    """The identified joint placement corrections [mm, mrad] with their 1-sigma bars."""
    ps = [p for p in report["parameters"] if p["kind"] == "joint" and p["identifiable"]]
    data = []
    n = 1
    for view, (comps, unit) in enumerate(((("tx", "ty", "tz"), "mm"),
                                          (("rx", "ry", "rz"), "mrad"))):
        sel = [p for p in ps if p["component"] in comps]
        n = max(n, len(sel))
        xa, ya = ("x", "y") if view == 0 else ("x2", "y2")
        data.append({"type": "scatter", "mode": "markers", "xaxis": xa, "yaxis": ya,
                     "x": nums([p["estimate"] * 1e3 for p in sel], 6),
                     "y": [p["name"] for p in sel], "name": unit, "showlegend": False,
                     "marker": {"size": 6, "color": BLUE},
                     "error_x": {"type": "data", "array": nums([(p["std"] or 0.0) * 1e3
                                                                for p in sel], 6),
                                 "visible": True, "width": 3}})
    lay = _layout("Joint placement corrections (identified), 1 sigma",
                  xaxis=_axis("correction [mm]", domain=[0.18, 0.47], zeroline=True,
                              zerolinecolor="#000"),
                  yaxis=_axis("", type="category", tickfont={"size": 9}, automargin=True),
                  xaxis2=_axis("correction [mrad]", domain=[0.71, 1], anchor="y2",
                               zeroline=True, zerolinecolor="#000"),
                  yaxis2=_axis("", anchor="x2", type="category", tickfont={"size": 9},
                               automargin=True))
    lay["height"] = max(HEIGHT, 120 + 16 * n)
    return {"data": data, "layout": lay}


CHARTS = {"pixel_error": pixel_error, "position_error": position_error,
          "convergence": convergence, "corrections": corrections,
          "board_positions": board_positions, "axes": axes_figure}
"""The figures by name: each takes a job's arguments of
:func:`pincal.outputs.report.painter.figure_jobs` (without ``path``)."""


def charts(jobs: list) -> dict:
    """{name: plotly figure dict} of the jobs [(name, arguments, keyword arguments)]."""
    return {name: CHARTS[name](*args, **kwargs) for name, args, kwargs in jobs}
