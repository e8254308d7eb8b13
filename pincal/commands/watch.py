"""``watch``: follow a capture folder while it is taken, fit as images arrive, say when to stop.

The user's own program (a capture script, a person at a teach pendant, a ROS bag's export)
adds images to CAPTURES/images/ and rows to CAPTURES/joints.csv. Each poll (every
:data:`POLL_S`) reads the rows written so far (whole lines only), detects each new image once
(when it decodes; a row whose image has not arrived after ``image_timeout`` is named and
skipped), and refits from the last solution (:func:`pincal.pipeline.warm_start`). After each
fit it writes OUT/watch.json: the images, the rows named at once (no board found, a reading the
fit rejects against the others, a row that is not one), the RMS residual, the predicted error
at the task poses against the target (:mod:`pincal.identify.accuracy`), what is still seen
weakly, ``enough``; and, when no image came in the last poll, the next poses to take
(:func:`pincal.plan.poses.plan`: the task's criterion with a task, else D-optimal; in travel
order). A tree's capture (capture.yaml ``targets``) is followed the same way: every board looked
for in every image, a row per image and target, the task's every pose for each target. The
page (:mod:`pincal.outputs.report.live`) is served on 127.0.0.1 only, from OUT/
only. Once the task's predicted RMS tool_mm is at or below the target, OUT is written as
``fit`` writes it and watch returns 0; without a task it runs until interrupted (Ctrl-C: OUT
written, 130).
"""

from __future__ import annotations

import csv
import io
import json
import os
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..errors import CaptureError, InputError
from ..identify.accuracy import PointSpec
from ..inputs.captures import Capture, parse_board, parse_camera, read_yaml
from ..inputs.csvfiles import DECIMAL_COMMA, separator
from ..inputs.task import read_task
from ..model.chain import KinematicModel
from ..observe.detection import detections_from, find_corners
from ..observe.record import record_of
from ..options import FitOptions, PlanOptions
from ..outputs.folder import check_out_folder
from ..outputs.report.live import write_live_page

POLL_S = 0.2
"""How often the folder is looked at [s]."""
DEFAULT_PORT = 8765


# ------------------------------------------------------------------------------ the folder
@dataclass
class Row:
    name: str
    q: np.ndarray | None
    """Chain joint values (n,), None for a row that is not one (``reason`` says why)."""
    seen: float
    """When the row was first read (time.monotonic)."""
    reason: str = ""
    corners: object = None
    """Detection's Corners once the image is read."""


@dataclass
class Follower:
    """A capture folder as it grows: its rig (capture.yaml, read at the start), the rows of
    joints.csv so far and the corners of the images that arrived."""

    root: Path
    kin: KinematicModel
    image_timeout: float = 30.0
    rows: dict = field(default_factory=dict)
    order: list = field(default_factory=list)
    intrinsics: dict = field(default_factory=dict)
    """{path: Corners} of intrinsics/ images, found at the start."""

    def __post_init__(self):
        ypath = self.root / "capture.yaml"
        data = read_yaml(ypath)
        if data.get("observations", "images") != "images" or "recording" in data:
            raise InputError(f"{ypath}: watch follows a folder of images and joints.csv",
                             culprit=str(ypath))
        self.tree, self.boards = None, ()
        if "targets" in data:  # a tree: every board looked for in every image
            from ..inputs.captures import parse_tree

            self.tree, self.boards = parse_tree(data, ypath)
            self.board = self.boards[0]
            self.tool_frame = self.tree.targets[0].frame
            self.mount = "tree"
        else:
            self.board = parse_board(data.get("board"), ypath)
            self.tool_frame = data.get("tool_frame")
            self.mount = data.get("mount", "eye-to-hand")
        self.camera = parse_camera(data.get("camera"), ypath)
        search = self.boards if self.tree is not None else self.board
        self.header_idx = None
        intr = sorted(p.name for p in (self.root / "intrinsics").glob("*")
                      if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif"))
        if intr:
            self.intrinsics = find_corners([self.root / "intrinsics" / n for n in intr], search)
        self.search = search

    # -------------------------------------------------------------- joints.csv so far
    def _read_rows(self) -> list[list[str]]:
        path = self.root / "joints.csv"
        if not path.is_file():
            return []
        text = path.read_bytes().decode("utf-8-sig", errors="replace")
        text = text[:text.rfind("\n") + 1]  # whole lines only: the last may be half written
        if not text.strip():
            return []
        sep = separator(text)
        rows = list(csv.reader(io.StringIO(text, newline=""), delimiter=sep))
        if sep == ";":
            rows = [[c.replace(",", ".") if DECIMAL_COMMA.match(c) else c for c in r]
                    for r in rows]
        return rows

    def poll(self, now: float) -> list[str]:
        """New rows read, images detected; returns the names whose state changed."""
        rows = self._read_rows()
        if not rows:
            return []
        header = [h.strip() for h in rows[0]]
        if self.header_idx is None:
            where = self.root / "joints.csv"
            if not header or header[0] != "image":
                raise CaptureError(str(where), "the header must start with 'image'", line=1)
            self.header_idx = self.kin.column_indices(header[1:], f"{where} header")
            self.header = header
        changed = []
        for lineno, cells in enumerate(rows[1:], start=2):
            if not cells or not any(c.strip() for c in cells):
                continue
            name = cells[0].strip()
            if name in self.rows:
                continue
            row = Row(name, None, now)
            try:
                if len(cells) != len(self.header):
                    raise ValueError(f"{len(cells)} cells, expected {len(self.header)}")
                vals = np.array([float(c) for c in cells[1:]], float)
                if not np.all(np.isfinite(vals)):
                    raise ValueError("a reading that is not finite")
                q = vals[self.header_idx]
                lo, hi = self.kin.limits()
                if np.any(q < lo - 1e-3) or np.any(q > hi + 1e-3):
                    raise ValueError("a reading outside the joint limits")
                row.q = q
            except ValueError as exc:
                row.reason = f"joints.csv line {lineno}: {exc}"
            self.rows[name] = row
            self.order.append(name)
            changed.append(name)
        import cv2

        for name in self.order:
            row = self.rows[name]
            if row.corners is not None or row.reason:
                continue
            path = self.root / "images" / name
            gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if path.is_file() else None
            if gray is None:
                if now - row.seen > self.image_timeout:
                    row.reason = (f"its image has not arrived (or does not decode) after "
                                  f"{self.image_timeout:g} s")
                    changed.append(name)
                continue
            row.corners = find_corners([path], self.search, workers=1)[path]
            changed.append(name)
        return changed

    def capture(self) -> Capture | None:
        """The capture of the rows whose images arrived and were read (None: none yet)."""
        done = [n for n in self.order if self.rows[n].corners is not None]
        if not done:
            return None
        Q = np.array([self.rows[n].q for n in done])
        intr = tuple(sorted(p.name for p in self.intrinsics))
        return Capture(self.root, self.board, self.camera, self.tool_frame, self.mount,
                       tuple(self.kin.joint_names), tuple(done), Q, intr, tree=self.tree,
                       boards=tuple(self.boards))

    def found(self) -> dict:
        cap = self.capture()
        out = {cap.image_path(n): self.rows[n].corners for n in cap.images}
        out.update(self.intrinsics)
        return out

    def named(self) -> list[dict]:
        return [{"image": n, "reason": self.rows[n].reason} for n in self.order
                if self.rows[n].reason]


# ------------------------------------------------------------------------------ the page
class _Handler(SimpleHTTPRequestHandler):
    """Files of one folder (OUT/), nothing else: no listing, no path out of it."""

    def list_directory(self, path):
        self.send_error(404, "no listing")
        return None

    def translate_path(self, path):
        p = super().translate_path(path)
        root = os.path.realpath(self.directory)
        real = os.path.realpath(p)
        return real if real == root or real.startswith(root + os.sep) else os.path.join(
            root, "__outside__")

    def log_message(self, *args):  # quiet: the terminal shows the fit
        pass


def serve(out: Path, port: int) -> ThreadingHTTPServer:
    """The page's server on 127.0.0.1:port, serving OUT/ only, in a daemon thread; a port in
    use is bad input."""
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port),
                                     partial(_Handler, directory=str(out)))
    except OSError as exc:
        raise InputError(f"--port {port}: cannot serve the page on 127.0.0.1:{port} ({exc}); "
                         "choose another --port, or --no-page", culprit="--port") from None
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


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
    from ..pipeline import check_options, run_fit, warm_start, write_outputs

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
    write_live_page(out / "watch.html")
    server = serve(out, wopts.port) if wopts.port is not None else None
    if server is not None:
        say(f"watching {root}: the page is http://127.0.0.1:{server.server_address[1]}/"
            "watch.html (Ctrl-C writes what there is and stops)")
    else:
        say(f"watching {root} (Ctrl-C writes what there is and stops)")
    state = {"fo": None, "report": None, "next": [], "next_note": "", "next_for": -1}
    started = time.monotonic()
    status = 130
    try:
        _status(out, follower, state, task, wopts, urdf, "waiting for images")
        while True:
            t0 = time.monotonic()
            changed = follower.poll(t0)
            cap = follower.capture()
            n_ok = 0 if cap is None else len(cap.images)
            if changed and n_ok >= opts.min_images:
                obs = record_of(cap, detections_from(cap, follower.found()))
                fo = state["fo"]
                try:
                    fo = run_fit(kin, obs, opts, start=None if fo is None or
                                 fo.observations.n_rows > len(obs.names)
                                 else warm_start(fo))
                    state["fo"], state["error"] = fo, ""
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
            elif state["fo"] is not None and state["next_for"] != n_ok:
                state["next_for"] = n_ok  # idle: the next poses, for the fit as it stands
                _next_poses(state, follower, urdf, task, wopts, out)
                _status(out, follower, state, task, wopts, urdf, "fitted")
            if wopts.max_seconds is not None and time.monotonic() - started > wopts.max_seconds:
                raise KeyboardInterrupt
            time.sleep(max(POLL_S - (time.monotonic() - t0), 0.0))
    except KeyboardInterrupt:
        status = 130
    finally:
        if server is not None:
            server.shutdown()
            server.server_close()
    if state["fo"] is not None:
        report = _report(state, urdf, task, spec, opts)
        write_outputs(state["fo"], opts, urdf, out, report=report)
        say(f"wrote {out} as fit does ({report['model_file']}, report.json, ...)")
    # the last state and its page stay beside what the fit wrote
    write_live_page(out / "watch.html")
    _status(out, follower, state, task, wopts, urdf, "done" if status == 0 else "stopped")
    return status


def _report(state, urdf, task, spec, opts):
    from ..outputs.report.build import build_report

    return build_report(state["fo"], opts, urdf, task, spec)


def _status(out: Path, follower: Follower, state: dict, task, wopts: WatchOptions, urdf,
            what: str) -> bool:
    """watch.json now; returns ``enough``."""
    from ..outputs.report.build import accuracy_at, errors_by_row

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
            w["predicted"].update(task_rms_mm=acc["tool_rms_mm"],
                                  task_max_mm=acc["tool_max_mm"])
            w["unseen"] = acc["unseen"]
            # enough: the predicted error at the target, and nothing the task needs unseen
            below = acc["tool_rms_mm"] <= wopts.target_mm
            w["enough"] = below and not acc["unseen"]
            if w["enough"]:
                w["enough_text"] = (f"the task's predicted RMS tool error "
                                    f"{acc['tool_rms_mm']:.4g} mm is at or below the target "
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
        w["latency_s"] = state.get("latency")
    _write_json(w, out / "watch.json")
    return bool(w["enough"])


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
        t = s.get("task") or {}
        state["next_note"] = ("in the order to take them (short joint travel); "
                              + (s.get("safety_note") or "not checked against the robot's "
                                 "collision geometry: run pincal plan with --srdf for that")
                              + (f"; {t['why_not']}" if t.get("why_not") else ""))
    except InputError as exc:
        state["next"], state["next_note"] = [], f"no next poses: {exc}"
