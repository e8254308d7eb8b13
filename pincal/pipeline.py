"""fit(): the stages in order, data handed forward only.

captures -> detection (corners, intrinsics, board poses) -> rough identification (axes) ->
classic model (nominal kinematics, best camera_T_base and tool_T_board) -> fine identification
-> calibrated.urdf and report.json.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .camera import Intrinsics
from .captures import Capture, read_capture
from .detection import Detections, detect_capture
from .dh import dh_offsets, dh_table
from .errors import InputError
from .fine import FineResult, FitOptions, fine_fit, per_image_rms
from .model import KinematicModel, invert, log6, mean_transform
from .observation import CornerModel, CornerObservations
from .paper_params import PaperParameterMap
from .parameters import ParameterMap
from .rough import (
    CUBE,
    RoughModel,
    find_sweeps,
    frame_references,
    loop_records,
    measure_axes,
    rough_model,
)
from .urdf import write_corrected_urdf

MIN_IMAGES = 6
"""Fewest robot images with a board that a fit accepts (the kinematics need many more: the
paper's protocol takes 10 per joint)."""


@dataclass
class Stage:
    """Timing of the stages [s]."""

    detect: float = 0.0
    rough: float = 0.0
    fine: float = 0.0
    total: float = 0.0


def observations(det: Detections, joint_values: np.ndarray, use: np.ndarray):
    """CornerObservations of the robot images marked in ``use``, with each corner's id and the
    observation's image index -> capture image index map."""
    idx, pts, px, ids = [], [], [], []
    images = np.flatnonzero(use)
    for k, i in enumerate(images):
        r = det.images[i]
        idx.append(np.full(len(r.ids), k))
        pts.append(det.board.object_points(r.ids))
        px.append(r.pixels)
        ids.append(r.ids)
    obs = CornerObservations(joint_values[images], np.concatenate(idx), np.vstack(pts),
                             np.vstack(px))
    return obs, np.concatenate(ids), images


def out_folder_check(out: Path, inputs: list[Path]) -> None:
    """OUT must not be, or lie inside, an input folder, nor be or overwrite an input file."""
    o = out.resolve()
    written = {o / n for n in ("calibrated.urdf", "report.json", "detections.json",
                               "report.html")}
    for p in inputs:
        pr = p.resolve()
        if p.is_dir() and (o == pr or pr in o.parents):
            raise InputError(f"output folder {out} is inside the input folder {p}: nothing "
                             "under the captures is ever written; choose another -o",
                             culprit=str(out))
        if not p.is_dir() and (o == pr or pr in written):
            raise InputError(f"output folder {out} would overwrite the input {p}; choose "
                             "another -o", culprit=str(out))


def nominal_references(kin: KinematicModel, fixed_T_root, sensor_T_target, mount: str):
    """Sensor and target block references for the nominal kinematics: the fixed side from the
    rough model (camera_T_base, or target_T_base eye-in-hand), the moving side as the mean over
    the observations of what the nominal chain leaves. ``sensor_T_target``: (joint values,
    measured sensor_T_target) pairs."""
    F = kin.forward(np.array([q for q, _ in sensor_T_target]))
    if mount == "eye-in-hand":
        B = invert(fixed_T_root)  # base_T_board
        S = mean_transform([T @ invert(B) @ Fi for Fi, (_, T) in zip(F, sensor_T_target,
                                                                    strict=True)])
        return S, B
    moving = mean_transform([invert(fixed_T_root @ Fi) @ T
                             for Fi, (_, T) in zip(F, sensor_T_target, strict=True)])
    return fixed_T_root, moving


def classic_fit(model, obs, opts: FitOptions, exclude_images=()):
    """The paper's "classic D-H" model: nominal kinematics (``model``'s, without corrections),
    best sensor and target placements (camera_T_base and tool_T_board eye-to-hand)."""
    pm = model.parameters
    res = fine_fit(model, obs, pm.zeros(), opts, candidates=pm.frame_indices(),
                   exclude_images=exclude_images, reject=False)
    return model, res


@dataclass
class FitOutcome:
    capture: Capture
    kin: KinematicModel
    det: Detections
    obs: CornerObservations
    corner_ids: np.ndarray
    used_images: np.ndarray
    rough: RoughModel
    classic_model: CornerModel
    classic: FineResult
    model: CornerModel
    fine: FineResult
    seconds: Stage
    x_rough: np.ndarray
    rough_records: list | None = None
    """What the rough stage measured the axes from (poses of the moving points)."""
    rough_points: object = None
    """The moving points (the board, or a rough.VirtualTarget)."""


def run_fit(urdf: str | Path, captures: str | Path, opts: FitOptions, progress_factory=None,
            detections: Detections | None = None) -> FitOutcome:
    """All stages; nothing is written."""
    t0 = time.perf_counter()
    secs = Stage()
    stages = progress_factory(4, "fitting") if progress_factory else None

    def done_stage():
        if stages:
            stages.update()

    capture = read_capture(captures, require_images=detections is None)
    kin = KinematicModel.from_urdf(urdf, capture.tool_frame)
    if detections is not None:
        names = [r.image for r in detections.images]
        if names != list(capture.images):
            raise InputError(f"{capture.csv_path}: its images are not those of the detections "
                             "file (same rows, same order)", culprit=str(capture.csv_path))
    mount = capture.mount
    Q = capture.joint_values(kin)
    det = detections or detect_capture(capture, progress_factory=progress_factory,
                                       robot_images_join=opts.intrinsics_robot_images)
    secs.detect = time.perf_counter() - t0
    done_stage()
    found = np.array([r.found for r in det.images])
    n_found = int(found.sum())
    if n_found == 0:
        raise InputError(f"{capture.root}: the board was found in none of the "
                         f"{len(det.images)} robot images; check the board description in "
                         f"{capture.yaml_path} against the printed board",
                         culprit=str(capture.root))
    if n_found < MIN_IMAGES:
        raise InputError(f"{capture.root}: the board was found in {n_found} robot images; at "
                         f"least {MIN_IMAGES} are needed (the paper's protocol takes 10 per "
                         "joint)", culprit=str(capture.root))
    intr = Intrinsics(det.K, det.dist, det.image_size)
    # rough identification
    t1 = time.perf_counter()
    sweeps = find_sweeps(Q)
    if mount == "eye-in-hand":  # the camera's points seen from the fixed board
        records = loop_records([r.camera_T_board if r.found else None for r in det.images],
                               mount)
        moving_points = CUBE
    else:
        records = [r if r.found else None for r in det.images]
        moving_points = det.board
    axes, problems = measure_axes(kin, sweeps, Q, records, moving_points)
    if sum(a is not None for a in axes) < 2:
        raise InputError(f"{capture.csv_path}: rough identification needs single-joint sweeps "
                         f"(each joint alone through >= 3 angles, the others at home) for at "
                         f"least two joints; found: " + ("; ".join(problems) or "none"),
                         culprit=str(capture.csv_path))
    rough = rough_model(kin, sweeps, axes, Q, records, problems=tuple(problems))
    secs.rough = time.perf_counter() - t1
    done_stage()
    # observations of every image with a board
    obs, ids, used = observations(det, Q, found)
    # fine stage from the rough model, joint 1's placement moved into the fixed frame
    # (rough.frame_references); the other parameters the images cannot identify keep their
    # rough values (a local dependency such as those of parallel axes is not a global one, so
    # zeroing them could leave the fit far from home).
    t2 = time.perf_counter()
    pm = ParameterMap(kin.joint_names, intrinsics=opts.refine_intrinsics, mount=mount)
    corr, camera_ref, board_ref = frame_references(rough, kin, mount)
    if opts.params == "paper" and mount != "eye-to-hand":
        raise InputError("--params paper is the paper's eye-to-hand parameter set; use --params "
                         "full for an eye-in-hand rig", culprit="--params")
    if opts.params == "paper":
        if opts.refine_intrinsics:
            raise InputError("--params paper keeps the camera's intrinsics fixed, as the paper "
                             "does; drop --refine-intrinsics", culprit="--refine-intrinsics")
        pm = PaperParameterMap(kin, rough.tool_T_board)
        model = CornerModel(kin, pm, camera_ref, rough.tool_T_board, intr)
        x_rough = pm.from_full_start(kin, corr)
    elif opts.params == "full":
        model = CornerModel(kin, pm, camera_ref, board_ref, intr)
        x_rough = pm.with_joint_corrections(pm.zeros(), corr)
    else:
        raise InputError(f"--params must be 'full' or 'paper', not '{opts.params}'",
                         culprit="--params")
    weights = None
    if opts.detection_weights:
        rms = np.array([det.images[i].rms_px for i in used])
        s0 = float(np.median(rms))
        weights = ((s0 / np.maximum(rms, s0)) ** 2)[obs.image_index]
    fine = fine_fit(model, obs, x_rough, opts, corner_ids=ids, weights=weights)
    secs.fine = time.perf_counter() - t2
    done_stage()
    # classic model (the "before"): nominal kinematics, best camera and board placement, on the
    # same images (those with a wrong joint reading left out)
    S0, B0 = nominal_references(kin, rough.camera_T_base,
                                [(Q[i], det.images[i].camera_T_board) for i in used], mount)
    classic_model, classic = classic_fit(
        CornerModel(kin, ParameterMap(kin.joint_names, mount=mount), S0, B0, intr), obs, opts,
        exclude_images=list(fine.rejected_images))
    done_stage()
    if stages:
        stages.close()
    secs.total = time.perf_counter() - t0
    return FitOutcome(capture, kin, det, obs, ids, used, rough, classic_model, classic, model,
                      fine, secs, x_rough, records, moving_points)


# ------------------------------------------------------------------------------ outputs
def _pose_components(T: np.ndarray) -> np.ndarray:
    """(x, y, z [m], rotation vector [rad]) of a transform."""
    return np.concatenate([T[:3, 3], log6(T)[3:]])


def parameter_entries(model, fine: FineResult, x_rough: np.ndarray) -> list:
    """The report's ``parameters`` list."""
    pm = model.parameters
    x = fine.x
    std = np.full(pm.size, np.nan)
    std[fine.free] = np.sqrt(np.maximum(np.diag(fine.covariance), 0.0))
    free_set = set(fine.free.tolist())
    params = []
    for i, name in enumerate(pm.names):
        block, label = pm.describe(i)
        rough_v = float(x_rough[i])
        est = float(x[i])
        if block.kind == "dh":  # the paper's D-H rows: values, not offsets
            k = pm.joint_names.index(block.name)
            nom = float(getattr(pm.table, label)[k])
            nominal, delta, rough_v, est = nom, est, nom + rough_v, nom + est
        elif block.kind == "joint":
            nominal, delta = 0.0, est
        else:
            nominal, delta = None, est - rough_v
        params.append({"name": name, "joint": block.name if block.kind == "joint" else None,
                       "kind": block.kind, "component": label, "nominal": nominal,
                       "rough": rough_v, "estimate": est, "delta": delta,
                       "std": None if not np.isfinite(std[i]) else float(std[i]),
                       "identifiable": i in free_set,
                       "why_fixed": fine.identifiability.explanations.get(name)})
    return params


def dh_entry(kin: KinematicModel, model, x: np.ndarray, x_rough: np.ndarray) -> dict:
    """The report's ``dh`` entry: nominal, rough and calibrated tables and the offsets."""
    fm = model.full_parameters
    nom_tab = dh_table(kin)
    view = dh_offsets(kin, kin.with_corrections(fm.joint_corrections(model.full_vector(x))))
    rough_view = dh_offsets(kin, kin.with_corrections(
        fm.joint_corrections(model.full_vector(x_rough))))
    return {"convention": "classic D-H (paper Eq. 1), Hayati's beta on rows whose nominal "
                          "axes are parallel; SI units",
            "nominal": nom_tab.rows(), "rough": rough_view["corrected"].rows(),
            "calibrated": view["corrected"].rows(),
            "delta": [{"row": lab, "theta": float(view["theta"][k]), "d": float(view["d"][k]),
                       "a": float(view["a"][k]), "alpha": float(view["alpha"][k]),
                       "beta": None if np.isnan(view["beta"][k]) else float(view["beta"][k])}
                      for k, lab in enumerate(nom_tab.labels)]}


def frames_entry(mount: str, sensor: np.ndarray, target: np.ndarray) -> dict:
    """The report's placements from the sensor and target blocks: camera_T_base and
    tool_T_board, or (eye-in-hand) tool_T_camera and base_T_board."""
    if mount == "eye-in-hand":
        return {"tool_T_camera": invert(sensor).tolist(), "base_T_board": target.tolist()}
    return {"camera_T_base": sensor.tolist(), "tool_T_board": target.tolist()}


def report_frames(rep: dict, where) -> tuple[np.ndarray, np.ndarray]:
    """(sensor block, target block) 4x4 of a report (or of its 'classic' entry)."""
    try:
        if "tool_T_camera" in rep:
            return invert(np.array(rep["tool_T_camera"], float)), np.array(rep["base_T_board"],
                                                                           float)
        return np.array(rep["camera_T_base"], float), np.array(rep["tool_T_board"], float)
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"{where}: not a pincal report.json ({exc})", culprit=str(where)) \
            from None


def build_report(fo: FitOutcome, opts: FitOptions, urdf: Path) -> dict:
    pm = fo.model.parameters
    kin = fo.kin
    x = fo.fine.x
    cal_kin, C, B, intr_vec = fo.model.state(x)
    _, Cc, Bc, _ = fo.classic_model.state(fo.classic.x)
    # residuals before (classic) / rough / after, on all images with a board
    r_before = fo.classic_model.residuals(fo.classic.x, fo.obs)
    r_rough = fo.model.residuals(fo.x_rough, fo.obs)
    r_after = fo.model.residuals(x, fo.obs)
    d_before = np.linalg.norm(r_before.reshape(-1, 2), axis=1)
    d_after = np.linalg.norm(r_after.reshape(-1, 2), axis=1)
    d_rough = np.linalg.norm(r_rough.reshape(-1, 2), axis=1)
    inl = fo.fine.inliers
    rms_b = per_image_rms(r_before, fo.obs)
    rms_a = per_image_rms(r_after, fo.obs)
    params = parameter_entries(fo.model, fo.fine, fo.x_rough)
    cov = fo.fine.covariance
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(sd, sd)
    images = []
    obs_of = {int(ci): k for k, ci in enumerate(fo.used_images)}
    for i, r in enumerate(fo.det.images):
        entry = {"image": r.image, "used": False, "reason": r.reason,
                 "rms_px_before": None, "rms_px_after": None}
        if i in obs_of:
            k = obs_of[i]
            entry.update(rms_px_before=float(rms_b[k]), rms_px_after=float(rms_a[k]),
                         used=k not in fo.fine.rejected_images, reason="")
            if k in fo.fine.rejected_images:
                entry["reason"] = (f"rejected: RMS {fo.fine.rejected_images[k]:.2f} px, far above "
                                   "the other images (a wrong joint reading or detection)")
        images.append(entry)
    rejected_corners = [{"image": fo.det.images[int(fo.used_images[k])].image, "corner": c,
                         "residual_px": d} for k, c, d in fo.fine.rejected_corners]
    acc = predicted_accuracy(fo)
    return {
        "pincal_version": __version__,
        "robot": str(urdf), "captures": str(fo.capture.root),
        "tool_frame": kin.tool_frame, "mount": fo.capture.mount,
        **frames_entry(fo.capture.mount, C, B),
        "classic": frames_entry(fo.capture.mount, Cc, Bc),
        "intrinsics": {"K": Intrinsics.from_vector(intr_vec, fo.det.image_size).K.tolist(),
                       "dist": intr_vec[4:9].tolist(), "image_size": list(fo.det.image_size),
                       "rms_px": None if not np.isfinite(fo.det.intrinsics_rms_px)
                       else fo.det.intrinsics_rms_px, "std": fo.det.intrinsics_std,
                       "source": fo.det.intrinsics_source + (" (refined in the fit)"
                                                             if opts.refine_intrinsics else "")},
        "parameters": params,
        "parameter_correlations": {"names": [pm.names[i] for i in fo.fine.free],
                                   "matrix": np.round(corr, 6).tolist()},
        "identifiability": {"n_parameters": pm.size, "n_identifiable": int(len(fo.fine.free)),
                            "fixed": fo.fine.identifiability.explanations,
                            "condition_number": fo.fine.identifiability.condition_free},
        "residuals_px": {"rms_before": float(np.sqrt(np.mean(d_before ** 2))),
                         "mean_before": float(d_before.mean()),
                         "rms_rough": float(np.sqrt(np.mean(d_rough ** 2))),
                         "mean_rough": float(d_rough.mean()),
                         "rms_after": float(np.sqrt(np.mean(d_after[inl] ** 2))),
                         "mean_after": float(d_after[inl].mean()),
                         "rms_after_all": float(np.sqrt(np.mean(d_after ** 2))),
                         "sigma_px": fo.fine.sigma_px},
        "images": images,
        "rejected_corners": rejected_corners,
        "seconds": asdict(fo.seconds),
        "dh": dh_entry(kin, fo.model, x, fo.x_rough),
        "rough": {"axes": [None if a is None else {
            "joint": a.joint, "point": a.point.tolist(), "direction": a.direction.tolist(),
            "point_std_m": a.point_std, "direction_std_rad": a.direction_std,
            "images": len(a.images), "m_p_m": a.m_p, "m_c_m": a.m_c,
            "radius_m": float(np.median([c.radius for c in a.circles]))}
            for a in fo.rough.axes], "problems": list(fo.rough.problems),
            "home": fo.rough.sweeps.home.tolist()},
        "convergence": {"history": fo.fine.history, "solves": fo.fine.solves},
        "predicted_accuracy": acc,
        "options": asdict(opts),
    }


def tool_position_std(T: np.ndarray, J_world: np.ndarray, cov_joints: np.ndarray) -> np.ndarray:
    """3D std [m] of the tool origin per configuration: sqrt(trace(Jp C Jp^T)) with C the
    covariance of the joint corrections and Jp = J_v - [p]x J_w the tool origin's velocity
    Jacobian (T (N, 4, 4) and J_world (N, 6, 6n) from forward_and_jacobian)."""
    sig = np.empty(len(T))
    for k in range(len(T)):
        p = T[k, :3, 3]
        Jp = J_world[k, :3] - np.cross(p, J_world[k, 3:].T).T
        sig[k] = np.sqrt(max(np.trace(Jp @ cov_joints @ Jp.T), 0.0))
    return sig


def predicted_accuracy(fo: FitOutcome, n: int = 200, seed: int = 0) -> dict:
    """Predicted std of the tool frame's position [m] over random configurations within the range
    of the captured joint values (the covariance of the identified joint parameters pushed through
    the tool's position Jacobian). Outside that range the data say nothing, and with parallel
    axes some combinations are weakly seen: the prediction there would be large and honest."""
    pm = fo.model.parameters
    kin, *_ = fo.model.state(fo.fine.x)
    rng = np.random.default_rng(seed)
    lo, hi = fo.obs.joint_values.min(axis=0), fo.obs.joint_values.max(axis=0)
    Q = rng.uniform(lo, hi, (n, kin.n))
    T, J = kin.forward_and_jacobian(Q)
    free = fo.fine.free
    fm = fo.model.full_parameters
    if pm is fm:
        G = np.eye(pm.size)[:, free]
    else:
        G = pm.full_jacobian(fo.fine.x)[:, free]
    cov = (G @ fo.fine.covariance @ G.T)[fm.joint_slice, fm.joint_slice]
    sig = tool_position_std(T, J, cov)
    return {"tool_position_std_m": {"mean": float(sig.mean()), "max": float(sig.max()),
                                    "median": float(np.median(sig))},
            "configurations": n, "seed": seed,
            "joint_range": {"lower": lo.tolist(), "upper": hi.tolist()},
            "note": "3D std of the tool frame origin in the root frame, from the covariance of "
                    "the identified joint parameters, over configurations within the range of "
                    "the captured joint values"}


def write_figures(fo: FitOutcome, report: dict, out: Path) -> dict:
    """The PNG figures and report.html; returns {name: path}."""
    from .report import figures as F
    from .report.html import write_html
    from .rough import corner_tracks

    figs = {"pixel_error": F.pixel_error(report, out / "pixel_error.png"),
            "convergence": F.convergence(fo.fine.history, out / "convergence.png"),
            "corrections": F.corrections(report, out / "corrections.png")}
    centre = fo.det.board.centre()
    Q = fo.obs.joint_values
    measured = np.array([fo.det.images[i].camera_T_board[:3, :3] @ centre
                         + fo.det.images[i].camera_T_board[:3, 3] for i in fo.used_images])
    Tc = fo.classic_model.camera_T_board(fo.classic.x, Q)
    Ta = fo.model.camera_T_board(fo.fine.x, Q)
    figs["board_positions"] = F.board_positions(
        measured, Tc[:, :3, :3] @ centre + Tc[:, :3, 3], Ta[:, :3, :3] @ centre + Ta[:, :3, 3],
        out / "board_positions.png")
    tracks = [None if a is None else corner_tracks(fo.rough_records, a.images, fo.rough_points)
              for a in fo.rough.axes]
    figs["axes"] = F.axes_figure(fo.rough.axes, tracks, out / "axes.png")
    figs["html"] = write_html(report, figs, out / "report.html")
    return figs


def write_outputs(fo: FitOutcome, opts: FitOptions, urdf: Path, out: Path,
                  figures: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    write_corrected_urdf(urdf, out / "calibrated.urdf",
                         fo.model.full_parameters.joint_corrections_by_name(
                             fo.model.full_vector(fo.fine.x)))
    fo.det.write(out / "detections.json")
    report = build_report(fo, opts, urdf)
    (out / "report.json").write_text(json.dumps(report, indent=1, default=_json_default))
    if figures:
        write_figures(fo, report, out)
    return report


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o))


def fit(urdf: str | Path, captures: str | Path, out: str | Path, opts: FitOptions | None = None,
        progress_factory=None, detections: str | Path | None = None) -> dict:
    """Calibrate: write OUT/calibrated.urdf, OUT/report.json, OUT/detections.json.

    ``detections``: a detections.json of an earlier fit of the same folder; detection is then
    skipped and the images are not needed."""
    opts = opts or FitOptions()
    urdf, captures, out = Path(urdf), Path(captures), Path(out)
    inputs = [captures, urdf] + ([Path(detections)] if detections else [])
    out_folder_check(out, inputs)
    capture = read_capture(captures, require_images=detections is None)
    if capture.observations != "images":
        from .measured import run_measured_fit, write_measured_outputs

        if detections:
            raise InputError(f"--detections is for images; {capture.yaml_path} says "
                             f"observations: {capture.observations}", culprit="--detections")
        return write_measured_outputs(run_measured_fit(urdf, capture, opts), opts, urdf, out)
    det = Detections.read(detections) if detections else None
    fo = run_fit(urdf, captures, opts, progress_factory, detections=det)
    return write_outputs(fo, opts, urdf, out)


# ------------------------------------------------------------------------------ evaluate
def report_joint_corrections(rep: dict, kin: KinematicModel, where) -> np.ndarray:
    """The calibrated joint corrections (n, 6) of a report, for the chain of ``kin``."""
    from .parameters import TWIST_LABELS

    corr = np.zeros((kin.n, 6))
    names = list(kin.joint_names)
    for p in rep["parameters"]:
        if p["kind"] == "joint":
            if p["joint"] not in names:
                raise InputError(f"{where}: joint '{p['joint']}' is not on the chain of "
                                 f"{kin.source}", culprit=p["joint"])
            corr[names.index(p["joint"]), TWIST_LABELS.index(p["component"])] = p["estimate"]
    return corr


def load_report(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration report", culprit=str(path))
    try:
        rep = json.loads(path.read_text())
        for key in ("intrinsics", "parameters", "tool_frame"):
            rep[key]
        if "camera_T_base" not in rep and "tool_T_camera" not in rep:
            raise KeyError("camera_T_base (or tool_T_camera)")
    except (ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a pincal report.json ({exc})", culprit=str(path)) from None
    return rep


def evaluate(urdf: str | Path, captures: str | Path, report_path: str | Path,
             progress_factory=None) -> dict:
    """Pixel error per image of a calibration (and of its classic model) on another capture."""
    rep = load_report(report_path)
    capture = read_capture(captures)
    kin = KinematicModel.from_urdf(urdf, rep["tool_frame"])
    if capture.tool_frame != rep["tool_frame"]:
        raise InputError(f"{capture.yaml_path}: tool_frame '{capture.tool_frame}' differs from "
                         f"the calibration's '{rep['tool_frame']}'", culprit=str(capture.yaml_path))
    if capture.observations != "images" or rep.get("observations", "images") != "images":
        from .measured import evaluate_measured

        return evaluate_measured(Path(urdf), capture, rep, Path(report_path))
    cal = kin.with_corrections(report_joint_corrections(rep, kin, report_path))
    ir = rep["intrinsics"]
    intr = Intrinsics(np.array(ir["K"]), np.array(ir["dist"]), tuple(ir["image_size"]))
    det = detect_capture(capture, progress_factory=progress_factory,
                         intrinsics=(intr.K, intr.dist))
    Q = capture.joint_values(kin)
    from .evaluation import pixel_errors

    recs = list(det.images)
    mount = rep.get("mount", "eye-to-hand")
    if capture.mount != mount:
        raise InputError(f"{capture.yaml_path}: mount '{capture.mount}' differs from the "
                         f"calibration's '{mount}'", culprit=str(capture.yaml_path))
    S, G = report_frames(rep, report_path)
    after = pixel_errors(cal, S, G, intr, Q, recs, det.board, mount)
    classic = rep.get("classic")
    if classic:
        Sc, Gc = report_frames(classic, report_path)
        before = pixel_errors(kin, Sc, Gc, intr, Q, recs, det.board, mount)
    else:
        before = [None] * len(recs)
    images = []
    for r, b, a in zip(recs, before, after, strict=True):
        images.append({"image": r.image, "found": r.found, "reason": r.reason,
                       "mean_px_before": None if b is None else float(b.mean()),
                       "mean_px_after": None if a is None else float(a.mean())})
    allb = np.concatenate([b for b in before if b is not None]) if classic else np.array([])
    alla = np.concatenate([a for a in after if a is not None]) if any(
        a is not None for a in after) else np.array([])
    if alla.size == 0:
        raise InputError(f"{capture.root}: the board was found in none of its images",
                         culprit=str(capture.root))
    return {"captures": str(capture.root), "calibration": str(report_path),
            "images": images, "n_images": len(recs), "n_found": int(sum(r.found for r in recs)),
            "mean_px_before": float(allb.mean()) if allb.size else None,
            "rms_px_before": float(np.sqrt((allb ** 2).mean())) if allb.size else None,
            "mean_px_after": float(alla.mean()), "rms_px_after": float(np.sqrt((alla ** 2).mean()))}
