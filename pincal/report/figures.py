"""Figures of a fit, as PNG files (matplotlib's Figure objects: no display, no pyplot state, so
the caller's backend, e.g. a notebook's, is left alone).

* ``pixel_error.png``: per-image mean pixel error, classic model and calibrated (paper Fig. 9);
* ``board_positions.png``: board centres in the camera frame, measured (solvePnP) against
  predicted by the classic and by the calibrated model (paper Fig. 10);
* ``convergence.png``: RMS pixel residual at every evaluation of the fine stage (paper Fig. 6);
* ``axes.png``: corner tracks, fitted circles and joint axes of the rough stage (paper Fig. 3);
* ``corrections.png``: identified parameter corrections with 1-sigma error bars;
* ``position_error.png`` (poses.csv, points.csv): per-row position error, classic and
  calibrated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from .html import write_html
from .view3d import write_view3d

DPI = 100
SIZE = (10, 5)  # inches: 1000 x 500 px


def _figure(ncols: int = 1) -> tuple:
    fig = Figure(figsize=SIZE)
    return fig, [fig.add_subplot(1, ncols, k + 1) for k in range(ncols)]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def _per_row(imgs: list, before: list, after: list, unit: str, fmt: str, ylabel: str,
             title: str, path: Path, log: bool, totals: tuple[float, float]) -> Path:
    """Classic and calibrated error per image or row, rejected ones marked; the legend gives
    the report's overall means (``totals``: over every corner or row, the calibrated one over
    those kept), the figures the tables show."""
    fig, (ax,) = _figure()
    x = np.arange(len(imgs))
    ax.plot(x, before, "o-", ms=3, label=f"classic (nominal): mean {totals[0]:{fmt}} {unit}")
    ax.plot(x, after, "o-", ms=3, label=f"calibrated: mean {totals[1]:{fmt}} {unit} "
            "(rows kept)")
    bad = [k for k, i in enumerate(imgs) if not i["used"]]
    if bad:
        ax.plot(x[bad], np.array(after)[bad], "rx", ms=8, label="rejected")
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    step = max(1, len(imgs) // 20)
    ax.set_xticks(x[::step], [i["image"] for i in imgs][::step], rotation=60, fontsize=7)
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def pixel_error(report: dict, path: Path) -> Path:
    imgs = [i for i in report["images"] if i["rms_px_before"] is not None]
    r = report["residuals_px"]
    return _per_row(imgs, [i["rms_px_before"] for i in imgs], [i["rms_px_after"] for i in imgs],
                    "px", ".3f", "RMS corner error per image [px]",
                    "Pixel error per image (paper Fig. 9)", path, log=True,
                    totals=(r["mean_before"], r["mean_after"]))


def position_error(report: dict, path: Path) -> Path:
    """Per measured row (poses.csv, points.csv): mean position error, classic and calibrated."""
    imgs = report["images"]
    e = report["errors"]
    return _per_row(imgs, [i["position_mm_before"] for i in imgs],
                    [i["position_mm_after"] for i in imgs], "mm", ".3f", "position error [mm]",
                    "Position error per measured row", path, log=False,
                    totals=(e["before"]["position_mm"]["mean"], e["after"]["position_mm"]["mean"]))


def board_positions(measured: np.ndarray, classic: np.ndarray, calibrated: np.ndarray,
                    path: Path) -> Path:
    """Board centres (N, 3) [m] in the camera frame."""
    fig = Figure(figsize=SIZE)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for P, style, lab in ((measured, "ko", "measured (solvePnP)"),
                          (classic, "b^", "classic model"),
                          (calibrated, "r+", "calibrated model")):
        ax.plot(P[:, 0] * 1e3, P[:, 1] * 1e3, P[:, 2] * 1e3, style, ms=3, label=lab)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(fontsize=7)
    ax.set_title("Board centres in the camera frame", fontsize=10)
    fig.suptitle("Measured against predicted board positions (paper Fig. 10)")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.set_title("Distance of each prediction from the measured centre", fontsize=10)
    ax2.plot(np.linalg.norm(classic - measured, axis=1) * 1e3, "b^-", ms=3, label="classic")
    ax2.plot(np.linalg.norm(calibrated - measured, axis=1) * 1e3, "r+-", ms=4,
             label="calibrated")
    ax2.set_yscale("log")
    ax2.set_xlabel("image")
    ax2.set_ylabel("distance to measured [mm]")
    ax2.legend()
    ax2.grid(alpha=0.3)
    return _save(fig, path)


def convergence(history: list, path: Path, unit: str = "RMS pixel residual [px]",
                solves: list = ()) -> Path:
    """RMS residual at every evaluation, each solve of the fine stage marked (robust ones over
    Huber-weighted residuals, the final one plain, over the rows kept)."""
    fig, (ax,) = _figure()
    h = np.array(history, float)
    ax.plot(h[:, 0], h[:, 1], "o-", ms=3)
    start = 0
    for k, (stage, nfev, _) in enumerate(solves):
        end = start + int(nfev)
        ax.axvline(end + 0.5, color="grey", lw=0.6, ls="--")
        ax.text((start + end) / 2 + 0.5, 1.0, f"{stage} {k + 1}" if stage == "robust" else stage,
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7)
        start = end
    ax.annotate(f"{h[-1, 1]:.3f}", (h[-1, 0], h[-1, 1]), textcoords="offset points",
                xytext=(-10, 8), fontsize=8)
    ax.set_yscale("log")
    ax.set_xlabel("residual evaluation")
    ax.set_ylabel(unit)
    ax.set_title("Fine identification convergence (paper Fig. 6)", pad=14)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def axes_figure(axes, tracks: list, path: Path) -> Path:
    """axes: AxisEstimate or None per joint; tracks: per joint {corner: (N, 3)} or None."""
    fig = Figure(figsize=SIZE)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    colors = colormaps["tab10"](np.arange(10))
    for j, (a, tr) in enumerate(zip(axes, tracks, strict=True)):
        if a is None or tr is None:
            continue
        c = colors[j % 10]
        pts = np.vstack(list(tr.values()))
        ax.plot(pts[:, 0] * 1e3, pts[:, 1] * 1e3, pts[:, 2] * 1e3, ".", ms=1, color=c)
        for circ in a.circles[:: max(1, len(a.circles) // 6)]:
            n = circ.normal
            e1 = np.cross(n, [1.0, 0, 0])
            if np.linalg.norm(e1) < 1e-6:
                e1 = np.cross(n, [0, 1.0, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            t = np.linspace(0, 2 * np.pi, 100)
            C = circ.center + circ.radius * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))
            ax.plot(C[:, 0] * 1e3, C[:, 1] * 1e3, C[:, 2] * 1e3, "-", lw=0.5, color=c)
        L = a.point + np.outer([-0.3, 0.3], a.direction)
        ax.plot(L[:, 0] * 1e3, L[:, 1] * 1e3, L[:, 2] * 1e3, "-", lw=2, color=c, label=a.joint)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(fontsize=7)
    ax.set_title("Rough identification: corner circles and joint axes (paper Fig. 3)")
    return _save(fig, path)


def corrections(report: dict, path: Path) -> Path:
    ps = [p for p in report["parameters"] if p["kind"] == "joint" and p["identifiable"]]
    fig, (ax1, ax2) = _figure(2)
    for ax, comps, unit, k in ((ax1, ("tx", "ty", "tz"), "mm", 1e3),
                               (ax2, ("rx", "ry", "rz"), "mrad", 1e3)):
        sel = [p for p in ps if p["component"] in comps]
        y = np.arange(len(sel))
        ax.errorbar([p["estimate"] * k for p in sel], y,
                    xerr=[(p["std"] or 0.0) * k for p in sel], fmt="o", ms=3, capsize=2)
        ax.set_yticks(y, [p["name"] for p in sel], fontsize=8 if len(sel) <= 30 else 6.5)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel(f"correction [{unit}]")
        ax.grid(alpha=0.3)
    ax1.set_title("Joint placement corrections (identified), 1 sigma")
    return _save(fig, path)


def write_figures(fo, report: dict, out: Path) -> dict:
    """Every figure of a fit (:class:`pincal.pipeline.FitOutcome`) and report.html under
    ``out``; returns {name: path}."""
    obs, data = fo.observations, fo.data
    figs = {}
    if data.observations.in_pixels:
        figs["pixel_error"] = pixel_error(report, out / "pixel_error.png")
        unit = "RMS corner distance [px]\n(robust solves: Huber-weighted)"
    else:
        figs["position_error"] = position_error(report, out / "position_error.png")
        unit = "RMS residual [stated noise]\n(robust solves: Huber-weighted)"
    figs["convergence"] = convergence(fo.fine.history, out / "convergence.png", unit,
                                      fo.fine.solves)
    figs["corrections"] = corrections(report, out / "corrections.png")
    measured = obs.measured_sensor_T_target()
    if obs.kind != "points":
        centre = obs.board.centre() if obs.kind == "images" else np.zeros(3)
        Q = data.observations.joint_values
        M = np.array([measured[i] for i in data.rows])
        Tc = fo.classic_model.sensor_T_target(fo.classic.x, Q)
        Ta = fo.model.sensor_T_target(fo.fine.x, Q)
        figs["board_positions"] = board_positions(
            *(T[:, :3, :3] @ centre + T[:, :3, 3] for T in (M, Tc, Ta)),
            out / "board_positions.png")
    if fo.rough is not None:
        figs["axes"] = axes_figure(fo.rough.axes, fo.rough_tracks, out / "axes.png")
    figs["view3d"] = write_view3d(fo, report, out / "view3d.html")
    figs["html"] = write_html(report, figs, out / "report.html")
    return figs
