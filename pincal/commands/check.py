"""``check``: does a calibration still hold on a few new images (or rows)?

The kinematics and intrinsics held (the intrinsics re-estimated when NEW/ has intrinsics/
images of its own), the placements re-fitted (:mod:`pincal.identify.reregister`); with r_cal
the calibration's own RMS residual (:meth:`pincal.model.calibration.Calibration.residual`)
and the limit :data:`pincal.model.calibration.CHECK_RATIO` x r_cal, the verdict is

* ``valid``: with the calibration's placements as they were (those of the session NEW/ is
  labelled as, else the last session's), the new rows' RMS residual is within the limit;
* ``moved``: it is not, but re-registered it is: the camera or the board moved, the kinematics
  hold (the re-registered placements are written);
* ``changed``: even re-registered it is above the limit: the robot changed; recalibrate.
  check.json ``changed`` then names the parameters that moved (a fit of the new rows with the
  calibration's posterior as prior: ``fit --prior``) and ``update`` the command that updates
  the calibration.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..identify.reregister import reregister as reregister_placements
from ..model.calibration import CHECK_RATIO, Calibration
from ..model.ranges import captured_range, outside, row_joints
from ..options import FitOptions
from ..outputs.exports import camera_info as write_camera_info
from ..outputs.folder import check_out_folder
from ..outputs.report.build import errors_by_row, write_json
from .evaluate import held_accuracy, judged_against, observed


def with_placements(rep: dict, placement, sensor, target) -> dict:
    """report.json with these placements (a tree's targets keep their boards and figures)."""
    new = placement.to_report(sensor, target)
    if "targets" in new:
        by = {t["name"]: t["frame_T_board"] for t in new["targets"]}
        new["targets"] = [{**t, "frame_T_board": by[t["name"]]} for t in rep["targets"]]
    return {**rep, **new}


def what_changed(urdf, captures, calibration_path, opts: FitOptions) -> dict:
    """``changed``: which parameters moved, by a fit of the new rows with the calibration's
    posterior as prior (``fit --prior``, :func:`pincal.pipeline.release_moved`), and the command
    that updates the calibration; {} when the new rows cannot carry such a fit (too few of
    them: the message says so)."""
    import json
    from dataclasses import replace

    from ..errors import InputError
    from ..pipeline import fit_outcome

    earlier = json.loads(Path(calibration_path).read_text()).get("options") or {}
    params = earlier.get("params", "full")
    params = params if params in ("full", "offsets") else "full"
    update = (f"pincal fit {urdf} {captures} --prior {calibration_path}"
              + (f" --params {params}" if params != "full" else "") + " -o UPDATED/")
    try:
        fo = fit_outcome(urdf, captures, replace(opts, prior=str(calibration_path),
                                                 params=params))
    except InputError as exc:
        return {"changed": [], "changed_note": f"no update fit: {exc}", "update": update}
    return {"changed": (fo.earlier or {}).get("released", []), "update": update}


def check(urdf: str | Path, captures: str | Path, calibration,
          out: str | Path | None = None, progress_factory=None,
          opts: FitOptions | None = None) -> dict:
    """The verdict of the module docstring on the capture folder ``captures`` for a calibration
    (report.json's path, its dict or a :class:`Calibration`). Writes OUT/check.json (and for
    ``moved`` OUT/report.json: the calibration with the re-registered placements) when ``out``
    is given; returns check.json's content."""
    opts = opts or FitOptions()
    cal = Calibration.of(calibration)
    chain, obs, data, capture = observed(cal, urdf, captures, progress_factory,
                                         reestimate=True)
    session = cal.session(capture.label, capture.root)
    if session is not None:  # the folder is one of the calibration's sessions: its placements
        cal = cal.at_session(session)
        chain = cal.chain(chain.kin)  # its kinematics too (--per-session)
    new_camera = obs.kind == "images" and obs.camera.source != "given"
    _, model, x, free = cal.models(chain, obs.markers,
                                   obs.camera.intrinsics if new_camera else None)[0]
    with threadpool_limits(limits=1, user_api="blas"):
        rr = reregister_placements(model, x, data.observations, free, opts,
                                   lambda m, z: errors_by_row(m, z, data))
    images = obs.kind == "images"
    metric = "px" if images else "position_mm"
    expected, source = judged_against(cal, held_accuracy(cal, chain, data, obs))
    limit = CHECK_RATIO * expected
    held, now = rr.held[metric]["rms"], rr.now[metric]["rms"]
    verdict = "valid" if held <= limit else "moved" if now <= limit else "changed"
    placement = cal.placement
    k_of = {int(i): k for k, i in enumerate(data.rows)}
    per = "rms_px" if images else "position_mm"
    rows = [{"image": name, "found": i in k_of, "reason": obs.reasons[i],
             f"{per}_held": float(rr.held_rows[per][k_of[i]]) if i in k_of else None,
             f"{per}_now": float(rr.now_rows[per][k_of[i]]) if i in k_of else None}
            for i, name in enumerate(obs.names)]
    if obs.tree is not None:  # a row per image and target
        for i, row in enumerate(rows):
            row["target"] = obs.tree.targets[int(obs.row_target[i])].name
    result = {
        "verdict": verdict, "calibration": cal.where, "captures": str(capture.root),
        "placement": "held" if session is None else f"session {session['label']}",
        "observations": obs.kind, "mount": obs.mount, "rows": int(len(data.rows)),
        ("residual_px" if images else "residual_mm"): {
            "calibration": expected, "calibration_source": source, "limit": limit,
            "now": held, "reregistered": now},
        "moved": rr.moved, "moved_std": rr.moved_std, "held_unseen": rr.held_unseen,
        "placements": placement.to_report(rr.sensor, rr.target),
        "images": rows}
    span = captured_range(cal.report, chain.kin.n)
    if span is not None:  # a verdict at poses the calibration never saw is an extrapolation's
        result["outside_captured"] = outside(
            chain.kin, data.observations.joint_values, *span,
            moves=row_joints(chain.kin, cal.tree, data.observations.target)).summary()
    if verdict == "changed" and Path(str(cal.where)).is_file():
        result.update(what_changed(urdf, captures, cal.where, opts))
    rep = cal.report
    if images:
        c = obs.camera
        result["intrinsics"] = {
            "re_estimated": bool(new_camera),
            "source": "the calibration's" if not new_camera else c.source,
            "K": c.K.tolist(), "dist": c.dist.tolist(), "image_size": list(c.image_size),
            "rms_px": c.rms_px}
        if new_camera:
            old_k = np.array(rep["intrinsics"]["K"], float)
            result["intrinsics"]["change_px"] = {
                name: float(c.K[i, j] - old_k[i, j])
                for name, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)),
                                     ("cy", (1, 2)))}
    if out is not None:
        out = Path(out)
        inputs = [Path(urdf), Path(captures)] + ([Path(cal.where)] if Path(cal.where).exists()
                                                 else [])
        check_out_folder(out, inputs, overwrite=True)
        out.mkdir(parents=True, exist_ok=True)
        write_json(result, out / "check.json")
        if new_camera and verdict != "changed":
            write_camera_info(result["intrinsics"], out / "camera_info.yaml")
        if verdict == "moved":
            moved_rep = {**with_placements(rep, placement, rr.sensor, rr.target),
                         "reregistered": {"from": cal.where,
                                          "captures": str(capture.root), "moved": rr.moved}}
            if new_camera:
                moved_rep["intrinsics"] = {**rep["intrinsics"], **{
                    k: result["intrinsics"][k] for k in ("K", "dist", "image_size", "rms_px")},
                    "source": f"re-estimated by check from {capture.root}"}
            write_json(moved_rep, out / "report.json")
    return result
