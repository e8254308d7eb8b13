"""What the per-row residuals say about the capture: a run of consecutive rows that fits several
times worse than the rest, the mark of a board or a camera that moved during the capture.

A moved board or camera leaves every row after the move (or, knocked and put back, a run of
rows) with its own placement, which one fit cannot hold: the fit settles on the majority, and
the run fits several times worse, all of it. Scattered bad rows (a wrong joint reading, a
blurred image) do not make a run: the robust fit rejects them one by one.

Over the used rows in the folder's order, with l_i the log of each row's RMS residual after the
fit, every contiguous run [a, b] of L >= :data:`MIN_RUN` rows that leaves at least
:data:`MIN_RUN` others is scored by the two-segment change statistic
d sqrt(L (n - L) / n), d the mean of l over the run less its mean over the rest (prefix sums:
every run in O(n^2) additions; the factor rewards a run for every row that belongs to it, so the
run found is the whole step, not its worst part). The best run is reported when exp(d), the
ratio of the geometric means of the run's and the rest's residuals, is at least :data:`RATIO`
and the run's best row is worse than the rest's median (a run that merely holds a few bad rows
among good ones is not a step).
"""

from __future__ import annotations

import numpy as np

REPEAT_RAD = 1e-4
"""[rad or m] Rows whose joint readings agree to this are taken at the same pose."""
REPEAT_MM, REPEAT_DEG = 2.0, 0.2
"""Two rows at the same pose whose measured target poses differ by more than this (position of
the target's origin [mm] or its rotation [deg]) saw a rig that moved between them."""

RATIO = 3.0
"""A run fitting this many times worse (geometric mean of the rows' RMS) than the rest."""
MIN_RUN = 3
"""Rows in the run, and rows left beside it, at the least."""


def worse_run(rms: np.ndarray) -> tuple[int, int, float] | None:
    """(first, last, ratio) of the run of consecutive rows (indices into ``rms``, inclusive)
    that fits worst against the rest, or None when none is :data:`RATIO` times worse."""
    r = np.asarray(rms, float)
    n = len(r)
    if n < 2 * MIN_RUN or not np.all(np.isfinite(r)) or np.any(r <= 0):
        return None
    logr = np.log(r)
    c = np.r_[0.0, np.cumsum(logr)]
    total = c[-1]
    best_score, k, best = -np.inf, None, 0.0
    for length in range(MIN_RUN, n - MIN_RUN + 1):  # each run length, every start at once
        inside = c[length:] - c[:-length]  # start a = 0 .. n - length
        diff = inside / length - (total - inside) / (n - length)
        score = diff * np.sqrt(length * (n - length) / n)
        a = int(np.argmax(score))
        # ties as a table read row by row would break them: the earlier start, then the shorter
        if score[a] > best_score or (score[a] == best_score and k is not None and a < k[0]):
            best_score, k, best = float(score[a]), (a, a + length - 1), float(diff[a])
    if k is None or not np.isfinite(best_score):
        return None
    if np.exp(best) < RATIO:
        return None
    first, last = int(k[0]), int(k[1])
    rest = np.r_[r[:first], r[last + 1:]]
    if r[first:last + 1].min() <= np.median(rest):
        return None
    return first, last, float(np.exp(best))


def _gmean(v) -> float:
    return float(np.exp(np.mean(np.log(np.asarray(v, float)))))


def diagnose(rep: dict) -> list[dict]:
    """report.json's ``diagnosis``: a session that fits :data:`RATIO` or more times worse than
    the others ({kind: 'session', session, rows, ratio, message}: geometric means of the rows'
    RMS), and in each session (or the one capture) a run of consecutive rows that does ({kind:
    'run', first, last (row names), rows, ratio, message}, module docstring); empty when
    neither."""
    key = "rms_px_after" if rep.get("observations", "images") == "images" else "position_mm_after"
    what = "images" if rep.get("observations", "images") == "images" else "rows"
    ok = {i["image"]: i[key] for i in rep["images"]
          if i.get(key) is not None and i[key] > 0 and np.isfinite(i[key])}
    sessions = rep.get("sessions") or [{"label": None, "images": [i["image"]
                                                                  for i in rep["images"]]}]
    out = []
    flagged = set()
    if len(sessions) > 1:
        per = [[ok[n] for n in s["images"] if n in ok] for s in sessions]
        for k, s in enumerate(sessions):
            rest = [v for j, p in enumerate(per) if j != k for v in p]
            if len(per[k]) < 1 or len(rest) < MIN_RUN:
                continue
            ratio = _gmean(per[k]) / _gmean(rest)
            noise = s.get("noise") or {}
            if noise and not noise.get("kinematics_disagree"):
                continue  # noisier, weighed so, and of the same kinematics: not a fault
            if ratio >= RATIO:
                flagged.add(k)
                names = [n for n in s["images"] if n in ok]
                out.append({"kind": "session", "session": s["label"], "rows": names,
                            "ratio": ratio,
                            "message": f"session {s['label']} ({s.get('captures', '')}) fits "
                                       f"{ratio:.1f}x worse than the others: its {what} "
                                       f"{names[0]} ... {names[-1]} may not be of this robot "
                                       "as the others are (a joint changed, another tool "
                                       "frame), or the camera or board moved within it; check "
                                       "it against a calibration of the others with `pincal "
                                       "check`"})
    for k, s in enumerate(sessions):
        if k in flagged:
            continue
        used = [(n, ok[n]) for n in s["images"] if n in ok]
        found = worse_run(np.array([v for _, v in used], float))
        if found is None:
            continue
        first, last, ratio = found
        names = [n for n, _ in used[first:last + 1]]
        where = (f"after {used[first - 1][0]}" if last == len(used) - 1
                 else f"between {used[first][0]} and {used[last][0]}")
        message = (f"the {len(names)} {what} {names[0]} ... {names[-1]} fit {ratio:.1f}x worse "
                   f"than the other {len(used) - len(names)}"
                   + (f" of session {s['label']}" if s["label"] else "")
                   + f": the board or the camera may have moved {where}. Give them as a "
                   "session of their own (move them into a capture folder of their own and "
                   "fit both folders together: `pincal fit ROBOT A/ B/`), or check them against "
                   "this calibration with `pincal check`, which re-registers the placements")
        entry = {"kind": "run", "first": names[0], "last": names[-1], "rows": names,
                 "ratio": ratio, "message": message}
        if s["label"]:
            entry["session"] = s["label"]
        out.append(entry)
    return out


def disagreeing_sessions(sessions: list) -> list[dict]:
    """report.json ``diagnosis`` entries of kind ``session_kinematics``: a session whose own fit
    would remove a share of its residual beyond its noise (``sessions[k].noise``:
    :mod:`pincal.identify.variance`), named with both figures."""
    out = []
    for s in sessions or []:
        n = s.get("noise") or {}
        if not n.get("kinematics_disagree"):
            continue
        unit = n["unit"]
        joints = n.get("differing_joints") or []
        which = ("; the joints whose own values for this session its rows ask for, strongest "
                 "first: " + ", ".join(f"{d['joint']} (F = {d['f_stat']:.3g}, "
                                       f"{100 * d['share']:.0f}% of its residual)"
                                       for d in joints[:4])
                 + (", ..." if len(joints) > 4 else "")) if joints else ""
        out.append({"kind": "session_kinematics", "session": s["label"],
                    "sigma": n["sigma"], "alone_sigma": n["alone_sigma"], "unit": unit,
                    "f_stat": n["f_stat"], "p_value": n["p_value"],
                    "joints": [d["joint"] for d in joints],
                    "message": f"session {s['label']} ({s.get('captures', '')}): its rows fit "
                               f"the kinematics shared with the others to {n['sigma']:.4g} "
                               f"{unit}, and would fit kinematics of their own to "
                               f"{n['alone_sigma']:.4g} {unit} (F = {n['f_stat']:.3g}, p = "
                               f"{n['p_value']:.1e}): its kinematics disagree with the "
                               f"others' beyond its noise{which}. The robot may have "
                               "changed between the sessions (a joint repaired, the tool "
                               "re-bolted to another frame, a load or temperature), or the "
                               "session holds what the "
                               "model cannot (compliance: --model); give "
                               + (f"--per-session {' '.join(d['joint'] for d in joints[:1])} "
                                  "(or auto) " if joints else "--per-session auto ")
                               + "to fit those joints per session, fit it alone, or check it "
                               "against a calibration of the others with `pincal check`"})
    return out


def repeated_poses(names, joints, poses, sessions=None, targets=None) -> list[dict]:
    """report.json ``diagnosis`` entries of kind ``repeat``: rows taken at the same joint
    readings (to :data:`REPEAT_RAD`) whose measured sensor_T_target (solvePnP's board pose, or
    a pose sensor's) differ by more than :data:`REPEAT_MM` or :data:`REPEAT_DEG`: the robot was
    in the same place, so the camera or the board moved between them. The first row of each
    group is the reference; one entry per capture (or session) naming the pairs and what to do.
    ``poses``: per row a 4x4 or None; ``sessions``: per row its session (pairs within one);
    ``targets``: per row a tree's target (pairs within one: one image sees every board)."""
    Q = np.asarray(joints, float)
    n = len(Q)
    ses = np.zeros(n, int) if sessions is None else np.asarray(sessions, int)
    if targets is not None:
        ses = ses * (int(np.max(targets, initial=0)) + 1) + np.asarray(targets, int)
    from scipy.spatial import cKDTree  # SciPy only where the diagnosis runs

    has = np.array([p is not None for p in poses], bool)
    pairs = []
    if n > 1:
        # pairs within REPEAT_RAD in every joint (Chebyshev distance), as (i, j) with i < j
        close = cKDTree(Q).query_pairs(REPEAT_RAD, p=np.inf, output_type="ndarray")
        close = close[np.lexsort((close[:, 1], close[:, 0]))] if len(close) else close
        for i, j in close:
            i, j = int(i), int(j)
            if not (has[i] and has[j]) or ses[i] != ses[j]:
                continue
            d = np.linalg.inv(np.asarray(poses[i], float)) @ np.asarray(poses[j], float)
            mm = float(np.linalg.norm(np.asarray(poses[j])[:3, 3] - np.asarray(poses[i])[:3, 3])
                       * 1e3)
            deg = float(np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))))
            if mm > REPEAT_MM or deg > REPEAT_DEG:
                pairs.append((i, j, mm, deg))
    if not pairs:
        return []
    shown = ", ".join(f"{names[i]} and {names[j]} ({mm:.1f} mm, {deg:.2f} deg)"
                      for i, j, mm, deg in pairs[:4]) + (", ..." if len(pairs) > 4 else "")
    first_moved = min(j for _, j, _, _ in pairs)
    return [{"kind": "repeat", "pairs": [[names[i], names[j], mm, deg]
                                         for i, j, mm, deg in pairs],
             "first": names[first_moved],
             "message": f"{len(pairs)} pairs of rows were taken at the same joint readings but "
                        f"see the target apart: {shown}. The robot stood still between them, "
                        "so the camera or the board moved: give the rows from "
                        f"{names[first_moved]} on (or each group taken after a move) as a "
                        "session of their own, a capture folder each, and fit them together "
                        "(`pincal fit ROBOT A/ B/`)"}]
