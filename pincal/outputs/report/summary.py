"""The text summary of a fit and of an evaluation, as the command line prints it (the command
line is the only module that prints; this one only formats)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...identify.reidentified import lines as reidentified_lines
from ...model.ranges import outside_lines
from ...model.terms import LATERAL

UNSEEN_MOVE = {"mm": 1.0, "deg": 0.1}
"""A re-registered placement's move whose std is above this (and above half the move) is said
to be unseen by the rows, not given as a figure."""

BASE = "the robot's base"
"""What the accuracy figures are relative to when a report does not say."""


def per_session_lines(rep: dict) -> list[str]:
    """``--per-session``: how each earlier session's joints differ from the last session's, in
    mm and mrad with their 1-sigma, those beyond 3 sigma, the largest first."""
    out = []
    for ses in (rep.get("sessions") or [])[:-1]:
        moved = []
        for joint, comps in (ses.get("joints") or {}).items():
            for c, v in comps.items():
                std = v.get("change_std")
                if std is None or std <= 0:
                    continue
                unit = "mm" if c.startswith("t") else "mrad"
                moved.append((abs(v["change"]) / std, f"{joint}.{c} {v['change'] * 1e3:+.3g} "
                                                       f"{unit} (+- {std * 1e3:.2g})"))
        if moved:
            moved.sort(key=lambda t: -t[0])
            big = [text for z, text in moved if z > 3.0]
            out.append(f"  session {ses['label']} against the last: "
                       + (", ".join(big[:6]) + (", ..." if len(big) > 6 else "")
                          if big else "no joint changed beyond 3 sigma"))
    return out + ([""] if out else [])

def table(headers: list[str], rows: list[list], floatfmt: str = "{:.4f}") -> str:
    """A plain right-aligned text table; NaN and None show as '-'."""

    def fmt(v):
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return "-"
        if isinstance(v, float):
            return floatfmt.format(v)
        return str(v)

    cells = [[fmt(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(out)


def start_used(rep: dict) -> str:
    """report.json's ``start.used`` ('sweeps', 'initial_guess' or 'hand_eye'), also of a report
    written before ``start`` was an object (then 'rough' or 'initial_guess')."""
    s = rep.get("start", "sweeps")
    used = s.get("used", "sweeps") if isinstance(s, dict) else s
    return "sweeps" if used == "rough" else used


def start_label(rep: dict) -> str:
    """The start row's name in the error tables of the summary and of report.html: what the fine
    stage started from (report.json's ``start``)."""
    used = start_used(rep)
    if used == "sweeps":
        return "rough (axis measurement)"
    if used == "hand_eye":
        method = rep["start"].get("method", "?")
        return "start (rigid fit)" if method == "rigid" else f"start (hand-eye, {method})"
    return f"start ({used})"


def _error_rows(rep: dict) -> tuple[list[str], list[list], str]:
    """Headers, rows (classic, start, calibrated) and number format of the error table."""
    start = start_label(rep)
    if rep["residuals_px"] is not None:
        r = rep["residuals_px"]
        return (["model", "mean [px]", "rms [px]"],
                [["classic (nominal, best camera and board)", r["mean_before"], r["rms_before"]],
                 [start, r["mean_rough"], r["rms_rough"]],
                 ["calibrated", r["mean_after"], r["rms_after"]]], "{:.3f}")
    e = rep["errors"]
    rows = []
    for label, k in (("classic (nominal, best placements)", "before"), (start, "rough"),
                     ("calibrated", "after")):
        row = [label, e[k]["position_mm"]["mean"], e[k]["position_mm"]["rms"]]
        if "orientation_deg" in e[k]:
            row.append(e[k]["orientation_deg"]["mean"])
        rows.append(row)
    headers = ["model", "mean [mm]", "rms [mm]"] + (["orientation mean [deg]"]
                                                    if len(rows[0]) > 3 else [])
    return headers, rows, "{:.4f}"


def tree_lines(rep: dict) -> list[str]:
    """A tree's targets (each one's rows and residual) and which joints they share or cannot
    see."""
    tr = rep.get("tree")
    if not tr:
        return []
    unit = "px" if rep["observations"] == "images" else "mm"
    key = "px" if unit == "px" else "position_mm"
    out = []
    for t in rep["targets"]:
        r = (t.get("residuals") or {}).get(key) or {}
        rms = r.get("rms")
        out.append(f"  target {t['name']} ({t['frame']}): {t.get('rows', 0)} rows"
                   + (f", {rms:.3f} {unit} RMS" if rms is not None else ""))
    if tr["shared"]:
        out.append(f"  shared by several targets, identified from all of them: "
                   f"{', '.join(tr['shared'])}")
    if tr["unseen"]:
        out.append(f"  seen by no target (they move the camera and every target alike), "
                   f"held: {', '.join(tr['unseen'])}")
    return out


def start_lines(rep: dict) -> list[str]:
    """Which start the fine stage took, and for a hand-eye start its method, residual and the
    rows its consensus left out."""
    used = start_used(rep)
    if used == "sweeps":
        return ["start: rough identification from the single-joint sweeps"]
    if used == "initial_guess":
        return ["start: capture.yaml's initial_guess, the URDF's kinematics"]
    st = rep["start"]
    tried = [c for c in st.get("candidates", ()) if c["rms"] is not None]
    unit = tried[0]["unit"] if tried else ""
    best = min((c["rms"] for c in tried), default=float("nan"))
    if st.get("method") == "rigid":
        text = (f"start: the URDF's kinematics and a rigid fit of the tracker and the markers "
                f"(RMS {best * 1e3:.2f} mm)")
    else:
        text = (f"start: the URDF's kinematics and a closed-form hand-eye solution ("
                f"{st.get('method')}, the best of {len(tried)} after each one's placements fit: "
                f"RMS {best:.3f} {unit}; no sweeps or initial_guess needed)")
    out = [text]
    failed = [c["method"] for c in st.get("candidates", ()) if c["rms"] is None]
    if failed and st.get("method") != "rigid":
        out.append(f"  closed forms that gave no solution on these rows: {', '.join(failed)}")
    gone = st.get("rows_left_out") or []
    if gone:
        more = ", ..." if len(gone) > 5 else ""
        out.append(f"  {len(gone)} rows disagreed with the others' poses and were left out of "
                   f"the start ({', '.join(gone[:5])}{more}); the fit judged them again")
    return out


def session_rows(rep: dict) -> tuple[list, list, str] | None:
    """(headers, rows, number format) of the sessions table (several capture folders), or
    None: per session its label, folder, images used, start, the classic and calibrated
    residuals, and where its camera and board sit relative to the first session's [mm]."""
    sessions = rep.get("sessions") or []
    if len(sessions) < 2:
        return None
    images = rep.get("observations", "images") == "images"
    keys = ("tool_T_camera", "base_T_board") if rep.get("mount") == "eye-in-hand" else (
        "camera_T_base", "tool_T_board")
    def positions(s):  # the camera's and the board's origins in their carriers' frames
        if "targets" in s:  # a tree: the sensor, then each target's board
            S = (np.array(s["sensor_T_camera"], float) if "sensor_T_camera" in s
                 else np.linalg.inv(np.array(s["camera_T_base"], float)))
            return [S[:3, 3], np.array([np.array(t["frame_T_board"], float)[:3, 3]
                                        for t in s["targets"]])]
        T = [np.array(s[k], float) for k in keys]
        if keys[0] == "camera_T_base":
            T[0] = np.linalg.inv(T[0])
        return [t[:3, 3] for t in T]

    first = positions(sessions[0])
    several = any("intrinsics" in s for s in sessions)  # sessions of several cameras
    noisy = all(s.get("noise") for s in sessions)  # each weighed by its own noise
    rows = []
    for s in sessions:
        moved = [float(np.linalg.norm(p - f, axis=-1).max()) * 1e3  # a tree: its targets' most
                 for p, f in zip(positions(s), first, strict=True)]
        if images:
            r = s["residuals_px"]
            fig = [r["rms_before"], r["rms_after"]]
        else:
            fig = [s["errors"]["before"]["position_mm"]["rms"],
                   s["errors"]["after"]["position_mm"]["rms"]]
        start = (s.get("start") or {}).get("used", "")
        cam = ([f"{s.get('camera') or '-'} (fx {s['intrinsics']['K'][0][0]:.1f})"]
               if several else [])
        noise = [(s.get("noise") or {}).get("sigma")] if noisy else []
        rows.append([s["label"], s["captures"], *cam, f"{s['used']}/{len(s['images'])}", start,
                     *fig, *noise, *moved])
    unit = "px" if images else "mm"
    sensor, target = ("camera", "board") if images else ("sensor", "target")
    headers = ["session", "folder", *(["camera"] if several else []), "used", "start",
               f"classic rms [{unit}]", f"calibrated rms [{unit}]",
               *([f"own noise [{sessions[0]['noise']['unit']}]"] if noisy else []),
               f"{sensor} from 1st [mm]", f"{target} from 1st [mm]"]
    return headers, rows, "{:.3f}"


def step_line(st: dict) -> str:
    """One of ``--model auto``'s comparisons (report.json ``model.auto.steps``) in words."""
    regions = (f", ahead on {st['regions_ahead']} of {st['regions']} held-out regions"
               if "regions" in st else "")
    figures = (f"{100 * st['gain']:+.1f}% held out, {st['z']:.1f} standard errors of the rows"
               + regions)
    if st["taken"]:
        return f"{st['candidate']} over {st['kept']}: {figures}"
    return f"{st['candidate']} not over {st['kept']}: {st['failed']}"


def model_lines(rep: dict) -> list[str]:
    """The non-geometric terms (--model): the model, its choice under auto, the terms the data
    saw and the largest joint change they make, and what the geometric fit alone leaves."""
    m = rep.get("model") or {}
    out = []
    auto = m.get("auto")
    if auto:
        c = auto["candidates"]
        # the regions named only where the rule judged a model there (it does once a richer
        # model has won the random rows)
        regions = auto.get("region_folds") if any("region_rms" in v for v in c.values()) else 0
        out.append(f"model auto: {m['kind']} chosen by {auto['folds']}-fold cross-validation "
                   + (f"and {regions} held-out regions of the joint space " if regions else "")
                   + "(held-out RMS " + ", ".join(
                       f"{k} {v['rms']:.4g}" + (f" / {v['region_rms']:.4g}"
                                                if "region_rms" in v else "")
                       for k, v in c.items()) + f" {auto['unit']}"
                   + (", random rows / regions" if regions else "") + ")")
        out += [f"  {step_line(st)}" for st in auto.get("steps") or []]
        failed = auto.get("failed_gates") or {}
        if failed:
            gates = sorted({g for v in failed.values() for r in v
                            for g in re.findall(r"--[a-z][a-z-]+", r)[:1]})
            out.append(f"  the gates refused {', '.join(failed)}"
                       + (f" ({', '.join(gates)})" if gates else "") + ": " + (
                           f"none passed, the first choice {auto['chosen']} stands"
                           if auto["chosen"] in failed else f"{auto['chosen']} kept")
                       + " (report.json model.auto.failed_gates)")
    terms = m.get("terms") or []
    if not terms:
        return out
    seen = [t for t in terms if t["identifiable"]]
    big = max(seen, key=lambda t: t["max_effect"] or 0.0, default=None)
    line = (f"model {m['kind']}: {len(seen)} of {len(terms)} non-geometric terms identifiable "
            "(compensation.yaml; calibrated.urdf holds the geometric fit)")
    eff = max(m.get("joint_effects") or [], key=lambda e: e["peak_to_peak"], default=None)
    if eff is not None:
        rad = eff["unit"] == "rad"
        scale, unit = (np.degrees(1.0) * 1e3, "mdeg") if rad else (1e3, "mm")
        line += (f"; together they vary {eff['joint']} by {eff['peak_to_peak'] * scale:.1f} "
                 f"{unit} peak to peak over the capture (about a mean of "
                 f"{eff['mean'] * scale:.1f} {unit}: a constant, a zero offset the fit shares "
                 "with the geometry"
                 + ("; the lateral terms tilt the joint across its axis and are not counted "
                    "in it" if any(t["kind"] in LATERAL for t in terms) else "")
                 + ")")
    elif big is not None:
        line += (f"; the largest joint change {np.degrees(big['max_effect']) * 1e3:.1f} mdeg "
                 f"({big['name']})")
    out.append(line)
    gone = m.get("near_zero_torque") or []
    if gone:
        out.append("  no compliance for " + ", ".join(
            f"{e['joint']} (gravity's torque at most {e['max_torque']:.3g} {e['unit']})"
            for e in gone) + ": it stays near zero over the captured poses (a vertical axis); "
            "--model-joints names the joints instead")
    g = (m.get("geometric") or {}).get("residuals") or {}
    metric = "px" if "px" in g else "position_mm"
    if g.get(metric):
        unit = "px" if metric == "px" else "mm"
        out.append(f"  the geometric fit alone (calibrated.urdf): RMS {g[metric]['rms']:.4f} "
                   f"{unit} on the same rows")
    return out


def fit_summary(rep: dict, out: Path) -> str:
    """What a user reads after ``pincal fit``: errors, rows used and rejected, the model, time,
    the files written."""
    headers, rows, fmt = _error_rows(rep)
    lines = []
    v = rep.get("verdict")
    if v and not v["ok"]:
        lines += ["SUSPECT: the fit failed a quality gate (its model is suspect.urdf):"]
        lines += [f"  {r}" for r in v["reasons"]]
    val = (rep.get("accuracy") or {}).get("validation")
    if val:
        if "mean_px" in val:
            lines.append(f"validation on {val['images']} other images ({val['captures']}): mean "
                         f"{val['mean_px']:.3f} px, rms {val['rms_px']:.3f} px (classic "
                         f"{val['classic_mean_px']:.3f} px)")
        else:
            lines.append(f"validation on {val['rows']} other rows ({val['captures']}): mean "
                         f"{val['mean_mm']:.4f} mm, rms {val['rms_mm']:.4f} mm (classic "
                         f"{val['classic_mean_mm']:.4f} mm)")
    else:
        lines.append("the figures below are in-sample; validate on other poses with "
                     "--validate OTHER/")
    lines += [table(headers, rows, fmt), ""]
    per_session = session_rows(rep)
    if per_session:
        own = (rep.get("per_session") or {}).get("joints") or {}
        lines += [f"{len(rep['sessions'])} sessions, the kinematics shared"
                  + (f" but for {', '.join(own)} (a placement of its own in each session; "
                     "calibrated.urdf holds the last session's)" if own else "")
                  + ", each with its own camera and board placement"
                  + (" and weighed by its own noise" if rep["sessions"][0].get("noise") else "")
                  + ":", table(*per_session), ""]
        lines += per_session_lines(rep)
    imgs = rep["images"]
    what = "images" if rep["observations"] == "images" else "rows"
    rejected = [i for i in imgs if i["reason"].startswith("rejected")]
    left_out = [i for i in imgs if not i["used"] and not i["reason"].startswith("rejected")]
    line = f"{what}: {sum(i['used'] for i in imgs)} used, {len(rejected)} rejected"
    tree = rep.get("mount") == "tree"
    if tree:  # a row per image and target: a board out of view is no fault
        unseen = [i for i in left_out if i["reason"].startswith("0 ")]
        left_out = [i for i in left_out if not i["reason"].startswith("0 ")]
        n_img = len({i["image"].rsplit("@", 1)[0] for i in imgs})
        views, shot = (("board views", "image") if rep["observations"] == "images"
                       else ("tracked targets", "pose"))
        line = (f"{views} (a row per {shot} and target: {n_img} {shot}s, "
                f"{len(rep['targets'])} targets): {sum(i['used'] for i in imgs)} used, "
                f"{len(rejected)} rejected, {len(unseen)} not in view, {len(left_out)} not "
                "found well enough")
    elif rep["observations"] == "images":
        line += f", {len(left_out)} without a board"
    else:
        line += f"; residual std {rep['errors']['sigma_normalised']:.2f} x the stated noise"
    lines.append(line)
    lines += [f"  re-identified: {ln}" for ln in reidentified_lines(rep.get("reidentified") or [])]
    lines += tree_lines(rep)
    lines += [f"DIAGNOSIS: {d['message']}" for d in rep.get("diagnosis", ())]
    lines += start_lines(rep)
    lines += model_lines(rep)
    found_again = [i["image"] for i in imgs if i.get("recovered")]
    if found_again:
        more = ", ..." if len(found_again) > 5 else ""
        lines.append(f"  {len(found_again)} boards the search missed found where the first fit "
                     f"put them ({', '.join(found_again[:5])}{more}; --no-recover leaves them "
                     "out)")
    lines += [f"  rejected {i['image']}: {i['reason']}" for i in rejected]
    lines += [f"  left out {i['image']}: {i['reason']}" for i in left_out]
    if rep["rejected_corners"]:
        lines.append(f"corners rejected: {len(rep['rejected_corners'])}")
    intr = rep.get("intrinsics") or {}
    if intr:
        k, std = intr["K"], intr.get("std") or {}
        refined = intr.get("source", "").endswith("(refined in the fit)")

        def plus_minus(name):
            return f" +- {std[name]:.2f}" if std.get(name) is not None else ""
        lines.append(f"camera: {intr.get('source', '')}: fx {k[0][0]:.2f}{plus_minus('fx')}, "
                     f"fy {k[1][1]:.2f}{plus_minus('fy')} px"
                     + ("; --hold-intrinsics holds calibrateCamera's values" if refined else ""))
    gone = intr.get("views_left_out") or []
    if gone:
        lines.append(f"camera calibration: {len(gone)} board views left out as far worse than "
                     f"the others ({', '.join(gone[:5])}{', ...' if len(gone) > 5 else ''})")
    lines += [f"warning: {w}" for w in rep.get("warnings", ())]
    ident = rep["identifiability"]
    acc = rep["predicted_accuracy"]["tool_position_std_m"]
    rel = rep["predicted_accuracy"]["tool_position_relative_std_m"]
    est = ident.get("n_estimated", ident["n_identifiable"])
    lines.append(f"parameters: {ident['n_identifiable']} of {ident['n_parameters']} identifiable "
                 + (f"from the data, {est - ident['n_identifiable']} more estimated within "
                    "their tolerance (report.json: why each is not seen, and "
                    "bounded_by_tolerance)" if est > ident["n_identifiable"] else
                    "(report.json lists why each other one is fixed)"))
    pr = rep.get("prior")
    if pr is not None:
        moved = pr.get("released") or []
        lines.append(f"prior: the calibration {pr['source']}; "
                     + ("; ".join(f"{m['parameter']} moved by {m['moved_in']} "
                                  f"({m['sigma']:.1f} sigma): released and estimated anew"
                                  for m in moved) if moved else
                        "no parameter moved beyond its posterior"))
    told = ident.get("cannot_tell") or []
    for entry in [e for e in told if e["kind"] != "merge"] + [e for e in told
                                                               if e["kind"] == "merge"][:2]:
        lines.append(f"  cannot tell: {entry.get('summary', entry['text'])}")
    he = rep.get("hand_eye")
    if he is not None:
        lines += hand_eye_lines(he)
    elif not any(p["identifiable"] for p in rep["parameters"] if p["kind"] == "joint"):
        lines.append("the kinematics are held (no joint parameter is fitted): the tool's "
                     "position carries the URDF's (or the controller's) own error, which these "
                     "images do not measure")
    else:
        task = (rep.get("accuracy") or {}).get("task")
        captured = (rep.get("accuracy") or {}).get("captured")
        if task:
            lines += task_lines(task, "the task poses")
        elif captured:
            lines += task_lines(captured, "the captured poses")
        lines.append(f"predicted tool position std within the captured range: mean "
                     f"{acc['mean'] * 1e3:.3f} mm, max {acc['max'] * 1e3:.3f} mm in the root "
                     f"frame; relative (root frame aligned) mean {rel['mean'] * 1e3:.3f} mm, max "
                     f"{rel['max'] * 1e3:.3f} mm")
    s = rep["seconds"]
    again = f", recover {s['recover']:.2f} s" if "recover" in s else ""
    lines.append(f"time: detect {s['detect']:.1f} s{again}, rough {s['rough']:.2f} s, fine "
                 f"{s['fine']:.2f} s, total {s['total']:.1f} s")
    lines.append(f"wrote {out / rep.get('model_file', 'calibrated.urdf')}, "
                 f"{out / 'report.json'}, {out / 'observations.json'}; figures and "
                 f"{out / 'report.html'}")
    return "\n".join(lines)


def task_lines(acc: dict, where: str) -> list[str]:
    """The predicted accuracy at poses (report.json ``accuracy.task`` or ``accuracy.captured``):
    the tool point's error relative to the robot's base, the rotation, the image, and what the
    captures cannot see there."""
    lines = []
    if acc.get("expected_p95_mm") is not None:
        px, px95 = acc.get("expected_px_rms"), acc.get("expected_p95_px_max")
        image = ""
        if px:
            image = f"; a new image there {px:.3g} px RMS over its corners" + (
                f", below {px95:.3g} px at 95% at every pose" if px95 else "")
        lines.append(f"at {where} the point will be within {acc['expected_p95_mm']:.3g} mm "
                     f"(95%; {acc['expected_rms_mm']:.3g} mm RMS: the model's error and each "
                     "pose's own" + image + ")")
    lines += [f"predicted at {where} ({acc['poses']} poses), {acc['point']} relative to "
             f"{acc.get('relative_to', BASE)} (its placement aligned "
             f"away): {acc['tool_rms_mm']:.4f} mm RMS, "
             f"{acc['tool_max_mm']:.4f} mm max (1 sigma, the model's part); rotation "
             f"{acc['rot_rms_deg']:.4f} "
             "deg RMS"
             + (f"; the target in the image {acc['target_rms_px']:.4f} px RMS"
                if acc.get("target_rms_px") is not None else "")]
    lines += outside_lines(acc.get("outside_captured"), where.removeprefix("the "))
    for u in acc.get("unseen") or []:
        lines.append(f"  not seen: {u['parameter']} moves this point by up to "
                     f"{u['largest_mm_per_unit']:.3g} {u.get('unit', 'mm per unit')} of it, and "
                     f"the captures cannot tell it: {u['why']}")
    return lines


def hand_eye_lines(he: dict) -> list[str]:
    """What a fit with its kinematics held says of its residual (report.json ``hand_eye``)."""
    if "residual_px" in he:
        lines = [f"hand-eye: the kinematics held; of the residual {he['residual_px']:.3f} px, "
                 f"detection leaves {he['detection_px']:.3f} px, the lens "
                 f"{he['lens_px']:.3f} px and the robot's own error {he['robot_px']:.3f} px "
                 f"(about {he['robot_mm']:.2f} mm at the board; each board "
                 f"{he['robot_deg']:.2f} deg from its own PnP pose, median) (in quadrature)"]
    else:
        lines = [f"hand-eye: the kinematics held; the rows fit to {he['residual_mm']:.3f} mm, "
                 f"{he['robot_mm']:.3f} mm of it beyond the stated noise"]
    if he["ok"]:
        lines.append("  handed over (handeye.yaml): the residual is what the robot's own error "
                     "and the lens leave, not a wrong placement")
    lines += [f"  to do better: {r}" for r in he["remedies"]]
    return lines


FEW_P = 0.01
"""evaluate's summary says so when fewer of its rows lie within the calibration's 95% value
than a calibration that holds would give this rarely (eval.json ``expected.p_value``)."""


def evaluate_summary(ev: dict, verbose: bool = False) -> str:
    """The error table of ``pincal evaluate`` (and, ``verbose``, one row per image)."""
    lines = []
    metrics = [m for m in ("px", "position_mm", "orientation_deg") if m in ev["after"]]
    if verbose:
        per = "mean_px" if "px" in metrics else "position_mm"
        lines.append(table(["row", "classic", "calibrated"],
                           [[i["image"], i.get(f"{per}_before"), i.get(f"{per}_after")]
                            for i in ev["images"]], "{:.4f}"))
    what = "images with a board" if ev["observations"] == "images" else "robot poses"
    lines.append(f"{ev['captures']}: {ev['n_used']} of {ev['n_rows']} {what}")
    if str(ev.get("placement", "")).startswith("session "):
        lines.append(f"scored with the placements of the calibration's {ev['placement']} (the "
                     "folder's label, or the folder it was fitted from)")
    elif ev.get("placement") == "held":
        lines.append("scored with the calibration's placements (its last session's)")
    if ev.get("reregistered"):
        m = ev["moved"]["after"]
        sd = (ev.get("moved_std") or {}).get("after") or {}
        what = "target" if ev.get("observations") != "images" else "board"

        held = list((ev.get("held_unseen") or {}).get("after") or {})
        sensor_block = ("camera_T_base", "camera_T_tool", "sensor_T_camera")
        # a tree's targets these rows see: another's block held is no word on theirs
        seen = {f"{i['target']}_T_board" for i in ev.get("images", ())
                if i.get("found") and i.get("target")}
        held = [h for h in held if not seen or h.split(".")[0].split("@")[0] in seen
                or h.split(".")[0].split("@")[0] in sensor_block]

        def part(key: str, unit: str, fmt: str) -> str:
            """A move, or that these rows cannot tell it: held at the calibration's because
            they do not see it at all, or its std above half of it and above UNSEEN_MOVE (a
            tool that keeps one orientation cannot tell the target's offset from the
            sensor's)."""
            camera = key.startswith("camera")
            comp = "t" if key.endswith("_mm") else "r"
            hit = [h for h in held if h.rsplit(".", 1)[-1].startswith(comp)
                   and (h.split(".")[0].split("@")[0] in sensor_block) == camera]
            if hit:
                return "not seen by these rows (held at the calibration's)"
            std = sd.get(key)
            if std is not None and std > max(0.5 * m[key], UNSEEN_MOVE[unit]):
                return f"not seen by these rows ({m[key]:{fmt}} {unit} +- {std:{fmt}})"
            return f"{m[key]:{fmt}} {unit}"
        lines.append(f"placements re-registered to these rows first (kinematics held): camera "
                     f"moved {part('camera_mm', 'mm', '.3f')}, {part('camera_deg', 'deg', '.4f')};"
                     f" {what} {part('board_mm', 'mm', '.3f')}, {part('board_deg', 'deg', '.4f')}")
    lines.append("the URDF given is the " + ("calibrated one: its corrections are already in it, "
                                             "not applied again" if ev.get("urdf") == "calibrated"
                                             else "nominal one: the calibration's corrections "
                                             "are applied to it"))
    unit = {"px": "px", "position_mm": "mm", "orientation_deg": "deg"}
    headers = ["model"] + [f"{h} [{unit[m]}]" for m in metrics for h in ("mean", "rms")]
    rows = [[label] + [ev[k][m][s] for m in metrics for s in ("mean", "rms")]
            for label, k in (("classic", "before"),
                             ("calibrated.urdf (the geometric fit)", "after_geometric"),
                             ("calibrated" if "after_geometric" not in ev
                              else "calibrated, with its non-geometric terms", "after"))
            if k in ev]
    lines.append(table(headers, rows, "{:.3f}" if "px" in metrics else "{:.4f}"))
    ex = ev.get("expected")
    if ex:
        u = ex["unit"]
        few = ex.get("p_value") is not None and ex["p_value"] < FEW_P
        lines.append(f"against what the calibration predicts a new row there will show: "
                     f"{ex['observed_rms']:.4g} {u} RMS observed, {ex['expected_rms']:.4g} {u} "
                     f"expected; {ex['within_p95']:.0%} of the {ex['rows']} rows within its 95% "
                     "value (about 95% where it holds" + (
                         f"; so few in {ex['p_value']:.1%} of captures where it does: these rows "
                         "err more than the calibration's own captures predict, by their views, "
                         "their noise or poses it extrapolates to" if few else "") + ")")
    lines += outside_lines(ev.get("outside_captured"), "rows")
    lines += [f"diagnosis: {d['message']}" for d in ev.get("diagnosis") or ()]
    return "\n".join(lines)


def check_summary(result: dict, out=None) -> str:
    """What ``pincal check`` prints: the verdict, the residuals against the limit, how far the
    camera and the board moved (with the std the noise alone would give), the files."""
    images = result["observations"] == "images"
    r = result["residual_px" if images else "residual_mm"]
    unit = "px" if images else "mm"
    m, sd = result["moved"], result["moved_std"]
    meaning = {"valid": "the calibration holds: the new rows fit as well as its own",
               "moved": "the kinematics hold, but the camera or the board moved: the placements "
                        "were re-registered",
               "changed": "even with the camera and board re-registered the new rows fit worse "
                          "than the calibration allows: the robot changed; recalibrate"}
    lines = [f"{result['verdict'].upper()}: {meaning[result['verdict']]}",
             f"{result['rows']} rows of {result['captures']}: RMS {r['now']:.4f} {unit} with "
             f"the calibration's placements, {r['reregistered']:.4f} {unit} re-registered; limit "
             f"{r['limit']:.4f} {unit} (1.5 x the calibration's {r['calibration_source']} "
             f"{r['calibration']:.4f} {unit})",
             f"camera moved {m['camera_mm']:.3f} mm (noise alone {sd['camera_mm']:.3f}), "
             f"{m['camera_deg']:.4f} deg ({sd['camera_deg']:.4f}); board moved "
             f"{m['board_mm']:.3f} mm ({sd['board_mm']:.3f}), {m['board_deg']:.4f} deg "
             f"({sd['board_deg']:.4f})"]
    unseen = result.get("held_unseen") or {}
    if unseen:
        lines.append(f"held at the calibration's (these rows cannot tell them from the others): "
                     f"{', '.join(unseen)}")
    far = outside_lines(result.get("outside_captured"), "rows")
    lines += far
    if far and result["verdict"] == "changed":
        lines.append("  a fit worse at poses the calibration never saw may be its "
                     "extrapolation, not a change of the robot: check with rows inside those "
                     "ranges to tell")
    if "update" in result:
        ch = result.get("changed") or []
        lines.append("what changed: " + ("; ".join(
            f"{c['parameter']} by {c['moved_in']} ({c['sigma']:.0f} sigma)" for c in ch)
            if ch else result.get("changed_note") or "no single parameter beyond its "
            "posterior: a change the calibration's parameters spread over"))
        lines.append(f"update the calibration: {result['update']}")
    intr = result.get("intrinsics") or {}
    if intr.get("re_estimated"):
        ch = intr["change_px"]
        lines.append(f"intrinsics re-estimated from {intr['source']} (RMS {intr['rms_px']:.3f} "
                     f"px): fx {ch['fx']:+.2f}, fy {ch['fy']:+.2f}, cx {ch['cx']:+.2f}, cy "
                     f"{ch['cy']:+.2f} px from the calibration's")
    if out is not None:
        files = ["check.json"]
        if intr.get("re_estimated") and result["verdict"] != "changed":
            files.append("camera_info.yaml (the intrinsics re-estimated)")
        if result["verdict"] == "moved":
            files.append("report.json (the calibration, re-registered: use it from now on)")
        lines.append(f"wrote {', '.join(files)} in {out}")
    return "\n".join(lines)
