"""fit() and evaluate() for observations that are not images (SPEC section 1b).

poses.csv (a pose sensor, or boards detected by another tool) and points.csv (a laser tracker or
motion capture following markers on the tool) go through the same stages as images:

* rough identification: each single-joint sweep's circles (of the corners of a 0.1 m cube fixed
  to the measured target frame, or of each tracked marker) give the joint axes, and the axes the
  rough model (:mod:`pincal.rough`); without sweeps, capture.yaml's ``initial_guess`` is used;
* the classic model: nominal kinematics, best sensor and target placement (and marker table);
* fine identification: the same identifiability analysis, Huber IRLS, rejection of bad rows and
  final Levenberg-Marquardt (:mod:`pincal.fine`) on residuals in units of the stated noise:
  position / ``position_std`` and rotation vector / ``orientation_std``;
* the corrected URDF and a report whose errors are in mm and degrees.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .captures import Capture
from .errors import InputError
from .fine import FineResult, FitOptions, fine_fit
from .model import KinematicModel, invert, log3s
from .observation import PointModel, PointObservations, PoseModel, PoseObservations
from .parameters import ParameterMap
from .rough import (
    CUBE,
    PoseRecord,
    RoughModel,
    find_sweeps,
    frame_references,
    loop_records,
    measure_axes,
    rough_model,
    tool_points_from,
)
from .urdf import write_corrected_urdf

MIN_POSES = 6
"""Fewest robot poses a fit accepts."""


@dataclass
class MeasuredOutcome:
    capture: Capture
    kin: KinematicModel
    obs: object
    rough: RoughModel | None
    classic_model: object
    classic: FineResult
    model: object
    fine: FineResult
    x_rough: np.ndarray
    seconds: dict
    start: str
    """'rough' (axes measured) or 'initial_guess'."""


def observations(capture: Capture, kin: KinematicModel):
    """PoseObservations or PointObservations of a capture, joints in chain order."""
    Q = capture.joint_values(kin)
    t = capture.measured
    if capture.observations == "poses":
        return PoseObservations(Q, t.poses, capture.position_std, capture.orientation_std)
    return PointObservations(Q, t.pose_index, t.marker_index, t.points, capture.position_std)


def _rough_records(capture: Capture, obs) -> tuple[list, object]:
    if capture.observations == "poses":
        return loop_records(list(obs.poses), capture.mount), CUBE
    recs = []
    for i in range(obs.n_images):
        sel = obs.image_index == i
        recs.append(PoseRecord(obs.marker[sel], points=obs.points[sel]) if sel.any() else None)
    return recs, None


def _guess(capture: Capture, key: str):
    g = capture.initial_guess or {}
    return g.get(key)


def run_measured_fit(urdf: Path, capture: Capture, opts: FitOptions) -> MeasuredOutcome:
    """All stages for poses.csv or points.csv; nothing is written."""
    t0 = time.perf_counter()
    kin = KinematicModel.from_urdf(urdf, capture.tool_frame)
    obs = observations(capture, kin)
    mount, points = capture.mount, capture.observations == "points"
    if obs.n_images < MIN_POSES:
        raise InputError(f"{capture.csv_path}: {obs.n_images} robot poses; at least {MIN_POSES} "
                         "are needed", culprit=str(capture.csv_path))
    if opts.params != "full" or opts.refine_intrinsics:
        raise InputError(f"{capture.yaml_path}: --params paper and --refine-intrinsics are for "
                         "images", culprit="--params" if opts.params != "full"
                         else "--refine-intrinsics")
    Q = obs.joint_values
    sweeps = find_sweeps(Q)
    records, moving = _rough_records(capture, obs)
    axes, problems = measure_axes(kin, sweeps, Q, records, moving)
    markers = capture.measured.markers if points else ()
    pm = ParameterMap(kin.joint_names, mount=mount, tool_points=markers)
    rough = None
    if sum(a is not None for a in axes) >= 2:
        rough = rough_model(kin, sweeps, axes, Q, records, problems=tuple(problems))
        corr, S_ref, G_ref = frame_references(rough, kin, mount)
        start = "rough"
    else:
        keys = ("tool_T_camera", "base_T_board") if mount == "eye-in-hand" else (
            "camera_T_base", "tool_T_board")
        need = (keys[0], "tool_points") if points else keys
        if any(_guess(capture, k) is None for k in need):
            raise InputError(
                f"{capture.csv_path}: rough identification needs single-joint sweeps (each "
                "joint alone through >= 3 values, the others at home) for at least two joints, "
                f"or capture.yaml's initial_guess with {' and '.join(need)}; found: "
                + ("; ".join(problems) or "none"), culprit=str(capture.csv_path))
        corr = np.zeros((kin.n, 6))
        first = _guess(capture, keys[0])
        S_ref = invert(first) if mount == "eye-in-hand" else first
        G_ref = np.eye(4) if points else _guess(capture, keys[1])
        start = "initial_guess"
    t_rough = time.perf_counter() - t0
    cal_start = kin.with_corrections(corr)
    if points:
        table0 = (np.array([_guess(capture, "tool_points")[m] for m in markers])
                  if rough is None else tool_points_from(
                      cal_start, S_ref, Q, obs.image_index, obs.marker, obs.points,
                      len(markers)))
        G_ref = np.eye(4)
        model = PointModel(kin, pm, S_ref, G_ref, table0)
        tb = pm.block(pm.target)
        cand = np.setdiff1d(np.arange(pm.size), np.arange(tb.start, tb.start + 6))
    else:
        model = PoseModel(kin, pm, S_ref, G_ref)
        cand = None
    x_rough = pm.with_joint_corrections(pm.zeros(), corr)
    t1 = time.perf_counter()
    fine = fine_fit(model, obs, x_rough, opts, candidates=cand, min_images=MIN_POSES)
    t_fine = time.perf_counter() - t1
    # the classic model: nominal kinematics, best placements (and marker table)
    cm_pm = ParameterMap(kin.joint_names, mount=mount, tool_points=markers)
    if points:
        classic_model = PointModel(kin, cm_pm, S_ref, G_ref, tool_points_from(
            kin, S_ref, Q, obs.image_index, obs.marker, obs.points, len(markers)))
        cc = np.r_[np.arange(cm_pm.block(cm_pm.sensor).start,
                             cm_pm.block(cm_pm.sensor).start + 6),
                   np.arange(cm_pm.block("tool_points").start, cm_pm.size)]
    else:
        classic_model = PoseModel(kin, cm_pm, S_ref, G_ref)
        cc = cm_pm.frame_indices()
    classic = fine_fit(classic_model, obs, cm_pm.zeros(), opts, candidates=cc,
                       exclude_images=list(fine.rejected_images), reject=False)
    secs = {"detect": 0.0, "rough": t_rough, "fine": t_fine,
            "total": time.perf_counter() - t0}
    return MeasuredOutcome(capture, kin, obs, rough, classic_model, classic, model, fine,
                           x_rough, secs, start)


# ------------------------------------------------------------------------------ errors
def pose_errors(model, x, obs: PoseObservations) -> tuple[np.ndarray, np.ndarray]:
    """Per row: position error [m] and orientation error [rad] of the predicted target pose."""
    T = model.camera_T_board(x, obs.joint_values)
    pos = np.linalg.norm(T[:, :3, 3] - obs.poses[:, :3, 3], axis=1)
    E = T[:, :3, :3] @ np.transpose(obs.poses[:, :3, :3], (0, 2, 1))
    return pos, np.linalg.norm(log3s(E), axis=1)


def point_errors(model, x, obs: PointObservations) -> np.ndarray:
    """Per measured point: distance [m] of the predicted marker from the measured one."""
    return np.linalg.norm(model.residuals(x, obs).reshape(-1, 3), axis=1) * obs.position_std


def _stats(v: np.ndarray, scale: float) -> dict:
    v = np.asarray(v, float) * scale
    return {"mean": float(v.mean()), "rms": float(np.sqrt((v ** 2).mean())),
            "max": float(v.max())} if v.size else {"mean": None, "rms": None, "max": None}


def errors_entry(model, x, obs, keep_rows: np.ndarray | None = None) -> dict:
    """{'position_mm': stats, 'orientation_deg': stats (poses)} over rows (points) kept."""
    if isinstance(obs, PoseObservations):
        p, o = pose_errors(model, x, obs)
        k = np.ones(len(p), bool) if keep_rows is None else keep_rows
        return {"position_mm": _stats(p[k], 1e3), "orientation_deg": _stats(o[k], 180 / np.pi),
                "per_row_position_m": p.tolist(), "per_row_orientation_rad": o.tolist()}
    d = point_errors(model, x, obs)
    k = np.ones(len(d), bool) if keep_rows is None else keep_rows
    return {"position_mm": _stats(d[k], 1e3), "per_point_m": d.tolist()}


# ------------------------------------------------------------------------------ report
def build_measured_report(mo: MeasuredOutcome, opts: FitOptions, urdf: Path) -> dict:
    from .pipeline import dh_entry, frames_entry, parameter_entries, predicted_accuracy

    x = mo.fine.x
    _, S, G, extra = mo.model.state(x)
    _, Sc, Gc, extra_c = mo.classic_model.state(mo.classic.x)
    obs = mo.obs
    inl = mo.fine.inliers
    before = errors_entry(mo.classic_model, mo.classic.x, obs)
    rough = errors_entry(mo.model, mo.x_rough, obs)
    after = errors_entry(mo.model, x, obs, keep_rows=inl)
    kept_pose = np.zeros(obs.n_images, bool)
    kept_pose[np.asarray(obs.image_index)[inl]] = True
    rows = []
    per_b = np.array(before.get("per_row_position_m") or before.get("per_point_m"))
    per_a = np.array(after.get("per_row_position_m") or after.get("per_point_m"))
    idx = np.asarray(obs.image_index)
    for i, rid in enumerate(mo.capture.images):
        sel = idx == i
        entry = {"image": rid, "used": bool(kept_pose[i]), "reason": "",
                 "rms_px_before": None, "rms_px_after": None,
                 "position_mm_before": float(np.mean(per_b[sel]) * 1e3),
                 "position_mm_after": float(np.mean(per_a[sel]) * 1e3)}
        if i in mo.fine.rejected_images:
            entry["reason"] = ("rejected: error far above the other rows (a wrong joint "
                               "reading or measurement)")
        rows.append(entry)
    for e in (before, rough, after):
        for k in ("per_row_position_m", "per_row_orientation_rad", "per_point_m"):
            e.pop(k, None)
    pm = mo.model.parameters
    cov = mo.fine.covariance
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    rep = {
        "pincal_version": __version__,
        "robot": str(urdf), "captures": str(mo.capture.root),
        "observations": mo.capture.observations,
        "tool_frame": mo.kin.tool_frame, "mount": mo.capture.mount,
        **frames_entry(mo.capture.mount, S, G),
        "classic": frames_entry(mo.capture.mount, Sc, Gc),
        "intrinsics": None,
        "noise": {"position_std_m": mo.capture.position_std,
                  "orientation_std_rad": mo.capture.orientation_std},
        "parameters": parameter_entries(mo.model, mo.fine, mo.x_rough),
        "parameter_correlations": {"names": [pm.names[i] for i in mo.fine.free],
                                   "matrix": np.round(cov / np.outer(sd, sd), 6).tolist()},
        "identifiability": {"n_parameters": pm.size, "n_identifiable": int(len(mo.fine.free)),
                            "fixed": mo.fine.identifiability.explanations,
                            "condition_number": mo.fine.identifiability.condition_free},
        "residuals_px": None,
        "errors": {"before": before, "rough": rough, "after": after,
                   "sigma_normalised": mo.fine.sigma_px,
                   "note": "before: nominal model with its best placements; after: the "
                           "calibration, on the rows kept; sigma_normalised: residual std in "
                           "units of the stated noise (about 1 when the noise is stated "
                           "right)"},
        "images": rows,
        "rejected_corners": [],
        "seconds": mo.seconds,
        "start": mo.start,
        "dh": dh_entry(mo.kin, mo.model, x, mo.x_rough),
        "rough": None if mo.rough is None else {"axes": [None if a is None else {
            "joint": a.joint, "point": a.point.tolist(), "direction": a.direction.tolist(),
            "point_std_m": a.point_std, "direction_std_rad": a.direction_std,
            "images": len(a.images), "m_p_m": a.m_p, "m_c_m": a.m_c}
            for a in mo.rough.axes], "problems": list(mo.rough.problems)},
        "convergence": {"history": mo.fine.history, "solves": mo.fine.solves},
        "predicted_accuracy": predicted_accuracy(mo),
        "options": asdict(opts),
    }
    if mo.capture.observations == "points":
        rep["tool_points"] = {m: p.tolist() for m, p in
                              zip(mo.capture.measured.markers, extra, strict=True)}
        rep["classic"]["tool_points"] = {m: p.tolist() for m, p in
                                         zip(mo.capture.measured.markers, extra_c, strict=True)}
    return rep


def write_measured_outputs(mo: MeasuredOutcome, opts: FitOptions, urdf: Path, out: Path,
                           figures: bool = True) -> dict:
    from .pipeline import _json_default

    out.mkdir(parents=True, exist_ok=True)
    write_corrected_urdf(urdf, out / "calibrated.urdf",
                         mo.model.full_parameters.joint_corrections_by_name(mo.fine.x))
    rep = build_measured_report(mo, opts, urdf)
    (out / "report.json").write_text(json.dumps(rep, indent=1, default=_json_default))
    if figures:
        from .report import figures as F
        from .report.html import write_html

        figs = {"position_error": F.position_error(rep, out / "position_error.png"),
                "convergence": F.convergence(mo.fine.history, out / "convergence.png",
                                             "RMS residual [units of the stated noise]"),
                "corrections": F.corrections(rep, out / "corrections.png")}
        write_html(rep, figs, out / "report.html")
    return rep


# ------------------------------------------------------------------------------ evaluate
def evaluate_measured(urdf: Path, capture: Capture, rep: dict, report_path: Path) -> dict:
    """Errors of a calibration (and of its classic model) on another poses/points folder."""
    from .pipeline import report_frames, report_joint_corrections

    if rep.get("observations", "images") != capture.observations:
        raise InputError(f"{capture.yaml_path}: observations '{capture.observations}' differ "
                         f"from the calibration's '{rep.get('observations', 'images')}'",
                         culprit=str(capture.yaml_path))
    if rep.get("mount", "eye-to-hand") != capture.mount:
        raise InputError(f"{capture.yaml_path}: mount '{capture.mount}' differs from the "
                         f"calibration's '{rep.get('mount')}'", culprit=str(capture.yaml_path))
    kin = KinematicModel.from_urdf(urdf, rep["tool_frame"])
    corr = report_joint_corrections(rep, kin, report_path)
    obs = observations(capture, kin)
    out = {"captures": str(capture.root), "calibration": str(report_path),
           "observations": capture.observations, "n_rows": obs.n_images}
    pm = ParameterMap(kin.joint_names, mount=capture.mount)
    # a model's chain is the nominal one plus the vector's corrections (with_corrections
    # replaces, it does not compose): the calibration is the nominal URDF at x = corrections
    for label, entry, x in (("after", rep, pm.with_joint_corrections(pm.zeros(), corr)),
                            ("before", rep.get("classic"), pm.zeros())):
        if not entry:
            continue
        S, G = report_frames(entry, report_path)
        if capture.observations == "points":
            table = entry.get("tool_points") or {}
            missing = [m for m in capture.measured.markers if m not in table]
            if missing:
                raise InputError(f"{capture.csv_path}: marker '{missing[0]}' is not in the "
                                 f"calibration {report_path}", culprit=missing[0])
            model = PointModel(kin, pm, S, G, [table[m] for m in capture.measured.markers])
        else:
            model = PoseModel(kin, pm, S, G)
        e = errors_entry(model, x, obs)
        e.pop("per_row_orientation_rad", None)
        out[label] = e
    return out


def subset_capture(capture: Capture, rows) -> Capture:
    """The capture with only the robot poses ``rows`` (indices), for cross-validation."""
    from dataclasses import replace

    from .measurements import PointTable, PoseTable

    rows = np.asarray(rows, dtype=int)
    t = capture.measured
    ids = tuple(capture.images[i] for i in rows)
    if isinstance(t, PoseTable):
        table = PoseTable(ids, t.poses[rows], t.joint_header, t.joint_table[rows])
    else:
        new = {int(r): k for k, r in enumerate(rows)}
        sel = np.isin(t.pose_index, rows)
        pi = np.array([new[int(i)] for i in t.pose_index[sel]])
        order = np.argsort(pi, kind="stable")
        table = PointTable(ids, t.joint_header, t.joint_table[rows], t.markers, pi[order],
                           t.marker_index[sel][order], t.points[sel][order])
    return replace(capture, images=ids, joint_table=t.joint_table[rows], measured=table)
