"""report.json: built from a fit's outcome and written (docs/spec.md section 2).

One builder for every kind of observation and both mounts. The errors are given in the units a
person reads: pixels for corners (``residuals_px``), millimetres and degrees for measured poses
and points (``errors``); placements are 4x4 in metres under the mount's names
(:meth:`pincal.model.placement.Mount.to_report`). :func:`json_default` is the JSON encoder of every
file pincal writes. What the later commands read back is
:class:`pincal.model.calibration.Calibration`.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ...identify.fine import per_image_rms, unsettled
from ...identify.identifiability import correlations
from ...identify.selection import joint_offsets, offset_index
from ...model.camera import INTRINSIC_NAMES, Intrinsics
from ...model.chain import exp6
from ...model.dh import dh_offsets, nominal_dh_view
from ...model.parameters import TWIST_LABELS
from ...model.terms import LATERAL
from ...version import __version__
from .accuracy import accuracy_at, predicted_accuracy
from .covariance import at_calibration, held_intrinsics_entry
from .diagnosis import diagnose, disagreeing_sessions, repeated_poses
from .unseen import cannot_tell

ROW_METRICS = {"px": ("px", 1.0), "position_m": ("position_mm", 1e3),
               "orientation_rad": ("orientation_deg", 180.0 / np.pi)}
"""Per-unit error (SI) -> (the report's name, scale to its unit)."""


# ------------------------------------------------------------------------------ JSON
def json_default(o):
    """JSON encoder for numpy arrays and scalars (``json.dumps(..., default=json_default)``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def write_json(obj, path: Path) -> None:
    Path(path).write_text(json.dumps(obj, indent=1, default=json_default))


def chain_entry(kin, corrections: np.ndarray) -> list:
    """The report's ``chain``: per chain joint its nominal and calibrated placement (4x4 [m], in
    the parent joint's frame, fixed joints folded in), so that ``evaluate`` and ``plan`` can
    tell which of the two URDFs they are handed."""
    return [{"joint": name, "nominal": kin.nominal_placement(k).tolist(),
             "calibrated": (kin.nominal_placement(k) @ exp6(corrections[k])).tolist()}
            for k, name in enumerate(kin.joint_names)]



# ------------------------------------------------------------------------------ errors
def _stats(v: np.ndarray) -> dict:
    v = np.asarray(v, float)
    if not v.size:
        return {"mean": None, "rms": None, "max": None}
    return {"mean": float(v.mean()), "rms": float(np.sqrt((v ** 2).mean())),
            "max": float(v.max())}


def errors_by_row(model, x: np.ndarray, data, keep: np.ndarray | None = None):
    """(totals, per row) of a model's errors on a fit's rows
    (:class:`pincal.observe.record.ChainData`).

    totals: {metric: {mean, rms, max}} over the units kept (default all), metric 'px' for
    corners, 'position_mm' and 'orientation_deg' for poses, 'position_mm' for points. Per row
    (one value per used row): 'rms_px' and 'mean_px' for corners, the mean 'position_mm'
    (and 'orientation_deg') for poses and points."""
    obs = data.observations
    r = model.residuals(x, obs)
    units = obs.unit_errors(r)
    k = np.ones(obs.n_units, bool) if keep is None else np.asarray(keep, bool)
    totals = {ROW_METRICS[m][0]: _stats(v[k] * ROW_METRICS[m][1]) for m, v in units.items()}
    idx = np.asarray(obs.image_index)
    N = obs.n_images
    counts = np.bincount(idx, minlength=N)
    with np.errstate(invalid="ignore", divide="ignore"):
        if obs.in_pixels:
            d = units["px"]
            rows = {"rms_px": per_image_rms(r, obs),
                    "mean_px": np.bincount(idx, weights=d, minlength=N) / counts}
        else:
            rows = {ROW_METRICS[m][0]: np.bincount(idx, weights=v, minlength=N) / counts
                    * ROW_METRICS[m][1] for m, v in units.items()}
    return totals, rows


# ------------------------------------------------------------------------------ blocks
def parameter_entries(model, fine, x_rough: np.ndarray) -> list:
    """The report's ``parameters`` list."""
    pm = model.parameters
    x = fine.x
    std = np.full(pm.size, np.nan)
    std[fine.free] = np.sqrt(np.maximum(np.diag(fine.covariance), 0.0))
    free_set = set(np.asarray(fine.identifiability.free).tolist())
    share = np.full(pm.size, np.nan)
    share[fine.free] = fine.data_share()
    widths = fine.prior_widths
    params = []
    for i, name in enumerate(pm.names):
        block, label = pm.describe(i)
        rough_v = float(x_rough[i])
        est = float(x[i])
        if block.kind == "dh":  # the paper's D-H rows: values, not offsets
            k = pm.joint_names.index(block.name)
            nom = float(getattr(pm.table, label)[k])
            nominal, delta, rough_v, est = nom, est, nom + rough_v, nom + est
        elif block.kind in ("joint", "session_joint"):
            nominal, delta = 0.0, est
        else:
            nominal, delta = None, est - rough_v
        joint = (block.name if block.kind == "joint" else pm.session_joint_of(block.name)[0]
                 if block.kind == "session_joint" else None)
        params.append({"name": name, "joint": joint,
                       "kind": block.kind, "component": label, "nominal": nominal,
                       "rough": rough_v, "estimate": est, "delta": delta,
                       "std": None if not np.isfinite(std[i]) else float(std[i]),
                       "identifiable": i in free_set,
                       "prior_std": (None if widths is None or not np.isfinite(widths[i])
                                     else float(widths[i])),
                       "data_share": None if not np.isfinite(share[i]) else float(share[i]),
                       "why_fixed": fine.identifiability.explanations.get(name)})
    return params


BOUNDED_SHARE = 0.5
"""A parameter whose data give less than this share of its posterior precision is named as
bounded (mostly) by its tolerance."""


def bounded_entries(fo, fine) -> list:
    """report.json ``identifiability.bounded_by_tolerance``: the estimated parameters the data
    barely see (data share below :data:`BOUNDED_SHARE`), each with its prior and posterior std
    and how far it moves the tool frame's origin at the captured poses at that std [mm RMS]
    (after the root alignment), largest first."""
    if fine.prior_widths is None:
        return []
    from ...identify.accuracy import PointSpec, PoseFunctions, sensitivities

    share = fine.data_share()
    pick = [k for k in range(len(fine.free)) if share[k] < BOUNDED_SHARE]
    if not pick:
        return []
    pm = fo.model.parameters
    o = fo.data.observations
    step = max(1, len(o.joint_values) // 50)  # a spread of the captured poses is enough
    Q = np.asarray(o.joint_values, float)[::step]
    tgt = None if fo.observations.tree is None else np.asarray(o.target, int)[::step]
    fns = PoseFunctions(fo.model, Q, PointSpec("origin"), fo.observations.kind, None, tgt)
    try:
        _, Jp, _, _ = sensitivities(fns, fine.x, fine.free[pick])
    except Exception:  # noqa: BLE001 - a figure for the report, never a failed fit
        Jp = None
    std = np.sqrt(np.maximum(np.diag(fine.covariance), 0.0))
    out = []
    for j, k in enumerate(pick):
        i = int(fine.free[k])
        mm = (None if Jp is None else
              float(np.sqrt(np.mean(np.sum(Jp[:, :, j] ** 2, axis=1))) * std[k] * 1e3))
        out.append({"parameter": pm.names[i], "prior_std": float(fine.prior_widths[i]),
                    "std": float(std[k]), "data_share": float(share[k]),
                    "tool_mm": mm})
    out.sort(key=lambda e: -(e["tool_mm"] or 0.0))
    return out


def dh_entry(kin, model, x: np.ndarray, x_rough: np.ndarray) -> dict:
    """The report's ``dh`` entry: nominal, rough and calibrated tables and the offsets."""
    fm = model.full_parameters
    nv = nominal_dh_view(kin)
    nom_tab = nv["table"]
    view = dh_offsets(kin, kin.with_corrections(fm.joint_corrections(model.full_vector(x))),
                      nominal_view=nv)
    rough_view = dh_offsets(kin, kin.with_corrections(
        fm.joint_corrections(model.full_vector(x_rough))), nominal_view=nv)
    return {"convention": "classic D-H (paper Eq. 1), Hayati's beta on rows whose nominal "
                          "axes are parallel; SI units",
            "nominal": nom_tab.rows(), "rough": rough_view["corrected"].rows(),
            "calibrated": view["corrected"].rows(),
            "delta": [{"row": lab, "theta": float(view["theta"][k]), "d": float(view["d"][k]),
                       "a": float(view["a"][k]), "alpha": float(view["alpha"][k]),
                       "beta": None if np.isnan(view["beta"][k]) else float(view["beta"][k])}
                      for k, lab in enumerate(nom_tab.labels)]}


def _rough_entry(rough) -> dict | None:
    if rough is None:
        return None
    def axis(a):
        if a.kind == "prismatic":  # a direction of travel: no line, no circles
            return {"joint": a.joint, "kind": "prismatic", "direction": a.direction.tolist(),
                    "direction_std_rad": a.direction_std, "images": len(a.images),
                    "travel_m": a.angle_span}
        return {"joint": a.joint, "kind": "revolute", "point": a.point.tolist(),
                "direction": a.direction.tolist(), "point_std_m": a.point_std,
                "direction_std_rad": a.direction_std, "images": len(a.images), "m_p_m": a.m_p,
                "m_c_m": a.m_c, "radius_m": float(np.median([c.radius for c in a.circles]))}

    return {"axes": [None if a is None else axis(a) for a in rough.axes],
            "problems": list(rough.problems),
        "home": rough.sweeps.home.tolist()}


ROWS_POSES = 500
"""``accuracy.captured.rows`` is judged on at most this many of the captured poses, evenly
spread (every k-th): on 2,773 tracker poses all of them took 2.1 s of a 6.9 s fit."""


def rows_entry(fo, data, point) -> dict | None:
    """report.json ``accuracy.captured.rows`` (poses and points, when the report's point is
    not what the sensor measures): the error a new row will show at what the sensor measures
    (the markers' centroid, the target frame's origin) at the captured poses, {expected_rms_mm,
    expected_p95_mm, tool_rms_mm, point}, over at most :data:`ROWS_POSES` of them: what
    ``check`` and ``evaluate`` judge new rows by. The
    tool frame's origin may lie where no marker sees (a slide along the last axis, bounded only
    by its tolerance: 1.36 mm expected there against 0.17 mm at the markers, offset7 with four
    markers), and rows judged by it would pass whatever they showed."""
    from ...identify.accuracy import PointSpec

    if fo.observations.kind == "images" or (point is not None and point.kind == "target"):
        return None
    Q, tgt = data.observations.joint_values, data.observations.target
    step = -(-len(Q) // ROWS_POSES)  # a spread of the captured poses is enough for an RMS
    acc = accuracy_at(fo, Q[::step], PointSpec("target"),
                      None if tgt is None else np.asarray(tgt)[::step]).summary()
    if acc.get("expected_rms_mm") is None:
        return None
    return {"expected_rms_mm": acc["expected_rms_mm"], "expected_p95_mm": acc["expected_p95_mm"],
            "tool_rms_mm": acc["tool_rms_mm"], "point": acc["point"]}


def verdict(rep: dict, opts) -> dict:
    """{ok, reasons}: the quality gates (options ``max_rejected``, ``max_rms_px``,
    ``max_std_mm``: the data-identifiable model's std over the captured range, and the expected
    error at the captured poses, ``accuracy.captured.expected_rms_mm``) on a built report;
    every reason names the numbers. A fit whose kinematics
    are held (report.json ``hand_eye``) has the hand-eye judgement instead of ``max_rms_px``
    (:mod:`pincal.identify.handeye_check`): a residual the robot's own error or the lens leaves
    is reported, a result that is wrong fails."""
    reasons = []
    rows = rep["images"]
    seen = [r for r in rows if r["used"] or r["reason"].startswith("rejected")]
    rejected = [r for r in seen if r["reason"].startswith("rejected")]
    if seen and len(rejected) / len(seen) > opts.max_rejected:
        reasons.append(f"{len(rejected)} of {len(seen)} rows rejected as outliers "
                       f"({100 * len(rejected) / len(seen):.0f}%), more than --max-rejected "
                       f"{opts.max_rejected:g} ({100 * opts.max_rejected:.0f}%): check the "
                       "joint readings (units, order) and the detections")
    he = rep.get("hand_eye")
    if he is not None:  # the kinematics held: the residual the robot leaves is no fault
        reasons += he["reasons"]
    elif (rep["residuals_px"] is not None
          and rep["residuals_px"]["rms_after"] > opts.max_rms_px):
        reasons.append(f"final RMS residual {rep['residuals_px']['rms_after']:.3f} px, above "
                       f"--max-rms-px {opts.max_rms_px:g} px")
    std = rep["accuracy"]["predicted_tool_std_mm"]["max"]
    if not np.isfinite(std) or std > opts.max_std_mm:
        reasons.append(f"predicted tool position std up to {std:.3g} mm within the captured "
                       f"range, above --max-std-mm {opts.max_std_mm:g} mm: the data do not "
                       "pin the model down")
    expected = (rep["accuracy"].get("captured") or {}).get("expected_rms_mm")
    if he is None and expected is not None and (not np.isfinite(expected)
                                                or expected > opts.max_std_mm):
        # the error a pose will show: the model's (what the tolerances bound counted) and the
        # pose's own; a fit with its kinematics held has the hand-eye judgement instead
        reasons.append(f"at the captured poses the point's expected error is {expected:.3g} mm "
                       f"RMS (the model's error and each pose's own), above --max-std-mm "
                       f"{opts.max_std_mm:g} mm: the calibration will not hold the robot to "
                       "that; see report.json bounded_by_tolerance and noise.per_pose")
    return {"ok": not reasons, "reasons": reasons}


# ------------------------------------------------------------------------------ the report
def _intrinsics_std(fo) -> dict:
    """{fx .. k3: std} of the intrinsics used, refined in the fit: the fit's for the refined
    ones (its covariance, the prior included), calibrateCamera's for any held at its
    estimate (None if it gave none)."""
    pm, fine = fo.model.parameters, fo.fine
    sl = pm.slice("intrinsics")
    pos = {int(i): k for k, i in enumerate(fine.free)}
    held = fo.observations.camera.std or {}
    out = {}
    for j, name in enumerate(INTRINSIC_NAMES):
        k = pos.get(sl.start + j)
        out[name] = (float(np.sqrt(max(fine.covariance[k, k], 0.0))) if k is not None
                     else held.get(name))
    return out


def start_entry(fo, rough: dict) -> dict:
    """report.json's ``start``: which start the fine stage took (``used``: 'sweeps',
    'initial_guess' or 'hand_eye') and its residual over the fit's rows (``rms_px`` and
    ``mean_px`` for images, ``position_mm`` for poses and points); for a hand-eye start also
    the closed form chosen (``method``), every candidate's residual after its placements fit
    (``candidates``: [{method, rms, unit}], rms null where OpenCV gave nothing), and the rows
    the consensus left out of the start (``rows_left_out``: their names)."""
    out: dict = {"used": fo.start}
    if "px" in rough:
        out.update(rms_px=rough["px"]["rms"], mean_px=rough["px"]["mean"])
    else:
        out["position_mm"] = rough["position_mm"]
    he = fo.hand_eye
    if he is not None:
        rows = fo.data.rows
        out.update(method=he.method,
                   candidates=[{"method": m, "rms": r, "unit": he.unit}
                               for m, r in he.candidates],
                   rows_left_out=[fo.observations.names[int(rows[k])]
                                  for k in np.flatnonzero(~he.consensus)])
    return out


def session_totals(model, x: np.ndarray, data, keep: np.ndarray | None = None) -> list:
    """Per session: {metric: {mean, rms, max}} of a model's errors on its units (those kept:
    default all), as :func:`errors_by_row`'s totals."""
    obs = data.observations
    units = obs.unit_errors(model.residuals(x, obs))
    k = np.ones(obs.n_units, bool) if keep is None else np.asarray(keep, bool)
    ses = np.asarray(obs.session)[np.asarray(obs.image_index)]
    return [{ROW_METRICS[m][0]: _stats(v[k & (ses == s)] * ROW_METRICS[m][1])
             for m, v in units.items()} for s in range(int(ses.max()) + 1 if ses.size else 0)]


def _per_session(S: np.ndarray, G: np.ndarray, obs):
    """(S (K, 4, 4), G per session: (K, 4, 4), or a tree's (K, T, 4, 4)) from a model's
    placements (a tree's targets come session by session)."""
    if obs.tree is None:
        return S, G
    return S, np.asarray(G, float).reshape(len(S), len(obs.tree.targets), 4, 4)


def sessions_entry(fo, images: list) -> list:
    """report.json's ``sessions`` (several capture folders): per session its label, folder,
    images (row names), start, placements (the fit's, and the classic model's), and residuals:
    ``residuals_px`` {rms_before, mean_before, rms_after, mean_after} for images (after: on the
    units kept), ``errors`` {before, after} in mm and degrees for poses and points."""
    obs, fine = fo.observations, fo.fine
    if not obs.sessions:
        return []
    mount = obs.placement
    S, G = _per_session(*fo.model.placements(fo.model.full_vector(fine.x)), obs)
    Sc, Gc = _per_session(*fo.classic_model.placements(fo.classic.x), obs)
    after = session_totals(fo.model, fine.x, fo.data, fine.inliers)
    before = session_totals(fo.classic_model, fo.classic.x, fo.data)
    at_start = session_totals(fo.model, fo.x_rough, fo.data)
    ses = obs.session_of_row
    starts = []
    for k, sk in enumerate(fo.session_starts):
        st = {"used": sk.used}
        r = at_start[k] if k < len(at_start) else {}
        if "px" in r:
            st.update(rms_px=r["px"]["rms"], mean_px=r["px"]["mean"])
        elif r:
            st["position_mm"] = r["position_mm"]
        if sk.hand_eye is not None:
            st.update(method=sk.hand_eye.method)
        starts.append(st)
    out = []
    for k, s in enumerate(obs.sessions):
        rows = [images[i] for i in np.flatnonzero(ses == k)]
        entry = {"label": s.label, "captures": s.source,
                 **({"camera": s.camera_name,
                     "intrinsics": {"K": s.camera.K.tolist(), "dist": s.camera.dist.tolist(),
                                    "image_size": list(s.camera.image_size),
                                    "source": s.camera.source}} if s.camera is not None
                    else {}),
                 "images": [r["image"] for r in rows],
                 "used": int(sum(bool(r["used"]) for r in rows)),
                 "start": starts[k] if k < len(starts) else None,
                 **mount.to_report(S[k], G[k]),
                 "classic": mount.to_report(Sc[k], Gc[k])}
        a, b = after[k] if k < len(after) else {}, before[k] if k < len(before) else {}
        if obs.kind == "images":
            entry["residuals_px"] = {"rms_before": b.get("px", {}).get("rms"),
                                     "mean_before": b.get("px", {}).get("mean"),
                                     "rms_after": a.get("px", {}).get("rms"),
                                     "mean_after": a.get("px", {}).get("mean")}
        else:
            entry["errors"] = {"before": b, "after": a}
        entry["noise"] = session_noise_entry(fo, k)
        own = per_session_joints_entry(fo, k)
        if own:
            entry["joints"] = own
        out.append(entry)
    return out


def per_session_joints_entry(fo, k: int) -> dict:
    """report.json ``sessions[k].joints`` (``--per-session``): {joint: {component: [value,
    change from the last session's, its std]}} as session k saw them [m, rad]; the last session's
    are the joints' own parameters (calibrated.urdf's), its changes zero."""
    pm = fo.model.full_parameters
    if not getattr(pm, "per_session", None):
        return {}
    x = fo.model.full_vector(fo.fine.x)
    corr = pm.joint_corrections(x, k)
    std = np.full(pm.size, np.nan)
    std[fo.fine.free] = np.sqrt(np.maximum(np.diag(fo.fine.covariance), 0.0))
    label = pm.sessions[k]
    out = {}
    for joint, comps in pm.per_session.items():
        j = pm.joint_names.index(joint)
        entry = {}
        for c in comps:
            name = f"{joint}@{label}.{c}"
            i = pm.index(name) if name in pm.names else None
            entry[c] = {"value": float(corr[j, TWIST_LABELS.index(c)]),
                        "change": 0.0 if i is None else float(x[i]),
                        "change_std": (None if i is None or not np.isfinite(std[i])
                                       else float(std[i]))}
        out[joint] = entry
    return out


def session_noise_entry(fo, k: int) -> dict | None:
    """report.json ``sessions[k].noise``: the session's own noise (variance components,
    :mod:`pincal.identify.variance`) in the residuals' unit and in mm (points), its redundancy,
    its weight against the first session's, and whether its kinematics disagree with the
    others' (the F test: its noise were it fitted alone)."""
    sn = fo.session_noise
    if sn is None:
        return None
    obs = fo.observations
    if obs.kind == "images":
        unit, scale = "px", 1.0
    elif obs.kind == "points":
        unit, scale = "mm", obs.position_std * 1e3
    else:
        unit, scale = "x the stated noise", 1.0
    w = (sn.sigma[0] / sn.sigma[k]) ** 2
    return {"sigma": float(sn.sigma[k] * scale), "unit": unit,
            "alone_sigma": (None if not np.isfinite(sn.alone_sigma[k])
                            else float(sn.alone_sigma[k] * scale)),
            "redundancy": float(sn.redundancy[k]), "units": int(sn.units[k]),
            "weight": float(w), "rounds": int(sn.rounds),
            "f_stat": None if not np.isfinite(sn.f_stat[k]) else float(sn.f_stat[k]),
            "p_value": float(sn.p_value[k]), "kinematics_disagree": bool(sn.disagrees[k]),
            "differing_joints": [{"joint": j, "f_stat": f, "p_value": p, "share": c}
                                 for j, f, p, c in (sn.differing[k] if sn.differing else [])]}


def _urdf_corrections(fo) -> np.ndarray:
    """The joint corrections (n, 6) calibrated.urdf holds: the fit's, or with non-geometric
    terms the geometric fit's (:attr:`pincal.pipeline.FitOutcome.geometric`)."""
    model, fine = fo.geometric if fo.geometric is not None else (fo.model, fo.fine)
    return model.full_parameters.joint_corrections(model.full_vector(fine.x))


def joint_effects(kin, terms, theta: np.ndarray, Q: np.ndarray) -> list[dict]:
    """report.json ``model.joint_effects``: per joint that the terms change (the lateral terms
    move a frame, not a joint), d(q) = sum_k theta_k phi_k(q) over the fit's rows (N, n):
    its mean, its peak to peak and its std about the mean [rad or m]. A term's own
    ``max_effect`` can be large where its phi is nearly constant over the captured range
    (cos q near q = pi): a constant is a zero offset, which the fit shares between the terms
    and the geometry as their priors allow, and the peak to peak is what the terms change of
    the joint across the capture (on the UR10's series C, --model full: the shoulder lift's
    cos q alone 566 mdeg, the lift's terms together 81 mdeg peak to peak)."""
    if not len(Q):
        return []
    d = terms.deltas(kin, Q, theta)
    out = []
    for j in sorted({t.joint for t in terms.terms if t.kind not in LATERAL}):
        v = d[:, j]
        out.append({"joint": kin.joint_names[j], "mean": float(v.mean()),
                    "peak_to_peak": float(np.ptp(v)), "std": float(v.std()),
                    "unit": "m" if kin.chain[j].kind == "prismatic" else "rad"})
    return out


def model_entry(fo, opts) -> dict:
    """report.json's ``model``: which terms beyond the geometry the fit has (``--model``), the
    choice of ``--model auto`` with its folds, and each term's value and std with its unit;
    the formula is :mod:`pincal.model.terms`'."""
    pm = fo.model.full_parameters
    terms = getattr(pm, "terms", None)
    out = {"kind": opts.model if opts.model != "auto" else (fo.model_choice or {}).get(
               "chosen", "geometric"),
           "asked": opts.model, "terms": []}
    if fo.model_choice:
        out["auto"] = fo.model_choice
    if terms is None:
        return out
    x = fo.model.full_vector(fo.fine.x)
    pos = {int(i): k for k, i in enumerate(fo.fine.free)}
    for k, t in enumerate(terms.terms):
        i = pm.term_slice.start + k
        j = pos.get(i)
        prismatic = fo.kin.chain[t.joint].kind == "prismatic"
        unit = (("m" if prismatic else "rad")
                + ("/(N m)" if t.kind == "compliance" or t.block == "lateral" else ""))
        out["terms"].append({
            "name": t.name, "joint": t.joint_name, "kind": t.kind, "weight": t.weight,
            "value": float(x[i]), "unit": unit,
            "std": None if j is None else float(np.sqrt(max(fo.fine.covariance[j, j], 0.0))),
            "identifiable": j is not None,
            "max_effect": float(abs(x[i]) * terms.scales[k]) if terms.scales else None,
            **({} if t.range is None else {"range": list(t.range)})})
    out["joint_effects"] = joint_effects(fo.kin, terms, x[pm.term_slice],
                                         fo.data.observations.joint_values)
    out["gravity"] = list(terms.gravity)
    if terms.near_zero:  # left out of the default compliance: their torque stays near zero
        unit = "N m" if terms.terms and terms.terms[0].weight is None else "m (per N)"
        out["near_zero_torque"] = [{"joint": j, "max_torque": float(v), "unit": unit}
                                   for j, v in terms.near_zero]
    out["payload_kg"], out["payload_frame"] = terms.payload, terms.tool_frame
    if fo.geometric is not None:  # calibrated.urdf's model: the geometric fit of the same rows
        g_model, g_fine = fo.geometric
        _, S, G, g_extra = g_model.state(g_fine.x)
        corr = g_model.full_parameters.joint_corrections(g_model.full_vector(g_fine.x))
        res, _ = errors_by_row(g_model, g_fine.x, fo.data, keep=g_fine.inliers)
        out["geometric"] = {"corrections": {nm: c.tolist() for nm, c in
                                            zip(fo.kin.joint_names, corr, strict=True)},
                            **fo.observations.placement.to_report(S, G),
                            "residuals": res,
                            **({"tool_points": {m: p.tolist() for m, p in zip(
                                fo.observations.markers, g_extra, strict=True)}}
                               if fo.observations.kind == "points" else {}),
                            **({"intrinsics": {"K": Intrinsics.from_vector(
                                g_extra, fo.observations.camera.image_size).K.tolist(),
                                "dist": g_extra[4:9].tolist()}}
                               if fo.observations.kind == "images" else {}),
                            "note": "the geometric fit of the same rows: what calibrated.urdf "
                                    "holds, for a planner that does not apply the terms"}
        if fo.observations.sessions:  # each session's placements in the geometric fit
            Sg, Gg = _per_session(*g_model.placements(g_model.full_vector(g_fine.x)),
                                  fo.observations)
            out["geometric"]["sessions"] = [
                {"label": sk.label, **fo.observations.placement.to_report(Sg[k], Gg[k])}
                for k, sk in enumerate(fo.observations.sessions)]
    out["note"] = ("q_actual = q_reading + sum of value x phi(q_reading): compliance phi = the "
                   "gravity torque about the joint's axis [N m] (the URDF's inertias, or a unit "
                   "weight of 1 N at 'weight'), harmonic phi = sin q, cos q, sin 2q, cos 2q; "
                   "max_effect: the largest change of the joint by the term alone over the "
                   "capture [rad or m]; joint_effects: all of a joint's terms together over the "
                   "fit's rows (their mean a zero offset, shared with the geometry)")
    return out


def _target_entries(rep: dict, obs, data, fo, fine) -> None:
    """A tree's report ``targets``: beside each target's placement its board (images) or its
    markers fitted in its frame (points, [m]), its rows used and its residuals ({mean, rms,
    max} px or mm, on the units kept), and the classic model's placement."""
    units = data.observations.unit_errors(fo.model.residuals(fine.x, data.observations))
    tgt = np.asarray(data.observations.target)[np.asarray(data.observations.image_index)]
    keep = np.asarray(fine.inliers, bool)
    used_rows = np.asarray(obs.row_target)[np.asarray(data.rows)]
    for k, entry in enumerate(rep["targets"]):
        if obs.kind == "images":
            entry["board"] = obs.boards[k].to_dict()
        entry["rows"] = int(np.sum(used_rows == k))
        entry["residuals"] = {ROW_METRICS[m][0]: _stats(v[keep & (tgt == k)] * ROW_METRICS[m][1])
                              for m, v in units.items()}
        entry["classic"] = rep["classic"]["targets"][k]["frame_T_board"]


def tree_entry(kin, tree, fine, names) -> dict:
    """report.json ``tree``: which targets see each joint (a joint lies between the sensor and
    a target when it moves one and not the other), the joints several targets see (a shared
    torso: identified from all of them at once), those no target sees (they move the sensor
    and every target alike, or lie off every path: held at nominal), and per joint how many of
    its six parameters the fit kept (a fixed camera's first joint keeps none: its placement
    merges into the camera's)."""
    s = kin.supports(tree.sensor_frame) if tree.carried else np.zeros(kin.n, bool)
    seen = {t.name: kin.supports(t.frame) ^ s for t in tree.targets}
    kept = {nm: sum(1 for i in fine.free if names[i].startswith(nm + ".")) for nm in
            kin.joint_names}
    by = {nm: [t for t, m in seen.items() if m[j]] for j, nm in enumerate(kin.joint_names)}
    return {"sensor_frame": tree.sensor_frame,
            "joints": [{"joint": nm, "seen_by": by[nm], "free": kept[nm]}
                       for nm in kin.joint_names],
            "shared": [nm for nm in kin.joint_names if len(by[nm]) > 1],
            "unseen": [nm for nm in kin.joint_names if not by[nm]],
            "note": "shared: joints on the paths of several targets, identified from all of "
                    "them in one fit; unseen: joints that move the sensor and every target "
                    "alike (or no target): no image shows them, their parameters are held"}


def build_report(fo, opts, urdf: Path, task=None, point=None) -> dict:
    """report.json of a fit (:class:`pincal.pipeline.FitOutcome`); ``accuracy.validation`` is
    filled in by the pipeline when other poses are given. ``task``: (row ids, joint values
    (N, n)) of task poses (``fit --task``: ``accuracy.task``); ``point``: the tool point of the
    accuracy figures (:class:`pincal.identify.accuracy.PointSpec`, default the tool frame's
    origin)."""
    obs, data, fine = fo.observations, fo.data, fo.fine
    mount = obs.placement
    pm = fo.model.parameters
    _, S, G, extra = fo.model.state(fine.x)
    _, Sc, Gc, extra_c = fo.classic_model.state(fo.classic.x)
    before, rows_b = errors_by_row(fo.classic_model, fo.classic.x, data)
    rough, _ = errors_by_row(fo.model, fo.x_rough, data)
    after, rows_a = errors_by_row(fo.model, fine.x, data, keep=fine.inliers)
    after_all, _ = errors_by_row(fo.model, fine.x, data)
    unit = "px" if data.observations.in_pixels else "x the stated noise"
    cause = "detection" if obs.kind == "images" else "measurement"
    k_of = {int(i): k for k, i in enumerate(data.rows)}
    images = []
    for i, name in enumerate(obs.names):
        entry = {"image": name, "used": False, "reason": obs.reasons[i],
                 "rms_px_before": None, "rms_px_after": None}
        if obs.kind != "images":
            entry.update(position_mm_before=None, position_mm_after=None)
        else:
            entry["recovered"] = bool(obs.images[i].recovered)
        if i in k_of:
            k = k_of[i]
            entry.update(used=k not in fine.rejected_images, reason="")
            if obs.kind == "images":
                entry.update(rms_px_before=float(rows_b["rms_px"][k]),
                             rms_px_after=float(rows_a["rms_px"][k]))
            else:
                entry.update(position_mm_before=float(rows_b["position_mm"][k]),
                             position_mm_after=float(rows_a["position_mm"][k]))
            if k in fine.rejected_images:
                entry["reason"] = (f"rejected: RMS residual {fine.rejected_images[k]:.2f} {unit},"
                                   f" far above the other rows (a wrong joint reading or "
                                   f"{cause})")
        images.append(entry)
    cov = fine.covariance
    rep = {
        "pincal_version": __version__,
        "robot": str(urdf), "captures": obs.source, "observations": obs.kind,
        "tool_frame": fo.kin.tool_frame, "mount": obs.mount,
        **mount.to_report(S, G),
        "classic": mount.to_report(Sc, Gc),
        "intrinsics": None,
        "parameters": parameter_entries(fo.model, fine, fo.x_rough),
        "parameter_correlations": {"names": [pm.names[i] for i in fine.free],
                                   "matrix": np.round(correlations(cov), 6).tolist()},
        "covariance": {"names": [pm.names[i] for i in fine.free],
                       "matrix": at_calibration(pm, fine).tolist(),
                       "note": "of the identifiable parameters, in their units (m, rad, px, "
                               "the terms' own): what predict propagates",
                       **({"held_intrinsics": held_intrinsics_entry(pm, fine)}
                          if fine.held_intrinsics is not None else {})},
        "identifiability": {"n_parameters": pm.size,
                            "n_identifiable": int(len(fine.identifiability.free)),
                            "n_estimated": int(len(fine.free)),
                            "bounded_by_tolerance": bounded_entries(fo, fine),
                            "fixed": fine.identifiability.explanations,
                            "condition_number": fine.identifiability.condition_free,
                            "judged_at_noise": fine.identifiability.noise,
                            "unseen_directions": fine.identifiability.directions,
                            "weak": fine.identifiability.weak_std,
                            "cannot_tell": cannot_tell(
                                fo.kin, fine.identifiability, pm.sensor, pm.target,
                                np.median(data.observations.joint_values, axis=0),
                                data.observations.data_name, unit)},
        "residuals_px": None,
        "images": images,
        "rejected_corners": [],
        "warnings": list(obs.warnings) + unsettled(fine.solves, opts.max_nfev),
        "seconds": dict(fo.seconds),
        "start": start_entry(fo, rough),
        "dh": dh_entry(fo.kin, fo.model, fine.x, fo.x_rough),
        "chain": chain_entry(fo.kin, _urdf_corrections(fo)),
        "rough": _rough_entry(fo.rough),
        "convergence": {"history": fine.history, "solves": fine.solves},
        "predicted_accuracy": predicted_accuracy(fo.model, fine,
                                                 data.observations.joint_values),
        "options": asdict(opts),
    }
    if obs.tree is not None:
        _target_entries(rep, obs, data, fo, fine)
        rep["tree"] = tree_entry(fo.kin, obs.tree, fine, list(pm.names))
        rep["root_frame"] = fo.kin.root_frame
    if obs.kind == "images":
        rep["board"] = obs.board.to_dict()
        c = obs.camera
        refined = fo.model.full_parameters.has_intrinsics
        if len(obs.camera_names) > 1:  # the last session's camera: the rig as it stands now
            c = obs.cameras[obs.camera_of_session[-1]]
            extra = c.intrinsics.vector()
        rep["intrinsics"] = {
            "K": Intrinsics.from_vector(extra, c.image_size).K.tolist(),
            "dist": extra[4:9].tolist(), "image_size": list(c.image_size),
            "rms_px": c.rms_px, "std": _intrinsics_std(fo) if refined else c.std,
            "source": c.source + (" (refined in the fit)" if refined else ""),
            "views_left_out": list(c.views_left_out)}
        if refined and c.std:
            rep["intrinsics"]["calibration_std"] = c.std
        b, r, a, aa = before["px"], rough["px"], after["px"], after_all["px"]
        rep["residuals_px"] = {"rms_before": b["rms"], "mean_before": b["mean"],
                               "rms_rough": r["rms"], "mean_rough": r["mean"],
                               "rms_after": a["rms"], "mean_after": a["mean"],
                               "rms_after_all": aa["rms"], "sigma_px": fine.sigma_px}
        rep["rejected_corners"] = [
            {"image": obs.names[int(data.rows[k])], "corner": c_id, "residual_px": d}
            for k, c_id, d in fine.rejected_corners]
    else:
        rep["noise"] = {"position_std_m": obs.position_std,
                        "orientation_std_rad": obs.orientation_std}
    if getattr(fo, "row_noise", None) is not None:
        rep["noise"] = {**(rep.get("noise") or {}), "rows": fo.row_noise.to_report()}
    if fine.pose_noise is not None:
        rep["noise"] = {**(rep.get("noise") or {}), **fine.pose_noise.to_report()}
        rep["errors"] = {"before": before, "rough": rough, "after": after,
                         "sigma_normalised": fine.sigma_px,
                         "note": "before: nominal model with its best placements; after: the "
                                 "calibration, on the rows kept; sigma_normalised: residual std "
                                 "in units of the stated noise (about 1 when the noise is "
                                 "stated right)"}
    if obs.kind == "points":
        rep["tool_points"] = {m: p.tolist() for m, p in zip(obs.markers, extra, strict=True)}
        rep["classic"]["tool_points"] = {m: p.tolist() for m, p in
                                         zip(obs.markers, extra_c, strict=True)}
        for k, entry in enumerate(rep.get("targets") or ()):  # a tracker's tree
            entry["points"] = {m: rep["tool_points"][m] for m, _ in obs.tree.targets[k].points
                               if m in rep["tool_points"]}
    std = rep["predicted_accuracy"]["tool_position_std_m"]
    rel = rep["predicted_accuracy"]["tool_position_relative_std_m"]
    rep["accuracy"] = {"predicted_tool_std_mm": {"mean": std["mean"] * 1e3,
                                                 "max": std["max"] * 1e3},
                       "predicted_relative_std_mm": {"mean": rel["mean"] * 1e3,
                                                     "max": rel["max"] * 1e3},
                       "captured": accuracy_at(fo, data.observations.joint_values,
                                               point, data.observations.target).summary(),
                       "validation": None}
    rows = rows_entry(fo, data, point)
    if rows is not None:
        rep["accuracy"]["captured"]["rows"] = rows
    if task is not None:
        ids, Q = task
        tgt = None
        if obs.tree is not None:  # every task pose for each target, ids ID@TARGET
            names = [t.name for t in obs.tree.targets]
            ids = [f"{i}@{t}" for i in ids for t in names]
            Q, tgt = np.repeat(Q, len(names), axis=0), np.tile(np.arange(len(names)), len(Q))
        acc = accuracy_at(fo, Q, point, tgt)
        rep["accuracy"]["task"] = {**acc.summary(), "ids": list(ids),
                                   "tool_mm": acc.tool_mm.tolist(),
                                   **({} if acc.expected_mm is None else {
                                       "expected_mm": acc.expected_mm.tolist(),
                                       "expected_p95_per_pose_mm":
                                           acc.expected_p95_mm.tolist()}),
                                   "rot_deg": acc.rot_deg.tolist(),
                                   "target_px": (None if acc.target_px is None
                                                 else acc.target_px.tolist())}
    if opts.params == "offsets":
        rep["joint_offsets"] = joint_offsets(fo.model.full_parameters, fo.kin,
                                             fo.model.full_vector(fine.x))
        # held: not estimated, or estimated by the tolerance alone (no data share: at 0)
        share = dict(zip(np.asarray(fine.free).tolist(), fine.data_share().tolist(),
                         strict=True))
        rep["joint_offsets_held"] = [
            c.name for k, c in enumerate(fo.kin.chain)
            if share.get(offset_index(fo.model.full_parameters, fo.kin, k)[0], 0.0) < 1e-3]
    if obs.sessions:
        rep["sessions"] = sessions_entry(fo, images)
    if getattr(fo, "earlier", None) is not None:
        rep["prior"] = fo.earlier
    if getattr(fo, "per_session", None) is not None:
        rep["per_session"] = {**fo.per_session, "joints": {
            j: list(c) for j, c in fo.per_session["joints"].items()}}
    if getattr(fo, "reidentified", None):
        rep["reidentified"] = fo.reidentified
    rep["model"] = model_entry(fo, opts)
    rep["diagnosis"] = diagnose(rep) + disagreeing_sessions(rep.get("sessions")) + repeated_poses(
        obs.names, obs.joint_table, obs.measured_sensor_T_target(),
        obs.session_of_row if obs.sessions else None,
        obs.row_target if obs.tree is not None else None)
    if fo.hand_eye_budget is not None:  # the kinematics held: what the residual is made of
        from ...identify.handeye_check import judge
        from ...inputs.toolposes import POSE_JOINTS

        tool_poses = tuple(obs.joint_header) == tuple(POSE_JOINTS)
        rep["hand_eye"] = {**fo.hand_eye_budget,
                           **judge(fo.hand_eye_budget, rep["diagnosis"], opts, tool_poses)}
    rep["verdict"] = verdict(rep, opts)
    return rep
