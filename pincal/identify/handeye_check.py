"""What a hand-eye fit can know: its residual's budget, and whether the result is wrong.

A hand-eye fit (``fit --hand-eye``, ``--params placements``) holds the robot's kinematics: each
image's predicted board pose comes from the tool pose the robot reports. Its residual (RMS over
the corners, r_fit [px]) has three parts:

* the lens: what refining the intrinsics in the same fit removes (held intrinsics only:
  r_lens^2 = r_fit^2 - r_ref^2, r_ref that fit's residual);
* detection: what each board's own best pose leaves (solvePnP with the fit's intrinsics, per
  image, r_pnp): no placement can remove it;
* the robot: r_robot^2 = r_ref^2 - r_pnp^2, the tool poses' own error (a joints fit of the
  kinematics removes it), in millimetres at the board r_robot x Z / f (Z the board's depth, f
  the focal length), and per image the angle between the predicted board and its own PnP pose.

A right result limited by the robot or the lens is handed over; a wrong one is not. It is wrong
when the tool poses and the images disagree by more than any robot's own error: the median over
images of the board's distance from where the tool poses put it (the image residual as mm at
the board) above ``max_robot_error_mm``, or of the angle above ``max_robot_error_deg`` (the
wrong mount declared, poses that are not these images', a board the robot does not carry), each
limit at least :data:`ROBOT_SIGMAS` x the error the robot's own tolerances predict at the rows
(:mod:`pincal.identify.robot_error`: a humanoid whose joints sit as their tolerances allow
shows 2 degrees at the hand, and is no wrong mount);
or when the diagnosis finds a run of rows fitting several times worse than the rest (a board or
camera moved during the capture) or rows at one pose seeing the board apart.
"""

from __future__ import annotations

import numpy as np

from ..model.geometry import invert


def _angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angles [deg] of rotation matrices (N, 3, 3)."""
    c = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _rms(v) -> float:
    v = np.asarray(v, float)
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def image_budget(fo, intrinsics, board_pose, refined_px: float | None = None) -> dict:
    """The residual's budget of an image fit whose kinematics are held (module docstring):
    {residual_px, refined_px, detection_px, lens_px, robot_px, robot_mm, robot_deg and board_mm
    (medians over images), per_image: [{image, rms_px, pnp_px, board_mm, angle_deg}]}.
    ``intrinsics``: those of ``fo``'s fit; ``board_pose(points, pixels, K, dist)`` the PnP of
    one board ((4x4, rms) or (None, inf)); ``refined_px``: the residual of the same fit with
    the intrinsics refined (None: they were, in ``fo``), whose detection share is that of
    ``fo``'s intrinsics."""
    data, fine, model = fo.data, fo.fine, fo.model
    o = data.observations
    keep = np.asarray(fine.inliers, bool)
    idx = np.asarray(o.image_index)
    used = [k for k in range(o.n_images) if (keep & (idx == k)).any()]
    P = model.sensor_T_target(fine.x, o.joint_values, o.session, o.target)
    r = model.residuals(fine.x, o).reshape(-1, 2)
    f = 0.5 * (intrinsics.K[0, 0] + intrinsics.K[1, 1])
    per, counts = [], []
    for k in used:
        m = keep & (idx == k)
        bp, px = o.board_points[m], o.pixels[m]
        T, pnp = board_pose(bp, px, intrinsics.K, intrinsics.dist)
        centre = P[k] @ np.r_[bp.mean(axis=0), 1.0]
        rms = _rms(np.linalg.norm(r[m], axis=1))
        angle = (float(_angle_deg((invert(P[k]) @ T)[None, :3, :3])[0]) if T is not None
                 else float("nan"))
        per.append({"image": fo.observations.names[int(data.rows[k])], "rms_px": rms,
                    "pnp_px": float(pnp), "board_mm": rms * float(centre[2]) / f * 1e3,
                    "angle_deg": angle})
        counts.append(int(m.sum()))
    r_fit = _rms(np.linalg.norm(r[keep], axis=1))
    counts = np.array(counts, float)
    pnp = np.array([p["pnp_px"] for p in per], float)
    ok = np.isfinite(pnp)
    r_pnp = (float(np.sqrt(np.sum(counts[ok] * pnp[ok] ** 2) / counts[ok].sum()))
             if ok.any() else float("nan"))
    r_ref = r_fit if refined_px is None else min(float(refined_px), r_fit)
    r_lens = float(np.sqrt(max(r_fit ** 2 - r_ref ** 2, 0.0)))
    r_det = min(r_pnp, r_ref)
    r_robot = float(np.sqrt(max(r_ref ** 2 - r_det ** 2, 0.0)))
    mm_per_px = (float(np.median([p["board_mm"] / max(p["rms_px"], 1e-12) for p in per]))
                 if per else 0.0)
    return {"residual_px": r_fit, "refined_px": r_ref, "detection_px": r_det,
            "lens_px": r_lens, "robot_px": r_robot, "robot_mm": r_robot * mm_per_px,
            "board_mm": float(np.median([p["board_mm"] for p in per])) if per else None,
            "robot_deg": float(np.nanmedian([p["angle_deg"] for p in per])) if per else None,
            "per_image": per}


def measured_budget(fo) -> dict:
    """The budget of a pose or point fit whose kinematics are held: {residual_mm, noise_mm (the
    stated noise's share), robot_mm, board_mm (median per row), robot_deg (poses: median per
    row)}."""
    o, fine = fo.data.observations, fo.fine
    units = o.unit_errors(fo.model.residuals(fine.x, o))
    keep = np.asarray(fine.inliers, bool)
    idx = np.asarray(o.image_index)
    pos = units["position_m"] * 1e3
    per_row = [float(np.mean(pos[keep & (idx == k)])) for k in range(o.n_images)
               if (keep & (idx == k)).any()]
    noise = float(fo.observations.position_std * 1e3 * np.sqrt(3.0))
    r = _rms(pos[keep])
    out = {"residual_mm": r, "noise_mm": noise,
           "robot_mm": float(np.sqrt(max(r ** 2 - noise ** 2, 0.0))),
           "board_mm": float(np.median(per_row)) if per_row else None, "robot_deg": None}
    if "orientation_rad" in units:
        rot = np.degrees(units["orientation_rad"])
        out["robot_deg"] = float(np.median(rot[keep]))
    return out


ROBOT_SIGMAS = 3.0
"""The gate's limit is at least this many times the robot's own error its tolerances predict
(:mod:`pincal.identify.robot_error`): a robot as its tolerances allow raises no alarm."""


def limits(budget: dict, opts) -> tuple[float, float, tuple[str, str]]:
    """(mm, deg, (words, words)): the gate's limits, the larger of ``--max-robot-error-*`` and
    :data:`ROBOT_SIGMAS` x the tolerances' figure (``budget['tolerance']``), and the words
    naming the latter when it is the limit."""
    own = budget.get("tolerance") or {}
    mm, deg = opts.max_robot_error_mm, opts.max_robot_error_deg
    words = ["", ""]
    if own.get("position_mm") and ROBOT_SIGMAS * own["position_mm"] > mm:
        mm = ROBOT_SIGMAS * own["position_mm"]
        words[0] = (f", or {ROBOT_SIGMAS:g}x the {own['position_mm']:.3g} mm the robot's "
                    "tolerances predict")
    if own.get("orientation_deg") and ROBOT_SIGMAS * own["orientation_deg"] > deg:
        deg = ROBOT_SIGMAS * own["orientation_deg"]
        words[1] = (f", or {ROBOT_SIGMAS:g}x the {own['orientation_deg']:.3g} deg the robot's "
                    "tolerances predict")
    return mm, deg, tuple(words)


def judge(budget: dict, diagnosis: list, opts, tool_poses: bool) -> dict:
    """{ok, reasons, remedies} of a hand-eye result (module docstring): ``reasons`` say why it is
    wrong (empty: a right result), ``remedies`` what would remove the parts of its residual
    that the robot or the lens leave."""
    reasons, remedies = [], []
    mm, deg = budget.get("board_mm"), budget.get("robot_deg")
    lim_mm, lim_deg, own = limits(budget, opts)
    if mm is not None and mm > lim_mm:
        reasons.append(f"the tool poses and the measurements disagree by {mm:.1f} mm at the "
                       f"target (median over rows), more than {lim_mm:.3g} mm "
                       f"(--max-robot-error-mm {opts.max_robot_error_mm:g}{own[0]}), which no "
                       "robot's own error reaches: the wrong mount declared, joint readings or "
                       "tool poses that are not these rows', or a target the robot does not "
                       "carry")
    if deg is not None and np.isfinite(deg) and deg > lim_deg:
        reasons.append(f"the target's orientation predicted from the tool poses is "
                       f"{deg:.2f} deg from its measured one (median over rows), more than "
                       f"{lim_deg:.3g} deg (--max-robot-error-deg {opts.max_robot_error_deg:g}"
                       f"{own[1]}): the wrong mount declared, or poses that are not these rows'")
    for d in diagnosis:
        if d.get("kind") in ("run", "repeat"):
            reasons.append(f"the placement is not one over the capture: {d['message']}")
    if reasons:  # a wrong result: its residual is not the robot's nor the lens'
        return {"ok": False, "reasons": reasons, "remedies": []}
    if "robot_px" in budget:
        total = budget["residual_px"] ** 2
        robot = budget["robot_px"] ** 2
        lens = budget["lens_px"] ** 2
        if total > 0 and robot >= 0.25 * total:
            how = ("record the joint readings (joints.csv) beside the images and fit the "
                   "kinematics with the robot's URDF: pincal fit ROBOT.urdf CAPTURES/"
                   if tool_poses else "fit the kinematics too: drop --params placements")
            remedies.append(f"{100 * robot / total:.0f}% of the residual's square "
                            f"({budget['robot_px']:.3g} px, about {budget['robot_mm']:.2g} mm "
                            f"at the board) is the robot's own kinematic error, which a hand-eye "
                            f"fit cannot remove: {how}")
        if total > 0 and lens >= 0.1 * total:
            remedies.append(f"{100 * lens / total:.0f}% of the residual's square "
                            f"({budget['lens_px']:.3g} px) is the given intrinsics' (their "
                            "distortion, say): --refine-intrinsics, or intrinsics/ images")
    elif budget.get("robot_mm", 0.0) > 0.0:
        remedies.append(f"the rows fit to {budget['residual_mm']:.3g} mm, "
                        f"{budget['robot_mm']:.3g} mm of it beyond the stated noise: the robot's "
                        "own kinematic error (or noise stated too small); a joints fit of the "
                        "kinematics removes the robot's part")
    return {"ok": not reasons, "reasons": reasons, "remedies": remedies}
