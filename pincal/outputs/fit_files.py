"""The files of a fit in OUT/: calibrated.urdf (suspect.urdf when a quality gate fails),
report.json, observations.json, the exports a driver reads, compensation.yaml, the figures and
report.html (:func:`write_outputs`).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..options import FitOptions
from .compensation import write_compensation
from .exports import handeye as write_handeye
from .exports import write_exports
from .folder import OWN_FILES
from .report.build import build_report, write_json
from .urdf import write_corrected_urdf


def write_outputs(fo, opts: FitOptions, urdf: Path, out: Path,
                  figures: bool = True, report: dict | None = None, painter=None,
                  png: bool = False) -> dict:
    """The model (calibrated.urdf, or suspect.urdf when a quality gate failed),
    observations.json, report.json and (``figures``) view3d.html and report.html (and with
    ``png`` the figures as PNG files, drawn in ``painter``'s processes if given) under ``out``;
    returns the report.

    Everything is written into a temporary folder inside ``out`` first and moved into place
    when complete (the model last), so an interrupted fit never leaves a half-written file;
    pincal's own files of an earlier fit are removed, so a stale calibrated.urdf never stays
    beside a suspect one."""
    out.mkdir(parents=True, exist_ok=True)
    report = report or build_report(fo, opts, urdf)
    model_file = "calibrated.urdf" if report["verdict"]["ok"] else "suspect.urdf"
    report["model_file"] = model_file
    fm = fo.model.full_parameters
    with tempfile.TemporaryDirectory(dir=out, prefix=".pincal-") as tmp:
        stage = Path(tmp)
        corrections = fm.joint_corrections_by_name(fo.model.full_vector(fo.fine.x))
        if fo.geometric is not None:  # the URDF holds the best geometry without the terms
            g_model, g_fine = fo.geometric
            corrections = g_model.full_parameters.joint_corrections_by_name(
                g_model.full_vector(g_fine.x))
        write_corrected_urdf(urdf, stage / model_file, corrections,
                             note=provenance(fo.observations.source))
        if report["verdict"]["ok"]:  # a suspect model leaves nothing a driver would read
            written = write_exports(urdf, corrections, fo.kin.joint_names, report, stage)
            if opts.params == "placements":
                written["handeye"] = write_handeye(report, fo.kin.root_frame, stage /
                                                   "handeye.yaml")
            if report["model"]["terms"]:
                written["compensation"] = write_compensation(report, stage /
                                                             "compensation.yaml")
            report["exports"] = sorted(p.name for p in written.values())
        else:
            report["exports"] = []
            if opts.params == "placements":  # the result, named as suspect
                report["exports"] = [write_handeye(report, fo.kin.root_frame, stage /
                                                   "suspect.handeye.yaml").name]
        fo.observations.write(stage / "observations.json")
        write_json(report, stage / "report.json")
        if figures:  # matplotlib is imported only when PNG figures are drawn
            from .report.painter import write_figures

            write_figures(fo, report, stage, painter, png=png)
        for name in OWN_FILES:
            (out / name).unlink(missing_ok=True)
        for p in sorted(stage.iterdir(), key=lambda p: p.name == model_file):
            os.replace(p, out / p.name)
    return report


def provenance(source: str) -> str:
    """The comment calibrated.urdf carries: pincal, its version, the capture and the date of
    the fit (UTC; SOURCE_DATE_EPOCH, the reproducible-builds variable, fixes it)."""
    import datetime

    from ..version import __version__

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc) if epoch
            else datetime.datetime.now(datetime.timezone.utc))
    return (f"calibrated by pincal {__version__} from {source} on {when:%Y-%m-%d} (UTC): the "
            "chain joints' <origin> corrected, everything else as in the input")
