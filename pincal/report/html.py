"""One HTML page (report.html) gathering the figures and the tables of report.json."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np


def _table(headers, rows) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def write_html(report: dict, figures: dict, path: Path) -> Path:
    r = report["residuals_px"]
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>pincal report</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
        "padding:2px 6px;font-size:13px;text-align:right}img{max-width:100%}</style>",
        "</head><body>",
        f"<h1>pincal calibration of {html.escape(report['robot'])}</h1>",
        f"<p>captures: {html.escape(report['captures'])}; tool frame "
        f"<code>{html.escape(report['tool_frame'])}</code>; pincal "
        f"{html.escape(report['pincal_version'])}</p>",
    ]
    if r is not None:
        parts += ["<h2>Pixel error</h2>", _table(["model", "mean [px]", "rms [px]"], [
            ["classic (nominal kinematics, best camera and board)", _f(r["mean_before"]),
             _f(r["rms_before"])],
            ["rough (axis measurement)", _f(r["mean_rough"]), _f(r["rms_rough"])],
            ["calibrated", _f(r["mean_after"]), _f(r["rms_after"])]])]
    else:
        e = report["errors"]
        rows = [[label, _f(e[k]["position_mm"]["mean"], "{:.4f}"),
                 _f(e[k]["position_mm"]["rms"], "{:.4f}"),
                 _f(e[k].get("orientation_deg", {}).get("mean"), "{:.4f}")]
                for label, k in (("classic (nominal kinematics, best placements)", "before"),
                                 ("start (rough or initial guess)", "rough"),
                                 ("calibrated", "after"))]
        parts += [f"<h2>Error of the measured {html.escape(report['observations'])}</h2>",
                  _table(["model", "mean [mm]", "rms [mm]", "orientation mean [deg]"], rows)]
    for key, title in (("pixel_error", "Per image (Fig. 9)"),
                       ("position_error", "Per measured row"),
                       ("board_positions", "Board positions (Fig. 10)"),
                       ("convergence", "Convergence (Fig. 6)"),
                       ("axes", "Rough identification (Fig. 3)"),
                       ("corrections", "Parameter corrections")):
        if key in figures:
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
    parts.append(_table(["fixed parameter", "why"], list(ident["fixed"].items())))
    prow = [[p["name"], "yes" if p["identifiable"] else "no", _f(p["estimate"], "{:.6g}"),
             _f(p["std"], "{:.3g}")] for p in report["parameters"]]
    parts += ["<h2>Parameters (m, rad)</h2>", _table(["name", "identifiable", "estimate", "std"],
                                                       prow)]
    if r is not None:
        irows = [[i["image"], "yes" if i["used"] else "no", i["reason"],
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
    parts.append(f"<p>time: detect {s['detect']:.2f} s, rough {s['rough']:.2f} s, fine "
                 f"{s['fine']:.2f} s, total {s['total']:.2f} s</p></body></html>")
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
