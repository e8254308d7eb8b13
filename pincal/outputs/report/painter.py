"""The report's figures: drawn by the browser in report.html (:mod:`.charts`), and as PNG files
on request (``fit --png``) in processes that import matplotlib while the fit runs (the import
alone took 0.6 s, each figure 0.15-0.35 s: the bulk of a fit from observations.json).

:func:`figure_jobs` turns a fit into plain data per figure (numbers, lists, the report), so a
process forked before the fit can draw them; :class:`Painter` holds those processes (where the
platform forks; elsewhere the figures are drawn in this process, the same files), and
:func:`write_figures` draws every figure, view3d.html and report.html.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .charts import charts
from .html import write_html
from .plotly_page import figure_script
from .view3d import view3d_figure, write_view3d


def figure_jobs(fo, report: dict) -> list:
    """[(figure name, arguments, keyword arguments)] of every 2-D figure of a fit
    (:class:`pincal.pipeline.FitOutcome`), costliest first: what both the page's charts
    (:mod:`.charts`) and the PNGs (:mod:`.figures`) draw."""
    obs, data = fo.observations, fo.data
    jobs = []
    if obs.kind != "points":
        centre = obs.board.centre() if obs.kind == "images" else np.zeros(3)
        Q = data.observations.joint_values
        measured = obs.measured_sensor_T_target()
        M = np.array([measured[i] for i in data.rows])
        ses, tgt = data.observations.session, data.observations.target
        Tc = fo.classic_model.sensor_T_target(fo.classic.x, Q, ses, tgt)
        Ta = fo.model.sensor_T_target(fo.fine.x, Q, ses, tgt)
        jobs.append(("board_positions",
                     tuple(T[:, :3, :3] @ centre + T[:, :3, 3] for T in (M, Tc, Ta)), {}))
    if fo.rough is not None:
        jobs.append(("axes", (_plain_axes(fo.rough.axes), fo.rough_tracks), {}))
    if data.observations.in_pixels:
        jobs.append(("pixel_error", (report,), {}))
        unit = "RMS corner distance [px]\n(robust solves: Huber-weighted)"
    else:
        jobs.append(("position_error", (report,), {}))
        unit = "RMS residual [stated noise]\n(robust solves: Huber-weighted)"
    jobs.append(("corrections", (report,), {}))
    jobs.append(("convergence", (fo.fine.history,), {"unit": unit, "solves": fo.fine.solves}))
    return jobs


def _plain_axes(axes) -> list:
    """The rough stage's axes as what the axes figure reads of them, in standard-library
    objects: unpickling the stage's own classes would load the solver's libraries (SciPy,
    Pinocchio) into a drawing process."""
    return [None if a is None else SimpleNamespace(
        joint=a.joint, point=np.asarray(a.point), direction=np.asarray(a.direction),
        circles=[SimpleNamespace(center=np.asarray(c.center), normal=np.asarray(c.normal),
                                 radius=float(c.radius)) for c in a.circles])
        for a in axes]


def _serve(conn) -> None:
    """A drawing process: import matplotlib now and draw a throw-away figure (fonts, the log
    axis' text and the PNG writer load on the first one, 0.2 s), then draw what arrives until
    None."""
    from . import figures

    figures.warm_up()

    while True:
        msg = conn.recv()
        if msg is None:
            return
        jobs, out = msg
        try:
            conn.send(("ok", {k: str(v) for k, v in figures.draw(jobs, Path(out)).items()}))
        except Exception as exc:  # handed back and raised in the fit's process
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class Painter:
    """``processes`` drawing processes, started now (before the fit, so their matplotlib
    import runs beside it); use as a context manager. With none (``processes`` 0, or no fork:
    Windows, macOS' default) the figures are drawn in the calling process."""

    def __init__(self, processes: int = 2):
        self._workers: list = []
        self._pending: list = []
        if processes < 1 or "fork" not in mp.get_all_start_methods():
            return
        ctx = mp.get_context("fork")
        for _ in range(processes):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(theirs,), daemon=True)
            proc.start()
            theirs.close()
            self._workers.append((proc, mine))

    def submit(self, jobs: list, out: Path) -> None:
        """Hand the jobs out (dealt in turn, costliest first); :meth:`wait` collects them."""
        if not self._workers:
            from . import figures

            self._pending = [figures.draw(jobs, out)]
            return
        k = len(self._workers)
        self._pending = []
        for w, (_, conn) in enumerate(self._workers):
            share = jobs[w::k]
            if share:
                conn.send((share, str(out)))
                self._pending.append(conn)

    def wait(self) -> dict:
        """{figure name: path} of the submitted jobs, once all are drawn."""
        out: dict = {}
        for item in self._pending:
            if isinstance(item, dict):
                out.update(item)
                continue
            status, value = item.recv()
            if status != "ok":
                raise RuntimeError(f"drawing the figures failed: {value}")
            out.update({k: Path(v) for k, v in value.items()})
        self._pending = []
        return out

    def close(self) -> None:
        """Stop the processes at once: whatever they drew was collected by :meth:`wait`, and a
        fit that ends early (bad input) must not wait for their matplotlib import."""
        for proc, conn in self._workers:
            proc.terminate()
            conn.close()
        for proc, _ in self._workers:
            proc.join()
        self._workers = []

    def __enter__(self) -> Painter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_figures(fo, report: dict, out: Path, painter: Painter | None = None,
                  png: bool = False) -> dict:
    """view3d.html and report.html (its figures drawn in the browser: :mod:`.charts`) under
    ``out``, and with ``png`` every figure as a PNG file too (matplotlib: in the
    ``painter``'s processes while this one writes the pages, or here); returns
    {name: path}."""
    jobs = figure_jobs(fo, report)
    figs: dict = {}
    if png and painter is None:
        from . import figures

        figs.update(figures.draw(jobs, out))
    elif png:
        painter.submit(jobs, out)
    view = figure_script(view3d_figure(fo, report))  # serialized once for both pages
    figs["view3d"] = write_view3d(fo, report, out / "view3d.html", figure=view)
    drawn = charts(jobs)
    if png and painter is not None:
        figs.update(painter.wait())
    figs["html"] = write_html(report, figs, out / "report.html", charts=drawn, view=view)
    return figs
