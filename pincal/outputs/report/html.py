"""One HTML page (report.html) gathering the figures and the tables of report.json.

The figures are drawn by the browser from plotly figure dicts (:mod:`pincal.outputs.report.charts`,
the 3-D view of :mod:`pincal.outputs.report.view3d`), with plotly.js embedded once: the page is one
self-contained file. PNG files of the figures (``fit --png``) are linked beside them."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .plotly_page import SCRIPT, draw_calls, write_page
from .summary import session_rows, start_label

DEFAULT_FRAME = "the robot's base"
"""What a report's accuracy figures are relative to when it does not say."""


def _rig_words(report: dict) -> str:
    """'tool frame F', or a tree's targets and where its camera is."""
    if report.get("mount") != "tree":
        return f"tool frame <code>{html.escape(report['tool_frame'])}</code>"
    targets = ", ".join(f"{html.escape(t['name'])} on <code>{html.escape(t['frame'])}</code>"
                        for t in report["targets"])
    where = (f"carried by <code>{html.escape(report['sensor_frame'])}</code>"
             if report.get("sensor_frame") else "fixed in the world")
    return f"targets {targets}; the camera {where}"


def _table(headers, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def _display_unit(p: dict) -> tuple[float, str]:
    """(scale, unit) to show a parameter in: mm for lengths, degrees for angles, px for the
    camera's focal lengths and centre (report.json keeps metres and radians)."""
    c = p["component"]
    if p["kind"] == "intrinsics":
        return (1.0, "px") if c in ("fx", "fy", "cx", "cy") else (1.0, "")
    if c in ("tx", "ty", "tz", "d", "a", "dx", "dy", "dz") or p["kind"] == "tool_points":
        return 1e3, "mm"
    return 180.0 / np.pi, "deg"


def _headline(report: dict) -> list[str]:
    """What a robot owner reads first: the verdict, the predicted tool accuracy, the held-out
    result (or how to get one)."""
    v = report.get("verdict") or {"ok": True, "reasons": []}
    acc = (report.get("accuracy") or {}).get("predicted_tool_std_mm")
    rel = (report.get("accuracy") or {}).get("predicted_relative_std_mm")
    colour, word = ("#e8f5e9", "Calibration usable") if v["ok"] else ("#ffebee", "SUSPECT")
    model = html.escape(report.get("model_file", "calibrated.urdf"))
    out = [f"<div id='headline' style='background:{colour};padding:8px 12px;"
           "border-radius:6px'>", f"<h2>{word}: <code>{model}</code></h2>"]
    if v["reasons"]:
        out.append("<ul>" + "".join(f"<li>{html.escape(r)}</li>" for r in v["reasons"])
                   + "</ul>")
    for d in report.get("diagnosis", ()):
        out.append("<p class='diagnosis' style='background:#fff3e0;padding:6px'><b>Diagnosis"
                   f":</b> {html.escape(d['message'])}</p>")
    where = (report.get("accuracy") or {}).get("task")
    label = "at the task poses"
    if not where:
        where, label = (report.get("accuracy") or {}).get("captured"), "at the captured poses"
    if where:
        px = (f"; the target in the image {where['target_rms_px']:.4f} px RMS"
              if where.get("target_rms_px") is not None else "")
        out.append(f"<p id='task_accuracy'>Predicted {label} ({where['poses']} poses), "
                   f"{html.escape(where['point'])} relative to "
                   f"{html.escape(where.get('relative_to', DEFAULT_FRAME))} (its placement "
                   f"aligned away): <b>{where['tool_rms_mm']:.4f} mm</b> RMS, "
                   f"{where['tool_max_mm']:.4f} mm max (1 sigma); rotation "
                   f"{where['rot_rms_deg']:.4f} deg RMS{px}.</p>")
        if where.get("unseen"):
            out.append("<ul>" + "".join(
                f"<li>not seen: <code>{html.escape(u['parameter'])}</code> moves this point by "
                f"up to {u['largest_mm_per_unit']:.3g} {html.escape(u.get('unit', ''))}: "
                f"{html.escape(u['why'])}</li>" for u in where["unseen"]) + "</ul>")
    if acc:
        out.append(f"<p>Predicted tool position accuracy (1 sigma) within the captured joint "
                   f"range: <b>{acc['mean']:.3f} mm</b> mean, {acc['max']:.3f} mm max in the "
                   "robot's root frame"
                   + (f"; relative to the best-aligned root frame (what a tracker check "
                      f"measures) {rel['mean']:.3f} mm mean, {rel['max']:.3f} mm max"
                      if rel else "") + ".</p>")
    val = (report.get("accuracy") or {}).get("validation")
    if val and "mean_px" in val:
        out.append(f"<p>Held out ({html.escape(val['captures'])}, {val['images']} images): "
                   f"<b>{val['mean_px']:.3f} px</b> mean ({val['classic_mean_px']:.3f} px "
                   "with the nominal model).</p>")
    elif val:
        out.append(f"<p>Held out ({html.escape(val['captures'])}, {val['rows']} rows): "
                   f"<b>{val['mean_mm']:.4f} mm</b> mean ({val['classic_mean_mm']:.4f} mm "
                   "with the nominal model).</p>")
    else:
        out.append("<p>The figures below are in-sample (the data the fit was made on). To "
                   "validate, capture other poses and run <code>python -m pincal fit ROBOT "
                   "CAPTURES/ -o OUT/ --validate OTHER/</code> (or <code>python -m pincal "
                   "evaluate</code>).</p>")
    out.append("</div>")
    return out


FIGURES = (("pixel_error", "Per image (Fig. 9)"), ("position_error", "Per measured row"),
           ("board_positions", "Board positions (Fig. 10)"),
           ("convergence", "Convergence (Fig. 6)"), ("axes", "Rough identification (Fig. 3)"),
           ("corrections", "Parameter corrections"))
"""The 2-D figures in the page's order, with their headings."""


def write_html(report: dict, figures: dict, path: Path, charts: dict | None = None,
               view: dict | None = None) -> Path:
    """report.html. ``figures``: {name: path} of the files written beside it (view3d.html, the
    PNGs); ``charts``: {name: plotly figure dict} drawn in the page; ``view``: the 3-D view's
    figure dict (or its serialized figure_script), drawn in the page too."""
    r = report["residuals_px"]
    charts = charts or {}
    drawn = {}
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>pincal: {html.escape(Path(report['robot']).name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
        "padding:2px 6px;font-size:13px;text-align:right}img{max-width:100%}"
        ".chart{width:100%;border:1px solid #eee}</style>",
        SCRIPT if charts or view else "",
        "</head><body>",
        f"<h1>pincal calibration of {html.escape(Path(report['robot']).name)}</h1>",
        f"<p>robot: {html.escape(report['robot'])}<br>captures: "
        f"{html.escape(report['captures'])}; {_rig_words(report)}; pincal "
        f"{html.escape(report['pincal_version'])}</p>",
    ]
    parts += _headline(report)
    if r is not None:
        parts += ["<h2>Pixel error</h2>", _table(["model", "mean [px]", "rms [px]"], [
            ["classic (nominal kinematics, best camera and board)", _f(r["mean_before"]),
             _f(r["rms_before"])],
            [start_label(report), _f(r["mean_rough"]), _f(r["rms_rough"])],
            ["calibrated", _f(r["mean_after"]), _f(r["rms_after"])]])]
    else:
        e = report["errors"]
        rows = [[label, _f(e[k]["position_mm"]["mean"], "{:.4f}"),
                 _f(e[k]["position_mm"]["rms"], "{:.4f}"),
                 _f(e[k].get("orientation_deg", {}).get("mean"), "{:.4f}")]
                for label, k in (("classic (nominal kinematics, best placements)", "before"),
                                 (start_label(report), "rough"),
                                 ("calibrated", "after"))]
        parts += [f"<h2>Error of the measured {html.escape(report['observations'])}</h2>",
                  _table(["model", "mean [mm]", "rms [mm]", "orientation mean [deg]"], rows)]
    per_session = session_rows(report)
    if per_session:
        headers, rows, fmt = per_session
        parts += [f"<h2>Sessions ({len(rows)}: the kinematics shared, each with its own camera "
                  "and board placement)</h2>",
                  _table(headers, [[html.escape(str(v)) if not isinstance(v, float)
                                    else _f(v, fmt) for v in row] for row in rows])]
    alone = (f"; <a href='{figures['view3d'].name}'>open alone</a>" if "view3d" in figures
             else "")
    if view is not None:
        parts.append(f"<h3>3-D view (interactive: drag to turn, scroll to zoom{alone})</h3>"
                     "<div id='view3d' class='chart' style='height:620px'></div>")
        drawn["view3d"] = view
    elif "view3d" in figures:
        name = figures["view3d"].name
        parts.append(f"<h3>3-D view (interactive: drag to turn, scroll to zoom{alone})</h3>"
                     f"<iframe src='{name}' style='width:100%;height:620px;"
                     "border:1px solid #bbb'></iframe>")
    for key, title in FIGURES:
        png = (f" (<a href='{figures[key].name}'>PNG</a>)" if key in figures else "")
        if key in charts:
            parts.append(f"<h3>{title}{png}</h3><div id='chart-{key}' class='chart'></div>")
            drawn[f"chart-{key}"] = charts[key]
        elif key in figures:
            parts.append(f"<h3>{title}</h3><img src='{figures[key].name}' alt='{key}'>")
    dh = report["dh"]
    rows = []
    for n, c, d in zip(dh["nominal"], dh["calibrated"], dh["delta"], strict=True):
        rows.append([n["row"], _f(np.degrees(n["theta"])), _f(n["d"] * 1e3), _f(n["a"] * 1e3),
                     _f(np.degrees(n["alpha"])), _f(np.degrees(c["theta"]), "{:.4f}"),
                     _f(c["d"] * 1e3, "{:.4f}"), _f(c["a"] * 1e3, "{:.4f}"),
                     _f(np.degrees(c["alpha"]), "{:.4f}"),
                     _f(None if d["beta"] is None else np.degrees(d["beta"]), "{:.4f}")])
    parts += ["<h2>D-H tables (classic; theta, alpha, beta [deg], d, a [mm])</h2>",
              _table(["row", "theta", "d", "a", "alpha", "theta cal", "d cal", "a cal",
                      "alpha cal", "beta (Hayati)"], rows)]
    ident = report["identifiability"]
    parts.append(f"<h2>Identifiability</h2><p>{ident['n_identifiable']} of "
                 f"{ident['n_parameters']} parameters identifiable; condition number "
                 f"{ident['condition_number']:.3g}</p>")
    told = ident.get("cannot_tell") or []
    if told:
        parts.append("<p>What the data cannot tell:</p><ul>"
                     + "".join(f"<li>{html.escape(e['text'])}</li>" for e in told) + "</ul>")
    parts.append(_table(["fixed parameter", "why"], list(ident["fixed"].items())))
    prow = []
    for p in report["parameters"]:
        k, unit = _display_unit(p)
        prow.append([p["name"], "yes" if p["identifiable"] else "no",
                     _f(None if p["estimate"] is None else p["estimate"] * k, "{:.6g}"),
                     _f(None if p["std"] is None else p["std"] * k, "{:.3g}"), unit,
                     p.get("why_fixed") or ""])
    parts += ["<h2>Parameters</h2>",
              _table(["name", "identifiable", "estimate", "std", "unit", "why fixed"], prow)]
    if r is not None:
        irows = [[i["image"], "yes" if i["used"] else "no",
                  i["reason"] or ("the search missed the board; found where the first fit put "
                                  "it" if i.get("recovered") else ""),
                  _f(i["rms_px_before"]), _f(i["rms_px_after"])] for i in report["images"]]
        parts += ["<h2>Images</h2>", _table(["image", "used", "reason", "rms before [px]",
                                             "rms after [px]"], irows)]
    else:
        irows = [[i["image"], "yes" if i["used"] else "no", i["reason"],
                  _f(i["position_mm_before"], "{:.4f}"), _f(i["position_mm_after"], "{:.4f}")]
                 for i in report["images"]]
        parts += ["<h2>Rows</h2>", _table(["id", "used", "reason", "error before [mm]",
                                           "error after [mm]"], irows)]
    s = report["seconds"]
    again = f", recover {s['recover']:.2f} s" if "recover" in s else ""
    parts.append(f"<p>time: detect {s['detect']:.2f} s{again}, rough {s['rough']:.2f} s, fine "
                 f"{s['fine']:.2f} s, total {s['total']:.2f} s</p>")
    if drawn:
        parts.append(draw_calls(drawn))
    parts.append("</body></html>")
    write_page(path, parts)
    return path
