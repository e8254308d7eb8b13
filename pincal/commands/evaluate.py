"""``evaluate``: a calibration's errors (and its classic model's) on another capture folder.

The calibration is read once (:class:`pincal.model.calibration.Calibration`); the folder is
observed with its intrinsics and scored with the placements of the session whose label it
carries (capture.yaml ``session:``, else its name), else with those held (the last session's);
``--reregister`` fits the placements to the rows first, the kinematics held
(:mod:`pincal.identify.reregister`). A folder scored with held placements that leave more than
:data:`pincal.model.calibration.CHECK_RATIO` x the calibration's own residual, where
re-registering brings it within (or halves it), was not taken at that placement: the verdict
says so, and the command line exits 3. A calibration that leaves more than
:data:`WORSE_RATIO` x the nominal model's RMS on the rows scored (each with its placements, or
both re-registered) is worse than the robot's own nominal there: ``against_nominal`` says so
with the figures, naming the rows outside the joint ranges the captures covered
(``outside_captured``, :mod:`pincal.model.ranges`), and the command line exits 3; non-geometric
terms that leave more than that over calibrated.urdf's geometric fit alone are named beside.
``expected`` (:func:`expected_entry`) sets each row's error beside the error the calibration
predicts a new row there will show, and counts the rows within its 95% value.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import InputError
from ..identify.reidentified import clusters
from ..identify.reidentified import entries as reid_entries
from ..identify.reidentified import lines as reid_lines
from ..identify.reregister import reregister as reregister_placements
from ..inputs.captures import parse_board, read_capture
from ..inputs.limits import check_joint_limits
from ..inputs.offpath import filled, terms_need_posture
from ..inputs.subtree import onto_tree
from ..model.calibration import CHECK_RATIO, Calibration
from ..model.ranges import captured_range, outside, outside_lines, row_joints
from ..observe.record import observe
from ..options import FitOptions
from ..outputs.report.build import errors_by_row
from ..outputs.report.diagnosis import RATIO, diagnose


def observed(cal: Calibration, urdf, captures, progress_factory=None,
             reestimate: bool = False):
    """A capture folder observed for a calibration: (its chain on ``urdf``, observations,
    rows, capture); the folder's kind must be the calibration's, its tool frame and mount too
    (a tree's: the folder is the tree, or one of its chains or some of its targets,
    :mod:`pincal.inputs.subtree`), and its images are read with the calibration's intrinsics
    (``reestimate``: with the folder's own when it has intrinsics/ images: calibrated from
    those and its robot images)."""
    capture = read_capture(captures)
    if capture.observations != cal.kind:
        raise InputError(f"{capture.yaml_path}: observations '{capture.observations}' differs "
                         f"from the calibration's '{cal.kind}'", culprit=str(capture.yaml_path))
    tree = cal.tree
    chain = cal.chain(urdf)
    sub, boards = None, ()
    if tree is not None:  # a folder of part of the tree: its rows in the tree's terms
        boards = tuple(parse_board(t["board"], cal.where)
                       for t in cal.report.get("targets", ()) if "board" in t)
        sub = onto_tree(capture, tree, chain.kin, boards)
        if sub is not None:
            capture = sub.capture
    capture = filled(capture, chain.kin)  # a tree's empty cells: off their rows' paths
    # what the folder did not record (empty cells, the other arm's columns) a gravity model
    # would read
    terms_need_posture(capture.unrecorded, cal.terms(chain.kin), chain.kin,
                       str(capture.csv_path))
    checks = () if tree is not None else (("tool_frame", capture.tool_frame, cal.tool_frame),
                                          ("mount", capture.mount, cal.mount_name))
    for what, theirs, ours in checks:
        if theirs != ours:
            raise InputError(f"{capture.yaml_path}: {what} '{theirs}' differs from the "
                             f"calibration's '{ours}'", culprit=str(capture.yaml_path))
    if tree is None and capture.tree is not None:
        raise InputError(f"{capture.yaml_path}: a tree's capture (targets), the calibration "
                         f"is of one chain (tool_frame '{cal.tool_frame}')",
                         culprit=str(capture.yaml_path))
    capture.joint_values(chain.kin)
    intr = cal.intrinsics
    if reestimate and capture.observations == "images" and capture.intrinsics_images:
        intr = None
    obs = observe(capture, progress_factory,
                  intrinsics=None if intr is None else (intr.K, intr.dist),
                  chain_joints=chain.kin.joint_names)
    if sub is not None:
        obs = sub.observations(obs, tree, boards)
    Q = obs.joint_values(chain.kin)
    check_joint_limits(chain.kin, Q, obs.names, obs.table_of)
    data = obs.chain_data(Q)
    if len(data.rows) == 0:
        raise InputError(f"{capture.root}: the board was found in none of its images",
                         culprit=str(capture.root))
    return chain, obs, data, capture


def held_accuracy(cal: Calibration, chain, data, obs):
    """:class:`pincal.identify.accuracy.TaskAccuracy` of a calibration at the rows of an image
    folder scored with its placements held, each image's noise its own (detection's predicted
    corner std, :func:`pincal.identify.accuracy.image_error`); None for poses and points or a
    calibration without each pose's own error."""
    if cal.kind != "images" or cal.pose_noise() is None:
        return None
    return _at_rows(cal, chain, data, obs.detection_var(data.rows))


def _at_rows(cal: Calibration, chain, data, detection=None):
    """:func:`pincal.commands.predict.accuracy_of` at the target point of the rows scored
    (a tree's target per row); ``detection`` as there."""
    from ..identify.accuracy import PointSpec
    from .predict import accuracy_of

    o = data.observations
    target = None if getattr(o, "target", None) is None else np.asarray(o.target, int)
    return accuracy_of(cal, chain, np.asarray(o.joint_values, float), PointSpec("target"),
                       target, detection=detection)


def judged_against(cal: Calibration, acc=None) -> tuple[float, str]:
    """(the RMS new rows at the calibration's placements should reach, what it is): the
    calibration's own (:meth:`Calibration.residual`), or, where that is the error it predicts
    a new row shows and ``acc`` gives it at these rows (:func:`held_accuracy`), the RMS of
    their own ``expected_px`` ('expected here': their poses, their images' noise), never
    below the in-sample residual. A folder of more turned or farther views than the fit's
    carries more corner noise; judged by the captures' own it passed for a moved camera."""
    expected, source = cal.residual()
    if acc is not None and acc.expected_px is not None and source == "expected":
        here = float(np.sqrt(np.mean(np.square(acc.expected_px))))
        own = float(cal.report["residuals_px"]["rms_after"])
        return max(here, own), "expected here"
    return expected, source


def placement_verdict(cal: Calibration, rr, capture, acc=None) -> dict:
    """evaluate's verdict on the placements it held (a folder of no session of the
    calibration): {ok, held, reregistered, limit, expected_source, unit, reason} (the module
    docstring); ``acc`` the calibration's accuracy at these rows (:func:`judged_against`)."""
    metric = "px" if cal.kind == "images" else "position_mm"
    unit = "px" if cal.kind == "images" else "mm"
    expected, source = judged_against(cal, acc)
    limit = CHECK_RATIO * expected
    held, now = rr.held[metric]["rms"], rr.now[metric]["rms"]
    bad = held > limit and (now <= limit or now <= 0.5 * held)
    reason = ""
    if bad:
        labels = [s["label"] for s in cal.sessions]
        reason = (f"{capture.root}: with the calibration's placements"
                  + (" (the last session's)" if labels else "")
                  + f" these rows leave {held:.4g} {unit} RMS, above {limit:.4g} {unit} "
                  f"({CHECK_RATIO:g}x the calibration's "
                  + ("prediction for them" if source == "expected here" else "own")
                  + f" {expected:.4g}); re-registered they "
                  f"leave {now:.4g} {unit}: they were not taken at the placement held (the "
                  "camera, the tracker or the board stood elsewhere). Score them with "
                  "--reregister"
                  + (f", or label the folder as the session it belongs to (capture.yaml "
                     f"session: one of {', '.join(labels)})" if labels else ""))
    return {"ok": not bad, "held": held, "reregistered": now, "limit": limit,
            "expected_source": source, "unit": unit, "reason": reason}


WORSE_RATIO = 1.05
"""A calibration above this times the nominal model's RMS on the rows scored is worse than
nominal (5%: what two fits of the same rows may differ by without a fault)."""


def against_nominal(ev: dict) -> dict | None:
    """eval.json ``against_nominal``: {ok, calibrated, nominal, geometric, unit, reason} (the
    module docstring), None without a nominal model in the report."""
    metric = "px" if ev["observations"] == "images" else "position_mm"
    unit = "px" if metric == "px" else "mm"
    if "before" not in ev or metric not in ev["before"]:
        return None
    a, b = ev["after"][metric]["rms"], ev["before"][metric]["rms"]
    g = ev["after_geometric"][metric]["rms"] if "after_geometric" in ev else None
    worse = a > WORSE_RATIO * b
    terms_worse = g is not None and a > WORSE_RATIO * g
    how = ("both re-registered to these rows" if ev.get("reregistered")
           else "each with its placements")
    out_lines = outside_lines(ev.get("outside_captured"), "rows")
    reason = ""
    if worse:
        reason = (f"{ev['captures']}: the calibration leaves {a:.4g} {unit} RMS on these rows, "
                  f"worse than the robot's nominal model {b:.4g} {unit} ({how})"
                  + (f"; {out_lines[0]}" if out_lines else "")
                  + (f"; calibrated.urdf's geometric fit alone leaves {g:.4g} {unit}: the "
                     "non-geometric terms make it worse" if terms_worse else "")
                  + "; recalibrate with these rows among the captures")
    elif terms_worse:
        reason = (f"{ev['captures']}: the calibration leaves {a:.4g} {unit} RMS on these rows, "
                  f"worse than its geometric fit alone (calibrated.urdf) {g:.4g} {unit} ({how})"
                  + (f"; {out_lines[0]}" if out_lines else "")
                  + ": its non-geometric terms make it worse here; use calibrated.urdf without "
                  "them (--model geometric), or capture poses where these rows lie")
    return {"ok": not worse, "calibrated": a, "nominal": b, "geometric": g, "unit": unit,
            "ratio": a / b if b > 0 else None, "terms_worse": bool(terms_worse),
            "reason": reason}


OUTLIER_RATIO = 5.0
"""A row whose error is this many times the median row's is named (eval.json ``diagnosis``)."""


def rows_diagnosis(kind: str, images: list) -> list[dict]:
    """eval.json ``diagnosis``, as fit's names rows that disagree with the rest
    (:func:`pincal.outputs.report.diagnosis.diagnose`): a run of consecutive rows that fits
    several times worse than the others (the target or the sensor moved for them: a marker
    shifted, a board knocked), then the other rows whose error is :data:`OUTLIER_RATIO` times
    the median row's or more ({kind: 'outliers', rows, ratio, message}: a wrong joint reading, a
    marker re-identified); empty when the rows agree."""
    key = "rms_px_after" if kind == "images" else "position_mm_after"
    unit = "px" if kind == "images" else "mm"
    vals = {i["image"]: i[key] for i in images
            if i.get(key) is not None and np.isfinite(i[key])}
    out = []
    for d in diagnose({"observations": kind, "images": images}):
        # a step raises every row of the run; one bad row among ordinary ones is no run (fit
        # never meets that case: its robust stages reject such a row first)
        inside = [vals[n] for n in d.get("rows", ()) if n in vals]
        rest = [v for n, v in vals.items() if n not in set(d.get("rows", ()))]
        if d["kind"] != "run" or (inside and rest
                                  and np.median(inside) >= RATIO * np.median(rest)):
            out.append(d)
    if len(vals) >= 4:
        med = float(np.median(list(vals.values())))
        inrun = {n for d in out for n in d.get("rows", ())}
        bad = [n for n, v in vals.items() if n not in inrun and med > 0
               and v >= OUTLIER_RATIO * med]
        if bad:
            worst = max(vals[n] for n in bad)
            out.append({"kind": "outliers", "rows": bad, "ratio": worst / med,
                        "message": f"{len(bad)} row{'s' if len(bad) > 1 else ''} "
                                   f"({', '.join(bad[:5])}{', ...' if len(bad) > 5 else ''}) "
                                   f"fit {OUTLIER_RATIO:g}x or more worse than the median row "
                                   f"({med:.4g} {unit}; the worst {worst:.4g} {unit}): check "
                                   "their joint readings, and whether the target or the "
                                   "sensor moved for them; the totals include them"})
    return out


def evaluate(urdf: str | Path, captures: str | Path, calibration, progress_factory=None,
             reregister: bool = False, opts: FitOptions | None = None) -> dict:
    """Errors of a calibration (report.json's path, its dict, or a :class:`Calibration`) and of
    its classic model on another capture folder: per row and over all, in px for images, mm
    and degrees for poses and points (eval.json's content; the module docstring)."""
    cal = Calibration.of(calibration)
    chain, obs, data, capture = observed(cal, urdf, captures, progress_factory)
    session = cal.session(capture.label, capture.root)
    if session is not None:
        cal = cal.at_session(session)
        chain = cal.chain(chain.kin)  # its kinematics too (--per-session)
    placement = ("reregistered" if reregister else
                 f"session {session['label']}" if session is not None else "held")
    out = {"captures": str(capture.root), "calibration": cal.where, "observations": cal.kind,
           "n_rows": obs.n_rows, "n_used": int(len(data.rows)), "urdf": chain.urdf,
           "reregistered": bool(reregister), "placement": placement, "label": capture.label}
    per_row, found = {}, []
    acc = None if reregister else held_accuracy(cal, chain, data, obs)
    with threadpool_limits(limits=1, user_api="blas"):
        for label, model, x, free in cal.models(chain, obs.markers):
            if reregister or (label == "after" and session is None):
                rr = reregister_placements(model, x, data.observations, free,
                                           opts or FitOptions(),
                                           lambda m, z: errors_by_row(m, z, data))
                if reregister:
                    x = rr.x
                    out.setdefault("moved", {})[label] = rr.moved
                    out.setdefault("moved_std", {})[label] = rr.moved_std
                    out.setdefault("held_unseen", {})[label] = rr.held_unseen
                else:  # the held placements scored; the re-registered only judge them
                    out["verdict"] = placement_verdict(cal, rr, capture, acc)
            totals, rows = errors_by_row(model, x, data)
            out[label] = totals
            per_row[label] = rows
            if label == "after" and cal.kind == "poses":
                found = clusters(model, x, data.observations, data.rows)
    images = []
    k_of = {int(i): k for k, i in enumerate(data.rows)}
    for i, name in enumerate(obs.names):
        entry = {"image": name, "found": i in k_of, "reason": obs.reasons[i]}
        if obs.tree is not None:  # a row per image and target
            entry["target"] = obs.tree.targets[int(obs.row_target[i])].name
        for label in ("before", "after", "after_geometric"):
            for metric, vals in per_row.get(label, {}).items():
                entry[f"{metric}_{label}"] = (float(vals[k_of[i]]) if i in k_of else None)
        images.append(entry)
    out["images"] = images
    out["diagnosis"] = rows_diagnosis(cal.kind, images)
    if cal.kind == "poses" and found:  # a marker body re-identified (as fit names it)
        names = None if obs.tree is None else [t.name for t in obs.tree.targets]
        out["reidentified"] = reid_entries(found, obs.names, names)
        out["diagnosis"] = [{"kind": "reidentified", "rows": e["rows"], "message": ln}
                            for e, ln in zip(out["reidentified"],
                                             reid_lines(out["reidentified"], False),
                                             strict=True)] + [
            d for d in out["diagnosis"]  # a run or outliers that are those rows: named once
            if not set(d.get("rows", ())) <= {r for e in out["reidentified"] for r in e["rows"]}]
    span = captured_range(cal.report, chain.kin.n)
    if span is not None:
        out["outside_captured"] = outside(
            chain.kin, data.observations.joint_values, *span,
            moves=row_joints(chain.kin, cal.tree, data.observations.target)).summary()
    nominal = against_nominal(out)
    if nominal is not None:
        out["against_nominal"] = nominal
    expected = expected_entry(cal, chain, data, images, reregister, acc)
    if expected is not None:
        out["expected"] = expected
    if cal.kind == "images":  # the keys of earlier versions
        out["n_images"], out["n_found"] = out["n_rows"], out["n_used"]
        for label in ("before", "after"):
            px = out.get(label, {}).get("px", {})
            out[f"mean_px_{label}"] = px.get("mean")
            out[f"rms_px_{label}"] = px.get("rms")
    return out


def expected_entry(cal: Calibration, chain, data, images: list, reregister: bool,
                   held=None) -> dict | None:
    """eval.json ``expected``: each row's error against the error the calibration predicts a
    new row there will show (``pincal predict``'s ``expected_px`` and ``expected_p95_px`` for
    images scored with the placements held, ``expected_mm`` and ``expected_p95_mm`` at the
    target point for poses and points re-registered: the alignment those figures remove);
    {rows, observed_rms, expected_rms, within_p95, unit, note}, each row's pair in ``images``;
    None where no such figure applies (the calibration has no per-pose error, images
    re-registered, poses and points scored with the placements held). ``held``: images
    scored with the placements held, :func:`held_accuracy` (each image's noise its own)."""
    images_held = cal.kind == "images" and not reregister
    rows_aligned = cal.kind != "images" and reregister
    if cal.pose_noise() is None or not (images_held or rows_aligned):
        return None
    acc = held if images_held else _at_rows(cal, chain, data)
    if acc is None:
        return None
    one, p95 = ((acc.expected_px, acc.expected_p95_px) if images_held
                else (acc.expected_mm, acc.expected_p95_mm))
    if one is None or p95 is None:
        return None
    key, unit = ("rms_px_after", "px") if images_held else ("position_mm_after", "mm")
    used = [e for e in images if e["found"]]
    if len(used) != len(one):
        return None
    seen = np.array([e[key] for e in used], float)
    name = "px" if images_held else "mm"
    for e, a, b in zip(used, one, p95, strict=True):
        e[f"expected_{name}"], e[f"expected_p95_{name}"] = float(a), float(b)
    inside = int(np.sum(seen <= p95))
    return {"rows": len(used), "observed_rms": float(np.sqrt(np.mean(seen ** 2))),
            "expected_rms": float(np.sqrt(np.mean(np.square(one)))),
            "within_p95": inside / len(used), "p_value": few_within(inside, len(used)),
            "unit": unit,
            "note": ("each row's error against the error the calibration predicts a new row "
                     "there will show (pincal predict's expected_* at its pose: the model's "
                     "error, the pose's own and the sensor's noise); within_p95: the share of "
                     "rows within the 95% value, about 0.95 where the calibration holds; "
                     "p_value: the chance of so few within where it holds (binomial)")}


def few_within(k: int, n: int, p: float = 0.95) -> float:
    """P(X <= k) for X ~ Binomial(n, p): the chance that k or fewer of n rows fall within the
    95% value where the calibration holds (rows independent)."""
    from scipy.stats import binom

    return float(binom.cdf(k, n, p))


def validation_entry(ev: dict) -> dict:
    """report.json's ``accuracy.validation`` from an evaluation of other poses."""
    if ev["observations"] == "images":
        a, b = ev["after"]["px"], ev.get("before", {}).get("px", {})
        out = {"captures": ev["captures"], "images": ev["n_used"], "mean_px": a["mean"],
               "rms_px": a["rms"], "classic_mean_px": b.get("mean")}
        if "after_geometric" in ev:
            out["geometric_rms_px"] = ev["after_geometric"]["px"]["rms"]
        return out
    a, b = ev["after"]["position_mm"], ev.get("before", {}).get("position_mm", {})
    out = {"captures": ev["captures"], "rows": ev["n_used"], "mean_mm": a["mean"],
           "rms_mm": a["rms"], "classic_mean_mm": b.get("mean")}
    if "after_geometric" in ev:  # the calibration's geometric part alone
        out["geometric_rms_mm"] = ev["after_geometric"]["position_mm"]["rms"]
    return out
