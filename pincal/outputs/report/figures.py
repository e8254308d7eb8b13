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
from matplotlib.ticker import NullLocator

from .charts import circle_lines

DPI = 100
SIZE = (10, 5)  # inches: 1000 x 500 px


MARGINS = {"left": 0.08, "right": 0.98, "bottom": 0.2, "top": 0.9, "wspace": 0.3}
"""Fixed subplot margins (fractions of the figure): a layout search (tight_layout) drew every
figure twice and took half of the figures' time."""


def _figure(ncols: int = 1, **margins) -> tuple:
    fig = Figure(figsize=SIZE)
    fig.subplots_adjust(**{**MARGINS, **margins})
    return fig, [fig.add_subplot(1, ncols, k + 1) for k in range(ncols)]


def _log(ax) -> None:
    """A log y axis with its decades only (minor ticks made up half of a figure's time)."""
    ax.set_yscale("log")
    ax.yaxis.set_minor_locator(NullLocator())


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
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
        _log(ax)
    ax.set_ylabel(ylabel)
    step = max(1, len(imgs) // 20)
    ax.set_xticks(x[::step], [i["image"] for i in imgs][::step], rotation=60, fontsize=7)
    ax.set_title(title, y=1.0)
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
    """Board centres (N, 3) [m] in the camera frame: seen from above (x against the depth z),
    and each prediction's distance from the measured centre (the 3-D view is view3d.html)."""
    fig, (ax, ax2) = _figure(2, bottom=0.12, top=0.86)
    for P, style, lab in ((measured, "ko", "measured (solvePnP)"),
                          (classic, "b^", "classic model"),
                          (calibrated, "r+", "calibrated model")):
        ax.plot(P[:, 0] * 1e3, P[:, 2] * 1e3, style, ms=3, label=lab)
    ax.set_xlabel("x [mm] (camera frame)")
    ax.set_ylabel("z: depth [mm]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title("Board centres in the camera frame, from above", fontsize=10, y=1.0)
    fig.suptitle("Measured against predicted board positions (paper Fig. 10)")
    ax2.set_title("Distance of each prediction from the measured centre", fontsize=10, y=1.0)
    ax2.plot(np.linalg.norm(classic - measured, axis=1) * 1e3, "b^-", ms=3, label="classic")
    ax2.plot(np.linalg.norm(calibrated - measured, axis=1) * 1e3, "r+-", ms=4,
             label="calibrated")
    _log(ax2)
    ax2.set_xlabel("image")
    ax2.set_ylabel("distance to measured [mm]")
    ax2.legend()
    ax2.grid(alpha=0.3)
    return _save(fig, path)


def convergence(history: list, path: Path, unit: str = "RMS pixel residual [px]",
                solves: list = ()) -> Path:
    """RMS residual at every evaluation, each solve of the fine stage marked (robust ones over
    Huber-weighted residuals, the final one plain, over the rows kept)."""
    fig, (ax,) = _figure(bottom=0.12, top=0.88)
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
    _log(ax)
    ax.set_xlabel("residual evaluation")
    ax.set_ylabel(unit)
    ax.set_title("Fine identification convergence (paper Fig. 6)", pad=14, y=1.0)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def axes_figure(axes, tracks: list, path: Path) -> Path:
    """axes: AxisEstimate or None per joint; tracks: per joint {corner: (N, 3)} or None. Two
    views of the camera frame (x-y as the camera sees it, x-z from above); the 3-D view is
    view3d.html."""
    fig, views = _figure(2, bottom=0.12, top=0.88)
    colors = colormaps["tab10"](np.arange(10))
    for ax, (i, k), (xl, yl) in zip(views, ((0, 1), (0, 2)),
                                   (("x [mm]", "y [mm]"), ("x [mm]", "z: depth [mm]")),
                                   strict=True):
        for j, (a, tr) in enumerate(zip(axes, tracks, strict=True)):
            if a is None or tr is None:
                continue
            c = colors[j % 10]
            pts = np.vstack(list(tr.values()))
            ax.plot(pts[:, i] * 1e3, pts[:, k] * 1e3, ".", ms=1, color=c)
            C = circle_lines(a.circles, 100)  # a few circles, as one line broken by NaNs
            if C is not None:
                ax.plot(C[:, i] * 1e3, C[:, k] * 1e3, "-", lw=0.5, color=c)
            L = a.point + np.outer([-0.3, 0.3], a.direction)
            ax.plot(L[:, i] * 1e3, L[:, k] * 1e3, "-", lw=2, color=c, label=a.joint)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    if views[0].get_legend_handles_labels()[0]:
        views[0].legend(fontsize=7)
    fig.suptitle("Rough identification: corner circles and joint axes, camera frame "
                 "(paper Fig. 3)")
    return _save(fig, path)


def corrections(report: dict, path: Path) -> Path:
    ps = [p for p in report["parameters"] if p["kind"] == "joint" and p["identifiable"]]
    fig, (ax1, ax2) = _figure(2, left=0.2, bottom=0.1, wspace=0.6)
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
    ax1.set_title("Joint placement corrections (identified), 1 sigma", y=1.0)
    return _save(fig, path)


def warm_up() -> None:
    """Draw and encode one small figure into memory: what the first figure of a process pays
    for (fonts, the text of a log axis, the PNG writer) is paid here."""
    import io

    fig, (ax,) = _figure()
    ax.plot([1, 2, 3], [1, 10, 100], "o-", label="x")
    _log(ax)
    ax.set_title("warm-up", y=1.0)
    ax.legend()
    _save(fig, io.BytesIO())


DRAWN = {"pixel_error": pixel_error, "position_error": position_error,
         "convergence": convergence, "corrections": corrections,
         "board_positions": board_positions, "axes": axes_figure}
"""The figures by name (each drawn into NAME.png)."""


def draw(jobs: list, out: Path) -> dict:
    """Draw the jobs [(name, arguments, keyword arguments)] of
    :func:`pincal.outputs.report.painter.figure_jobs` into ``out``/NAME.png; returns
    {name: path}."""
    return {name: DRAWN[name](*args, path=Path(out) / f"{name}.png", **kwargs)
            for name, args, kwargs in jobs}
