"""``fit``: a calibration from capture folders (or an observations.json) to OUT/, the held-out
images scored with it (``--validate``) and every output written.

The stages themselves are :mod:`pincal.pipeline`'s (:func:`pincal.pipeline.fit_outcome`), the
report and the files the outputs' (:func:`pincal.outputs.fit_files.write_outputs`);
``--validate`` is :mod:`pincal.commands.evaluate` of the calibration just made. This module is
the command's order of work: the inputs checked before anything runs, then fit, validation and
writing.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..inputs.captures import Capture, read_capture
from ..model.calibration import Calibration
from ..model.chain import KinematicModel
from ..observe.record import Observations
from ..options import FitOptions
from ..outputs.fit_files import write_outputs
from ..outputs.folder import check_out_folder
from ..outputs.report.build import build_report
from ..pipeline import fit_outcome
from .evaluate import evaluate, validation_entry


def fit(urdf: str | Path, captures: str | Path | None, out: str | Path,
        opts: FitOptions | None = None, progress_factory=None,
        observations: str | Path | None = None, validate: str | Path | None = None,
        overwrite: bool = False, painter=None, png: bool = False, search=None,
        task: str | Path | None = None, point: str | None = None) -> dict:
    """Calibrate: write OUT/calibrated.urdf (OUT/suspect.urdf when a quality gate fails),
    OUT/report.json, OUT/observations.json, figures and report.html; returns the report.

    ``observations``: an observations.json of an earlier fit; the capture folder (images or
    CSVs) is then not read. ``validate``: a capture folder of other poses, evaluated with the
    calibration (report.json ``accuracy.validation``). ``overwrite``: an OUT that holds files
    is accepted, and pincal's own files there replaced. ``png``: the figures as PNG files too
    (matplotlib), drawn by ``painter``, a :class:`pincal.outputs.report.painter.Painter` already
    started (the command line starts one before the solver's libraries load), or by one
    started here. ``search``: the capture's corner search, already started (the command line
    starts it as soon as capture.yaml is read). ``task``: a task.csv whose poses' predicted
    accuracy goes into report.json ``accuracy.task``; ``point``: ``--point`` (the tool point of
    the accuracy figures: 'target' or 'x,y,z' [m] in the tool frame)."""
    from ..identify.accuracy import PointSpec
    from ..inputs.task import read_task

    opts = opts or FitOptions()
    urdf, out = Path(urdf), Path(out)
    spec = PointSpec.parse(point)
    folders = list(captures) if isinstance(captures, list | tuple) else [captures]
    roots = [c.root if isinstance(c, Capture) else c for c in folders]
    inputs = [urdf] + [Path(p) for p in (*roots, observations, validate, task)
                       if p is not None]
    check_out_folder(out, inputs, overwrite)
    if validate is not None:
        read_capture(validate)  # bad input named before the fit runs
    task_rows = None
    if task is not None:  # read before the fit: bad input named at once
        first = folders[0]
        tool = (Observations.read(observations).tool_frame if first is None
                else first.tool_frame if isinstance(first, Capture)
                else read_capture(first).tool_frame)
        task_rows = read_task(task, KinematicModel.from_urdf(urdf, tool))
    from ..outputs.report.painter import Painter

    # the drawing processes (PNG figures only) start now: their matplotlib import runs beside
    # the fit
    with Painter(processes=0 if painter or not png else min(2, os.cpu_count() or 1)) as own:
        painter = painter or own
        fo = fit_outcome(urdf, captures, opts, progress_factory, observations, search)
        report = build_report(fo, opts, urdf, task_rows, spec)
        if validate is not None:
            ev = evaluate(urdf, validate, Calibration(report, "the calibration"),
                          progress_factory)
            report["accuracy"]["validation"] = validation_entry(ev)
        return write_outputs(fo, opts, urdf, out, report=report, painter=painter, png=png)
