"""``watch``: follow a capture folder while it is taken, fit as images arrive, say when to stop.

The user's own program (a capture script, a person at a teach pendant, a ROS bag's export)
adds images to CAPTURES/images/ and rows to CAPTURES/joints.csv. Each poll (every
:data:`POLL_S`) the folder's follower (:class:`pincal.observe.follow.Follower`) reads the rows
written so far and detects each new image once, and watch refits from the last solution
(:func:`pincal.pipeline.warm_start`). After each
fit it writes OUT/watch.json: the images, the rows named at once (no board found, a reading the
fit rejects against the others, a row that is not one), the RMS residual, the predicted error
at the task poses against the target (:mod:`pincal.identify.accuracy`), what is still seen
weakly, ``enough``; and, when no image came for :data:`IDLE_S`, the next poses to take
(:func:`pincal.plan.poses.plan`: the task's criterion with a task, else D-optimal; in travel
order). A tree's capture (capture.yaml ``targets``) is followed the same way: every board looked
for in every image, a row per image and target, the task's every pose for each target. The
page (:mod:`pincal.outputs.report.live`) is served on 127.0.0.1 only, from OUT/ only
(:mod:`pincal.outputs.report.serve`). Once the task's expected RMS error (the model's and each
pose's own) is at or below the target, OUT is written as ``fit`` writes it and watch returns 0;
without a task it runs until stopped: Ctrl-C, SIGTERM or SIGHUP write OUT and return 128 + the
signal's number.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..identify.accuracy import PointSpec
from ..inputs.captures import read_yaml
from ..inputs.task import read_task
from ..model.chain import KinematicModel
from ..observe.detection import detections_from
from ..observe.follow import Follower
from ..observe.record import record_of
from ..options import FitOptions, PlanOptions
from ..outputs.folder import check_out_folder
from ..outputs.report.live import write_live_page
from ..outputs.report.serve import PAGE_NAME, serve

POLL_S = 0.2
"""How often the folder is looked at [s]."""
IDLE_S = 1.5
"""The next poses are planned once no row or image has come for this long [s]: planning takes
about a second on a six-axis arm, and an image arriving meanwhile would wait for it."""
DEFAULT_PORT = 8765
RESIDUAL_DRAWN_PX = 12.0
"""The live page draws each corner's residual exaggerated so that the image's RMS residual is
about this long on the page [px], by a factor of 1, 2 or 5 times a power of ten (said beside
the image)."""
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
"""Signals that end watch as Ctrl-C does (OUT written); its exit status is 128 + the signal's
number (130, 143, 129), as a shell reports a process a signal ended."""


class Stopped(Exception):
    """watch was told to stop by a signal (:data:`STOP_SIGNALS`)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _on_signals():
    """Handlers that raise :class:`Stopped` for :data:`STOP_SIGNALS` (in the main thread only;
    elsewhere none are set); returns what to restore."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return {}

    def stop(signum, frame):
        _while_writing(old)  # the first one stops watch
        raise Stopped(signum)

    old = {}
    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            old[sig] = signal.signal(sig, stop)
    return old


def _while_writing(old: dict) -> None:
    """While OUT is written: SIGTERM and SIGHUP ignored (a launcher and its wrapper may both
    send one), Ctrl-C interrupts as Python's own handler does."""
    import signal

    for sig in old:
        signal.signal(sig, signal.default_int_handler if sig == signal.SIGINT
                      else signal.SIG_IGN)


def _restore(old: dict) -> None:
    import signal

    for sig, handler in old.items():
        signal.signal(sig, handler)


def _write_json(obj: dict, path: Path) -> None:
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps(obj, indent=1, default=float))
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ the loop
@dataclass
class WatchOptions:
    task: Path | None = None
    target_mm: float = 0.0
    point: str | None = None
    port: int | None = DEFAULT_PORT
    """None: no page."""
    image_timeout: float = 30.0
    overwrite: bool = False
    max_seconds: float | None = None
    """Stop (as on Ctrl-C) after this long; None: never (tests)."""
    plan_n: int = 10


def watch(urdf: str | Path, captures: str | Path, out: str | Path, wopts: WatchOptions,
          opts: FitOptions | None = None, say=print) -> int:
    """The module docstring's loop; returns the exit status (0 enough, 130 interrupted)."""
    from ..pipeline import check_options, run_fit, warm_start

    opts = opts or FitOptions()
    urdf, root, out = Path(urdf), Path(captures), Path(out)
    if not root.is_dir():
        raise InputError(f"{root}: no such capture folder to watch", culprit=str(root))
    if not (root / "capture.yaml").is_file():
        raise InputError(f"{root}: no capture.yaml (the rig: board, camera, tool frame, "
                         "mount) to start from", culprit=str(root / "capture.yaml"))
    if wopts.task is not None and wopts.target_mm <= 0:
        raise InputError(f"--target-mm must be above 0 mm with --task, not {wopts.target_mm}",
                         culprit="--target-mm")
    spec = PointSpec.parse(wopts.point)
    inputs = [urdf, root] + ([Path(wopts.task)] if wopts.task else [])
    check_out_folder(out, inputs, wopts.overwrite)
    data = read_yaml(root / "capture.yaml")
    tool = data.get("tool_frame")
    tree = None
    if "targets" in data:  # a tree: its chain joins every target's path and the sensor's
        from ..inputs.captures import parse_tree
        from ..pipeline import chain_of, check_tree

        tree, _ = parse_tree(data, root / "capture.yaml")
        kin = chain_of(urdf, tree.targets[0].frame, tree)
        check_tree(kin, tree, root / "capture.yaml")
    elif not tool:
        raise InputError(f"{root / 'capture.yaml'}: no tool_frame", culprit="tool_frame")
    else:
        kin = KinematicModel.from_urdf(urdf, tool)
    task = None if wopts.task is None else read_task(wopts.task, kin)
    follower = Follower(root, kin, wopts.image_timeout)
    check_options("images", follower.mount, opts, root / "capture.yaml")
    out.mkdir(parents=True, exist_ok=True)
    write_live_page(out / PAGE_NAME)
    server = serve(out, wopts.port) if wopts.port is not None else None
    if server is not None:
        say(f"watching {root}: the page is http://127.0.0.1:{server.server_address[1]}/ "
            "(Ctrl-C writes what there is and stops)")
    else:
        say(f"watching {root} (Ctrl-C writes what there is and stops)")
    state = {"fo": None, "report": None, "next": [], "next_note": "", "next_for": -1,
             "history": [], "latest": None, "next_view": None}
    started = time.monotonic()
    status, signalled = 130, None
    restore = _on_signals()
    quiet_since = started
    try:
        _status(out, follower, state, task, wopts, urdf, "waiting for images")
        while True:
            t0 = time.monotonic()
            changed = follower.poll(t0)
            cap = follower.capture()
            n_ok = 0 if cap is None else len(cap.images)
            if changed:
                quiet_since = t0
            if changed and n_ok >= opts.min_images:
                obs = record_of(cap, detections_from(cap, follower.found()))
                fo = state["fo"]
                try:
                    fo = run_fit(kin, obs, opts, start=None if fo is None or
                                 fo.observations.n_rows > len(obs.names)
                                 else warm_start(fo))
                    state["fo"], state["error"], state["new_fit"] = fo, "", True
                except InputError as exc:  # not enough yet (too few boards, one axis ...)
                    state["error"] = str(exc)
                state["latency"] = time.monotonic() - t0
                enough = _status(out, follower, state, task, wopts, urdf, "fitted")
                if enough:
                    say(f"enough: the task's predicted error is at or below "
                        f"{wopts.target_mm:g} mm")
                    status = 0
                    break
            elif changed:
                _status(out, follower, state, task, wopts, urdf,
                        f"{n_ok} images with a board found, {opts.min_images} needed")
            elif (state["fo"] is not None and state["next_for"] != n_ok
                  and t0 - quiet_since >= IDLE_S):
                state["next_for"] = n_ok  # idle: the next poses, for the fit as it stands
                _next_poses(state, follower, urdf, task, wopts, out)
                _status(out, follower, state, task, wopts, urdf, "fitted")
            if wopts.max_seconds is not None and time.monotonic() - started > wopts.max_seconds:
                raise KeyboardInterrupt
            time.sleep(max(POLL_S - (time.monotonic() - t0), 0.0))
    except KeyboardInterrupt:
        status = 130
    except Stopped as stop:
        status, signalled = 128 + stop.signum, stop.signum
    finally:
        if server is not None:
            server.shutdown()
            server.server_close()
    _while_writing(restore)
    try:
        return _finish(out, follower, state, task, wopts, urdf, opts, spec, status, say)
    finally:
        # stopped by a signal, the process ends with its status: a second SIGTERM or SIGHUP
        # (a launcher and its wrapper both sending one) stays ignored until then, rather than
        # ending it by the default action between here and the exit (status -15, not 143)
        if signalled not in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            _restore(restore)


def _finish(out, follower, state, task, wopts, urdf, opts, spec, status, say) -> int:
    """OUT written as fit writes it, from the last fit; the last state and its page."""
    from ..outputs.fit_files import write_outputs

    if state["fo"] is not None:
        report = _report(state, urdf, task, spec, opts)
        write_outputs(state["fo"], opts, urdf, out, report=report)
        say(f"wrote {out} as fit does ({report['model_file']}, report.json, ...)")
    # the last state and its page stay beside what the fit wrote
    write_live_page(out / PAGE_NAME)
    _status(out, follower, state, task, wopts, urdf, "done" if status == 0 else "stopped")
    return status


def _report(state, urdf, task, spec, opts):
    from ..outputs.report.build import build_report

    return build_report(state["fo"], opts, urdf, task, spec)


def _status(out: Path, follower: Follower, state: dict, task, wopts: WatchOptions, urdf,
            what: str) -> bool:
    """watch.json now; returns ``enough``."""
    from ..outputs.report.accuracy import accuracy_at
    from ..outputs.report.build import errors_by_row

    fo = state.get("fo")
    spec = PointSpec.parse(wopts.point)
    w = {"robot": str(urdf), "captures": str(follower.root), "images": len(follower.order),
         "used": 0, "rejected": follower.named(), "rms_px": None,
         "predicted": {"task_rms_mm": None, "task_max_mm": None,
                       "goal_mm": wopts.target_mm if task is not None else None},
         "enough": False, "next_poses": state.get("next", []),
         "next_note": state.get("next_note", ""), "updated": time.time(), "state": what,
         "per_image": [], "weak": [], "error": state.get("error", "")}
    if fo is not None:
        data, fine = fo.data, fo.fine
        totals, rows = errors_by_row(fo.model, fine.x, data, keep=fine.inliers)
        w["rms_px"] = totals["px"]["rms"]
        k_of = {fo.observations.names[int(i)]: k for k, i in enumerate(data.rows)}
        tree = fo.observations.tree
        if tree is not None:  # a tree's image: its rows IMAGE@TARGET, the first one seen
            k_all = {}
            for nm, k in k_of.items():
                k_all.setdefault(nm.rsplit("@", 1)[0], []).append(k)
            k_of = {nm: ks[0] for nm, ks in k_all.items()}
        used = 0
        for name in follower.order:
            r = follower.rows[name]
            if r.reason:
                continue
            if name not in k_of:
                if r.corners is None:
                    status = "waiting for its image"
                else:
                    rec = next((d for d in fo.observations.images
                                if d.image.rsplit("@", 1)[0] == name), None)
                    status = "no board found" + (f" ({rec.reason})" if rec and rec.reason
                                                 else "")
                    w["rejected"].append({"image": name, "reason": status})
                w["per_image"].append({"image": name, "rms_px": None, "status": status})
                continue
            k = k_of[name]
            rej = fine.rejected_images.get(k)
            if tree is not None:  # rejected when every row of it is
                ks = k_all[name]
                rej = (max(fine.rejected_images[j] for j in ks)
                       if all(j in fine.rejected_images for j in ks) else None)
            if rej is not None:
                why = (f"rejected by the fit: RMS {rej:.2f} px, far above the others (a "
                       "wrong joint reading, or the robot moved during the shot)")
                w["rejected"].append({"image": name, "reason": why})
                status = "rejected"
            else:
                used += 1
                status = "used"
            ks = k_all[name] if tree is not None else [k]
            rms = float(np.sqrt(np.mean(np.square(rows["rms_px"][ks]))))
            w["per_image"].append({"image": name, "rms_px": rms, "status": status,
                                   **({"targets": [fo.observations.names[int(data.rows[j])]
                                                   .rsplit("@", 1)[1] for j in ks]}
                                      if tree is not None else {})})
        w["used"] = used
        w["weak"] = [e for e in fine.identifiability.explanations.values()
                     if "too weakly" in e]
        if task is not None:
            Q_t, tgt = task[1], None
            if tree is not None:  # every task pose for each target
                T = len(tree.targets)
                Q_t, tgt = np.repeat(Q_t, T, axis=0), np.tile(np.arange(T), len(task[1]))
            acc = accuracy_at(fo, Q_t, spec, tgt).summary()
            expected = acc.get("expected_rms_mm", acc["tool_rms_mm"])
            w["predicted"].update(task_rms_mm=acc["tool_rms_mm"],
                                  task_max_mm=acc["tool_max_mm"], task_expected_mm=expected)
            w["unseen"] = acc["unseen"]
            # enough: the error the task poses will show (the model's and each pose's own) at
            # the target, and nothing the task needs unseen
            below = expected <= wopts.target_mm
            w["enough"] = below and not acc["unseen"]
            if w["enough"]:
                w["enough_text"] = (f"the task's expected RMS tool error "
                                    f"{expected:.4g} mm is at or below the target "
                                    f"{wopts.target_mm:g} mm with {used} images: stop here")
            elif below:
                w["state"] = (f"{what}; not yet enough: the captures do not see "
                              f"{', '.join(u['parameter'] for u in acc['unseen'][:6])}"
                              + (" ..." if len(acc["unseen"]) > 6 else "")
                              + ", which move the task's point (take poses that move them)")
            w["weak"] += [f"not seen at the task poses: {u['parameter']} (up to "
                          f"{u['largest_mm_per_unit']:.3g} {u['unit']}): {u['why']}"
                          for u in acc["unseen"]]
        else:
            acc = accuracy_at(fo, data.observations.joint_values, spec,
                              data.observations.target).summary()
            w["accuracy_text"] = (f"no task given; over the captured poses, "
                                  f"{acc['point']}: {acc['tool_rms_mm']:.4g} mm RMS")
            w["captured_rms_mm"] = acc["tool_rms_mm"]
        w["latency_s"] = state.get("latency")
        w["weak_bars"] = weak_bars(fine.identifiability)
        if state.pop("new_fit", False):
            state["history"].append({"images": used, "rms_px": w["rms_px"],
                                     "mm": w["predicted"]["task_rms_mm"] if task is not None
                                     else w.get("captured_rms_mm")})
            state["latest"] = _latest(out, follower, fo, state.get("latest")) or \
                state.get("latest")
    w["history"] = state.get("history", [])
    w["latest"] = state.get("latest")
    w["next_view"] = state.get("next_view")
    w["next_sketch"] = state.get("next_sketch")
    _write_json(w, out / "watch.json")
    return bool(w["enough"])


def weak_bars(ident) -> list[dict]:
    """What is seen weakly, for the page's bars: [{parameter, std, worth, unit, ratio}], each
    weak parameter's predicted std beside the std below which it would be worth estimating
    (ratio: the one over the other), the weakest first."""
    out = [{"parameter": name, **v, "ratio": v["std"] / v["worth"] if v["worth"] else None}
           for name, v in ident.weak_std.items()]
    return sorted(out, key=lambda b: -(b["ratio"] or 0.0))


def next_sketch(fo, Q_next: np.ndarray) -> dict:
    """The calibrated arm at the next poses and at the captured pose nearest the first of
    them, and the sensor, in the root frame [mm], for the page's two views of them (front x-z,
    top x-y): {"chains": [{"pose", "next", "points" [[x, y, z] ...]}], "sensor": [x, y, z] or
    None (it rides on the robot)}."""
    from ..model.geometry import invert
    from ..outputs.report.view3d import chain_lines

    cal, S, _, _ = fo.model.state(fo.fine.x)
    Q = fo.data.observations.joint_values
    near = int(np.argmin(np.linalg.norm(Q - Q_next[0], axis=1)))
    tree = fo.observations.tree
    carried = tree.carried if tree is not None else fo.observations.mount == "eye-in-hand"
    chains = []
    for k, q in [(-1, Q[near])] + list(enumerate(Q_next)):
        for P in chain_lines(cal, q):
            chains.append({"pose": "captured" if k < 0 else f"next {k + 1}", "next": k,
                           "points": np.round(P * 1e3, 1).tolist()})
    sensor = None if carried else np.round(invert(S)[:3, 3] * 1e3, 1).tolist()
    return {"chains": chains, "sensor": sensor}


def _exaggeration(rms_drawn: float) -> float:
    """The factor (1, 2 or 5 times a power of ten, at least 1) that draws a residual of
    ``rms_drawn`` page px about :data:`RESIDUAL_DRAWN_PX` long."""
    if not rms_drawn > 0:
        return 1.0
    want = RESIDUAL_DRAWN_PX / rms_drawn
    p = 10.0 ** np.floor(np.log10(want))
    return float(max(1.0, max(m * p for m in (1, 2, 5) if m * p <= want)))


def _latest(out: Path, follower: Follower, fo, before: dict | None) -> dict | None:
    """The last image the fit used, small (OUT/latest.jpg), with its corners and residuals
    [px] (predicted minus detected) for the page; None when it has none."""
    from ..vision.thumbnail import write_thumbnail

    data = fo.data
    obs = data.observations
    if not getattr(obs, "in_pixels", False) or not len(data.rows):
        return None
    names = [fo.observations.names[int(i)] for i in data.rows]
    k = len(names) - 1
    image = names[k].rsplit("@", 1)[0] if fo.observations.tree is not None else names[k]
    ks = [j for j, nm in enumerate(names) if nm.rsplit("@", 1)[0] == image] or [k]
    r = fo.model.residuals(fo.fine.x, obs).reshape(-1, 2)
    at = np.isin(np.asarray(obs.image_index), ks)
    uv, d = np.asarray(obs.pixels)[at], r[at]
    box = None
    if len(uv):  # the board and a margin of a third of its size about it
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        m = 0.35 * (hi - lo).max() + 20.0
        box = (lo[0] - m, lo[1] - m, hi[0] + m, hi[1] + m)
    small = write_thumbnail(follower.root / "images" / image, out / "latest.jpg", box=box)
    if small is None:
        return None
    rms = float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))) if len(d) else 0.0
    return {"image": image, "src": "latest.jpg", "width": small[0], "height": small[1],
            "scale": small[2], "origin": [small[3], small[4]],
            "exaggeration": _exaggeration(rms * small[2]),
            "version": (before or {}).get("version", 0) + 1,
            "rms_px": rms if len(d) else None,
            "corners": np.round(np.column_stack([uv, d]), 4).tolist()}


def _next_poses(state: dict, follower: Follower, urdf: Path, task, wopts: WatchOptions,
                out: Path) -> None:
    """The next poses to take, by plan on the calibration as it stands (the task's criterion
    with a task, else D-optimal), without the robot's collision geometry."""
    from ..model.calibration import Calibration
    from ..plan.poses import plan

    try:
        report = _report(state, urdf, task, PointSpec.parse(wopts.point), FitOptions())
        opts = PlanOptions(n=wopts.plan_n, candidates=500,
                           target_mm=wopts.target_mm if task is not None else 0.0)
        csv_path = out / "next.csv"
        s = plan(urdf, follower.root / "capture.yaml", Calibration(report, "the watch's fit"),
                 csv_path, opts, existing=follower.root / "joints.csv", collisions=False,
                 task=wopts.task, point=wopts.point)
        with csv_path.open() as fh:
            rows = list(csv.DictReader(fh))
        names = list(follower.kin.joint_names)
        state["next"] = [{"image": r["image"], "joints": {n: float(r[n]) for n in names},
                          "predicted_mm": float(r["predicted_mm"]) if "predicted_mm" in r
                          else None} for r in rows]
        if state["next"] and state.get("fo") is not None:
            from ..outputs.report.view3d import next_poses_figure, write_view3d

            Q = np.array([[p["joints"][n] for n in names] for p in state["next"]])
            write_view3d(state["fo"], report, out / "next3d.html",
                         figure=next_poses_figure(state["fo"], report, Q))
            state["next_view"] = f"next3d.html?v={len(follower.order)}"
            state["next_sketch"] = next_sketch(state["fo"], Q)
        t = s.get("task") or {}
        state["next_note"] = ("in the order to take them (short joint travel); "
                              + (s.get("safety_note") or "not checked against the robot's "
                                 "collision geometry: run pincal plan with --srdf for that")
                              + (f"; {t['why_not']}" if t.get("why_not") else ""))
    except InputError as exc:
        state["next"], state["next_note"] = [], f"no next poses: {exc}"
