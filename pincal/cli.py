"""The command line: the parser and the commands' printing (``simulate``'s flags and command:
:mod:`pincal.commands.simulate`); nothing below it exits.

Exit status: 0 on success, 2 on bad input (a one-line message naming the file, line, joint or
frame at fault, no traceback), 1 on an internal failure.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from .commands.simulate import add_simulation_flags, simulation_options  # noqa: F401
from .commands.simulate import cmd_simulate as simulate_command
from .errors import InputError, PincalError
from .inputs.description import robot_description
from .options import FitOptions, PlanOptions, flag_of
from .outputs.report.summary import table
from .version import __version__


def _dh_rows(table) -> list[list]:
    rows = []
    for r in table.rows():
        rows.append([r["row"], np.degrees(r["theta"]), r["d"] * 1e3, r["a"] * 1e3,
                     np.degrees(r["alpha"])])
    return rows


# ------------------------------------------------------------------------------------- info
def cmd_info(args) -> int:
    from .model.chain import KinematicModel
    from .model.dh import dh_table

    urdf = Path(args.urdf)
    tool = args.tool_frame or KinematicModel.default_tool_frame(urdf)
    kin = KinematicModel.from_urdf(urdf, tool)
    print(f"{urdf}: chain from the root to '{tool}'"
          + ("" if args.tool_frame else " (guessed; choose with --tool-frame)"))
    lo, hi = kin.limits()
    # revolute limits in degrees, prismatic ones in millimetres
    scale = [(1e3, "mm") if c.kind == "prismatic" else (180.0 / np.pi, "deg") for c in kin.chain]
    print(table(["joint", "type", "lower", "upper", "unit"],
                [[c.name, c.kind, l_ * k, h_ * k, u]
                 for c, l_, h_, (k, u) in zip(kin.chain, lo, hi, scale, strict=True)], "{:.1f}"))
    for name, (primary, k, o) in kin.mimics.items():
        print(f"{name}: mimics {primary} (q = {k:g} q_{primary} + {o:g} rad or m): it moves "
              "with it and has no column of its own; its placement is calibrated like any "
              "joint's")
    for conv in ("classic", "modified"):
        t = dh_table(kin, conv)
        print(f"\n{conv} D-H at the zero pose (theta, alpha [deg]; d, a [mm]):")
        print(table(["row", "theta", "d", "a", "alpha"], _dh_rows(t), "{:.3f}"))
    print(f"\nframes: {', '.join(f for f in kin.frame_names if f != 'universe')}")
    return 0


# ------------------------------------------------------------------------------------- progress
class _Bar:
    def __init__(self, total: int, desc: str):
        from tqdm import tqdm

        unit = "stage" if desc == "fitting" else "img"
        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr)

    def update(self, n: int = 1):
        self._bar.update(n)

    def close(self):
        self._bar.close()


def progress_factory():
    """Progress bars on a terminal, nothing when stderr is piped or in CI."""
    return _Bar if sys.stderr.isatty() else None


# ------------------------------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    """``simulate`` (:mod:`pincal.commands.simulate`), with progress bars on a terminal."""
    return simulate_command(args, progress_factory())


# ------------------------------------------------------------------------------------- fit
def add_option_flags(sp, cls, skip=()) -> None:
    """One flag per field of an options dataclass (pincal.options), from its metadata."""
    for f in fields(cls):
        flag = flag_of(f)
        if flag is None or f.name in skip:
            continue
        help_ = f.metadata["help"].replace("%", "%%")
        choices = f.metadata["choices"]
        if isinstance(f.default, tuple):  # a list of names
            sp.add_argument(flag, dest=f.name, nargs="+", default=f.default, metavar="NAME",
                            help=help_)
        elif isinstance(f.default, bool):
            if choices:  # a bool chosen by name: the first choice is True
                sp.add_argument(flag, dest=f.name, choices=choices,
                                default=choices[0] if f.default else choices[1],
                                help=f"{help_} (default {choices[0 if f.default else 1]})")
            else:
                sp.add_argument(flag, dest=f.name, action="store_false" if f.default
                                else "store_true", help=help_)
        else:
            sp.add_argument(flag, dest=f.name, type=f.metadata["kind"], default=f.default,
                            choices=choices, help=f"{help_} (default {f.default})")


def options_from(args, cls):
    """The options dataclass from parsed flags (fields without a flag keep their default)."""
    values = {}
    for f in fields(cls):
        if not hasattr(args, f.name) or flag_of(f) is None:
            continue
        v = getattr(args, f.name)
        if isinstance(f.default, bool) and f.metadata["choices"]:
            v = v == f.metadata["choices"][0]
        if isinstance(f.default, tuple):
            v = tuple(v)
        values[f.name] = v
    return cls(**values)


def cmd_fit(args) -> int:
    from contextlib import nullcontext

    from .inputs.captures import read_capture
    from .outputs.folder import check_out_folder

    folders = ([args.captures] if isinstance(args.captures, str)
               else list(args.captures or []))
    if folders and args.observations:
        raise InputError(f"--observations reruns a fit without its capture folders: drop "
                         f"{folders[0]}", culprit=folders[0])
    # OUT refused (an input, full, or not writable) before anything is read
    inputs = [Path(p) for p in (args.urdf, *folders, args.observations, args.validate) if p]
    check_out_folder(Path(args.out), inputs, args.overwrite)
    if len(set(Path(f).resolve() for f in folders)) < len(folders):
        raise InputError("a capture folder is given twice", culprit=folders[0])
    # the capture folders read (and refused, if bad) before the solver's libraries load, and
    # their joint names checked against the URDF's
    sessions = [read_capture(f) for f in folders]
    for c in sessions:
        if c.recording is None:
            _check_joint_names(args.urdf, c)
    captures = sessions[0] if len(sessions) == 1 else None
    from .outputs.report.painter import Painter

    # the PNG figures' drawing processes (--png) start before the solver's libraries load:
    # their matplotlib import runs beside this one's and beside the fit; then the image
    # search, whose workers decode and search while the solver's libraries import
    with Painter(processes=min(2, os.cpu_count() or 1) if args.png else 0) as painter:
        from .observe.detection import capture_search

        search = capture_search(captures) if captures is not None else None
        with search or nullcontext():
            from .commands.fit import fit
            from .outputs.report.summary import fit_summary

            out = Path(args.out)
            rep = fit(args.urdf, captures or sessions or None, out,
                      options_from(args, FitOptions),
                      progress_factory(), observations=args.observations,
                      validate=args.validate, overwrite=args.overwrite,
                      painter=painter if args.png else None, png=args.png, search=search,
                      task=args.task, point=args.point)
    print(fit_summary(rep, out))
    return _verdict_status(rep, out)


def _check_joint_names(urdf: str, capture) -> None:
    """A joints.csv (poses.csv, points.csv) column that names a fixed joint of the URDF is
    refused here, before the image search and the solver's libraries start; one that names no
    joint of it at all (a temperature, a timestamp) is ignored (the fit warns), and a chain
    joint left without a column by a misspelling is named when the chain is built."""
    from .errors import JointNameError, MissingColumnError
    from .inputs.description import all_joints, chain_joints, movable_joints

    known, every = movable_joints(urdf), all_joints(urdf)
    if known is None or every is None:
        return
    header = list(capture.joint_header)
    for name in getattr(capture, "held_joints", ()):
        if name not in known:
            raise JointNameError(name, known, f"{capture.yaml_path} held_joints",
                                 of=Path(urdf).name)
    for name in header:
        if name not in known and name in every:
            raise JointNameError(name, known, capture.joint_source, of=Path(urdf).name)
    unknown = [n for n in header if n not in every]
    chain = None if capture.tree is not None else chain_joints(urdf, capture.tool_frame)
    missing = [j for j in chain or () if j not in header]
    if unknown and missing:  # a misspelling, most likely: said before any image is decoded
        many = len(unknown) > 1
        where = (f"{capture.joint_source} (its column{'s' if many else ''} "
                 f"{', '.join(repr(u) for u in unknown)} name{'' if many else 's'} no joint "
                 f"of {Path(urdf).name})")
        raise MissingColumnError(missing, chain, where,
                                 f"the chain to '{capture.tool_frame}'")


def _verdict_status(rep: dict, out: Path) -> int:
    """0, or 3 with the failed gates on stderr."""
    if rep["verdict"]["ok"]:
        return 0
    print(f"pincal: the fit failed a quality gate; its model is {out / 'suspect.urdf'}, not "
          "calibrated.urdf:", file=sys.stderr)
    for r in rep["verdict"]["reasons"]:
        print(f"  {r}", file=sys.stderr)
    return 3


def cmd_evaluate(args) -> int:
    import json

    from .commands.evaluate import evaluate
    from .outputs.report.summary import evaluate_summary

    ev = evaluate(args.urdf, args.captures, args.calibration, progress_factory(),
                  reregister=args.reregister)
    print(evaluate_summary(ev, args.verbose))
    if args.output:
        Path(args.output).write_text(json.dumps(ev, indent=1))
        print(f"wrote {args.output}")
    verdict = ev.get("verdict") or {"ok": True}
    nominal = ev.get("against_nominal") or {"ok": True}
    if nominal.get("reason") and nominal["ok"]:  # the terms alone worse: said, not a failure
        print(f"pincal: warning: {nominal['reason']}", file=sys.stderr)
    if not verdict["ok"] or not nominal["ok"]:
        for v in (verdict, nominal):
            if not v["ok"]:
                print(f"pincal: {v['reason']}", file=sys.stderr)
        return 3
    return 0


# ------------------------------------------------------------------------------------ predict
def cmd_predict(args) -> int:
    from .commands.predict import predict, write_predicted
    from .outputs.report.summary import task_lines

    out = Path(args.out)
    for p in (args.task, args.calibration, args.urdf):
        if out.resolve() == Path(p).resolve():
            raise InputError(f"{out}: would overwrite the input {p}; choose another -o",
                             culprit=str(out))
    notes: list = []
    ids, Q, acc, names = predict(args.urdf, args.task, args.calibration, args.point, notes)
    for note in notes:
        print(f"note: {note}")
    write_predicted(out, ids, names, Q, acc)
    print("\n".join(task_lines(acc.summary(), "the task poses")))
    print(f"wrote {out}: {len(ids)} task poses, per pose tool_mm, tool_p95_mm, rot_deg, "
          "target_px and what the captures cannot see there")
    return 0


# ------------------------------------------------------------------------------------ watch
def cmd_watch(args) -> int:
    from .commands.watch import WatchOptions, watch

    wopts = WatchOptions(task=Path(args.task) if args.task else None,
                         target_mm=args.target_mm, point=args.point,
                         port=None if args.no_page else args.port,
                         image_timeout=args.image_timeout, overwrite=args.overwrite)
    if args.image_timeout <= 0:
        raise InputError(f"--image-timeout must be above 0 s, not {args.image_timeout}",
                         culprit="--image-timeout")
    if args.task is None and args.target_mm:
        raise InputError("--target-mm needs --task task.csv (the poses it is the error at)",
                         culprit="--target-mm")
    return watch(args.urdf, args.captures, args.out, wopts, options_from(args, FitOptions))


# ------------------------------------------------------------------------------------ check
def cmd_check(args) -> int:
    from .outputs.folder import check_out_folder

    if args.captures is None:
        raise InputError("check needs ROBOT.urdf NEW/ (or --hand-eye NEW/)", culprit="NEW/")
    from .commands.check import check
    from .outputs.report.summary import check_summary

    if args.out:  # refused before any image is decoded
        check_out_folder(Path(args.out), [Path(args.urdf), Path(args.captures),
                                          Path(args.calibration)], overwrite=True)
    result = check(args.urdf, args.captures, args.calibration, args.out, progress_factory())
    print(check_summary(result, args.out))
    return 3 if result["verdict"] == "changed" else 0


# ------------------------------------------------------------------------------------- plan
def cmd_correct(args) -> int:
    """targets.csv -> commanded.csv (:func:`pincal.commands.correct.correct`)."""
    from .commands.correct import correct

    print(correct(args.urdf, args.targets, args.calibration, args.out))
    return 0


def cmd_plan(args) -> int:
    from .plan.poses import plan

    opts = options_from(args, PlanOptions)
    s = plan(args.urdf, args.capture, args.calibration, args.out, opts, existing=args.existing,
             srdf=args.srdf, package_paths=args.package_path,
             collisions=not args.no_collision_check, task=args.task, point=args.point)
    print(f"the URDF given is the {s['urdf']} one of the calibration")
    if s["safety"] is None:
        print(s.get("safety_note") or "collision checks left out (--no-collision-check): check "
              "every pose by hand")
    else:
        sf = s["safety"]
        print(f"runnable poses only: joint limits, self-collision ({sf['self_pairs']} pairs"
              f"{', SRDF ' + sf['srdf'] if sf['srdf'] else ', adjacent links allowed'}), the "
              f"work cell ({len(sf['obstacles'])} obstacles, clearance "
              f"{sf['clearance_m'] * 1e3:g} mm), the board unhidden and at least "
              f"{opts.min_square_px:g} px a square")
    turned = ", ".join(f"{v} {k}" for k, v in s["rejected"].items() if v)
    print(f"candidates turned down: {turned or 'none'}")
    print(f"planned {s['n']} poses ({s['strategy']}, from {s['candidates']} candidates where the "
          f"board is seen well; {s['existing']} poses already captured; {s['n_free']} "
          "identifiable parameters)")
    if "task" in s:
        t = s["task"]
        steps = ", ".join(f"{v:.4g}" for v in t["predicted_mm"][:12]) + (
            ", ..." if len(t["predicted_mm"]) > 12 else "")
        print(f"the task ({t['poses']} poses, {t['point']}): predicted RMS tool_mm "
              f"{t['now_mm']:.4g} mm now (the model's error and each pose's own); after each "
              "planned pose, in the order to take them: "
              f"{steps or 'none needed'} mm; target {t['target_mm']:g} mm: "
              + ("reached" if t["reached"] else "NOT reached"))
        if t["why_not"]:
            print(t["why_not"])
    elif "targets_seen" in s:
        print("the planned poses show " + ", ".join(f"{k} in {v}" for k, v in
                                                     s["targets_seen"].items())
              + f"; the information's log det grows by {s['log_det_gain_per_parameter']:.3g} "
              "per identifiable parameter")
    elif "std_before_m" in s:
        print(f"predicted tool position std over their joint range: {s['std_before_m'] * 1e3:.4f}"
              f" mm with the captured poses, {s['std_after_m'] * 1e3:.4f} mm with the planned "
              "ones added")
    else:
        print(f"predicted tool position std over their joint range: "
              f"{s['std_after_m'] * 1e3:.4f} mm")
    print(f"joint travel through them from the last captured pose: "
          f"{np.degrees(s['travel_rad']):.0f} deg (largest joint per move; "
          f"{np.degrees(s['travel_unordered_rad']):.0f} deg in the order chosen)")
    print(f"wrote {s['out']}: drive the robot there, take an image at each, and add the rows "
          "to joints.csv")
    return 0


# ------------------------------------------------------------------------------------- demo
PAPER_PX = (7.9, 0.99)
"""The paper's held-out mean pixel error before and after its calibration (its section 5)."""


def cmd_demo(args) -> int:
    import shutil

    from .commands.evaluate import evaluate
    from .commands.fit import fit
    from .inputs.robots import robot
    from .outputs.folder import check_writable
    from .outputs.report.summary import evaluate_summary, fit_summary
    from .simulate.rig import SimulationOptions, simulate, sweep_range_deg

    spec = robot("offset7")
    out = Path(args.out)
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held and not args.overwrite:
        raise InputError(f"{out} already holds files ({', '.join(held[:5])}); choose another "
                         "folder (python -m pincal demo OUT/) or pass --overwrite",
                         culprit=str(out))
    check_writable(out)
    sim = SimulationOptions(seed=1, tool_frame=spec.tool_frame)
    print(f"pincal {__version__} demo: the paper's offset 7-DoF arm ({spec.urdf.name})")
    print(f"1. simulate: each joint alone through {sim.sweep_count} angles in "
          f"+-{sweep_range_deg(sim):g} deg, {sim.n_intrinsics} intrinsics images, "
          f"{sim.n_heldout} held-out poses (seed {sim.seed})")
    if (out / "sim").exists():  # --overwrite: the demo's own folders, nothing else
        shutil.rmtree(out / "sim")
    s = simulate(spec.urdf, out / "sim", sim, progress_factory())
    print(f"   {s['captures']} robot images, {s['skipped']} sweep poses skipped (board out "
          f"of view or turned away), {s['heldout']} held-out images")
    print("2. fit: detection, rough identification (axes), fine identification")
    rep = fit(spec.urdf, out / "sim" / "captures", out / "fit", FitOptions(),
              progress_factory(), overwrite=True)
    print(fit_summary(rep, out / "fit"))
    print("3. evaluate on the held-out poses (paper section 5):")
    ev = evaluate(spec.urdf, out / "sim" / "heldout", out / "fit" / "report.json")
    print(evaluate_summary(ev))
    cut = 100.0 * (1.0 - ev["mean_px_after"] / ev["mean_px_before"])
    paper = 100.0 * (1.0 - PAPER_PX[1] / PAPER_PX[0])
    print(f"   error cut by {cut:.1f}%: {'more' if cut > paper else 'less'} than the "
          f"paper's {paper:.1f}% ({PAPER_PX[0]} -> {PAPER_PX[1]} px)")
    print(f"files kept under {out.resolve()}: open {(out / 'fit' / 'report.html').resolve()}")
    return _verdict_status(rep, out / "fit")


# ------------------------------------------------------------------------------------- main
EXAMPLES = {
    "fit": "python -m pincal fit offset7 sim/captures -o out/",
    "evaluate": "python -m pincal evaluate offset7 sim/heldout "
                "--calibration out/report.json",
    "simulate": "python -m pincal simulate offset7 sim/ --seed 1 --random 20",
    "info": "python -m pincal info offset7 --tool-frame flange",
    "check": "python -m pincal check offset7 new/ --calibration out/report.json -o check/",
    "demo": "python -m pincal demo",
    "plan": "python -m pincal plan offset7 --capture sim/captures/capture.yaml "
            "--calibration out/report.json -n 20 -o planned.csv",
    "correct": "python -m pincal correct offset7 targets.csv --calibration out/report.json "
               "-o commanded.csv",
    "predict": "python -m pincal predict offset7 task.csv --calibration out/report.json "
               "--point target -o predicted.csv",
    "watch": "python -m pincal watch offset7 captures/ -o out/ --task task.csv --target-mm 0.05",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pincal",
        description="Kinematic calibration of a serial arm from images of a board on its tool.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n" + "\n".join(f"  {v}" for v in EXAMPLES.values()))
    p.add_argument("--version", action="version", version=f"pincal {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, fn):
        sp = sub.add_parser(name, help=help_, description=help_,
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=f"example:\n  {EXAMPLES[name]}")
        sp.set_defaults(func=fn)
        if name != "demo":
            sp.add_argument("--xacro-arg", action="append", default=[], metavar="NAME:=VALUE",
                            help="an argument of a .xacro robot description (repeatable)")
        return sp

    sp = add("info", "show a URDF's chain, its D-H tables and frames", cmd_info)
    sp.add_argument("urdf", help="the robot's URDF file")
    sp.add_argument("--tool-frame", help="the frame the board is fixed to (default: a guess)")

    sp = add("simulate", "render a capture folder with known truth", cmd_simulate)
    sp.add_argument("urdf", help="the nominal robot URDF")
    sp.add_argument("out", help="output folder: captures/, heldout/, truth/")
    add_simulation_flags(sp)

    sp = add("fit", "calibrate: corrected URDF and report from a capture folder", cmd_fit)
    sp.add_argument("urdf", help="the nominal robot URDF (never written)")
    sp.add_argument("captures", nargs="*", default=None, metavar="CAPTURES",
                    help="the capture folder (never written; not needed with --observations); "
                         "several: one session each (the camera or the board may have moved "
                         "between them), the robot's kinematics shared")
    sp.add_argument("-o", "--out", required=True, help="output folder (created)")
    sp.add_argument("--hand-eye", action="store_true",
                    help="hand-eye only, from tool_poses.csv and no URDF: fit --hand-eye "
                         "CAPTURES/ -o OUT/ (writes handeye.yaml)")
    sp.add_argument("--observations", "--detections", dest="observations", metavar="FILE",
                    help="observations.json of an earlier fit: rerun it without the images or "
                         "CSVs (--detections is the older name)")
    sp.add_argument("--validate", metavar="OTHER/",
                    help="a capture folder of other poses: the held-out error goes into "
                         "report.json accuracy.validation, the summary and the page")
    sp.add_argument("--overwrite", action="store_true",
                    help="accept an OUT that holds files, replacing pincal's own files there "
                         "(and no other)")
    sp.add_argument("--png", action="store_true",
                    help="also write the report's figures as PNG files (matplotlib); "
                         "report.html draws them in the browser either way")
    sp.add_argument("--task", metavar="task.csv",
                    help="the poses the robot will work at (id,<joint>,...): their predicted "
                         "accuracy goes into report.json accuracy.task, the summary and the page")
    sp.add_argument("--point", metavar="x,y,z|target",
                    help="the tool point of the accuracy figures: x,y,z [m] in the tool frame, "
                         "or target (the carried board, camera or markers); default the tool "
                         "frame's origin")
    add_option_flags(sp, FitOptions)

    sp = add("evaluate", "pixel error of a calibration on another capture folder", cmd_evaluate)
    sp.add_argument("urdf", help="the nominal robot URDF the calibration started from")
    sp.add_argument("captures", help="a capture folder, e.g. a held-out one")
    sp.add_argument("--calibration", required=True, help="report.json written by fit")
    sp.add_argument("-o", "--output", help="write the per-image errors to this JSON file")
    sp.add_argument("-v", "--verbose", action="store_true", help="per-image table")
    sp.add_argument("--reregister", action="store_true",
                    help="re-fit the camera and board placements to these images first (the "
                         "kinematics held): the figures judge the kinematics alone, as after "
                         "the camera or the board moved")

    sp = add("predict", "the predicted accuracy of a calibration at the robot's task poses: "
                        "task.csv -> predicted.csv", cmd_predict)
    sp.add_argument("urdf", help="the nominal robot URDF the calibration started from (or its "
                                 "calibrated.urdf)")
    sp.add_argument("task", help="task.csv: id,<joint name>,... one row per pose [rad or m]")
    sp.add_argument("--calibration", required=True, help="report.json written by fit")
    sp.add_argument("--point", metavar="x,y,z|target",
                    help="the tool point: x,y,z [m] in the tool frame, or target (the carried "
                         "board's centre, the camera's centre eye-in-hand, the markers' "
                         "centroid); default the tool frame's origin")
    sp.add_argument("-o", "--out", required=True, help="predicted.csv to write")

    sp = add("watch", "follow a capture as it is taken: fit as images arrive, the predicted "
                      "error at the task poses, the next poses, and stop when it is enough",
             cmd_watch)
    sp.add_argument("urdf", help="the nominal robot URDF (never written)")
    sp.add_argument("captures", help="the capture folder being filled (capture.yaml first; "
                                     "images/ and joints.csv rows as they are taken)")
    sp.add_argument("-o", "--out", required=True, help="output folder, written as fit writes "
                                                       "it when done (and watch.json, the page)")
    sp.add_argument("--task", metavar="task.csv", help="the poses the robot will work at")
    sp.add_argument("--target-mm", type=float, default=0.0, metavar="X",
                    help="with --task: stop once the task's predicted RMS tool error is at or "
                         "below X mm")
    sp.add_argument("--point", metavar="x,y,z|target",
                    help="the tool point: x,y,z [m] in the tool frame, or target")
    sp.add_argument("--port", type=int, default=8765, help="the page on 127.0.0.1:PORT "
                                                           "(default 8765)")
    sp.add_argument("--no-page", action="store_true", help="serve no page (watch.json only)")
    sp.add_argument("--image-timeout", type=float, default=30.0, metavar="S",
                    help="a row whose image has not arrived after S seconds is named and "
                         "skipped (default 30)")
    sp.add_argument("--overwrite", action="store_true",
                    help="accept an OUT that holds files, replacing pincal's own")
    add_option_flags(sp, FitOptions)

    sp = add("check", "does a calibration still hold? new images against it: valid, moved "
                      "(camera or board: re-registered) or changed (exit 3)", cmd_check)
    sp.add_argument("urdf", help="the nominal robot URDF the calibration started from (or its "
                                 "calibrated.urdf)")
    sp.add_argument("captures", nargs="?", default=None,
                    help="a capture folder of new images (a few are enough)")
    sp.add_argument("--calibration", required=True, help="report.json written by fit")
    sp.add_argument("-o", "--out", help="write check.json here (and report.json with the "
                                        "re-registered placements when they moved)")
    sp.add_argument("--hand-eye", action="store_true",
                    help="a hand-eye calibration (fit --hand-eye): check --hand-eye NEW/ "
                         "--calibration OUT/report.json, NEW/ with tool_poses.csv")

    sp = add("correct", "joint commands that put the real arm (the calibration, with its "
                        "non-geometric terms) where ROBOT puts it at the target joint values: "
                        "targets.csv -> commanded.csv",
             cmd_correct)
    sp.add_argument("urdf", help="the URDF the targets were planned with: the nominal one the "
                                 "calibration started from, or its calibrated.urdf")
    sp.add_argument("targets", help="target joint values, planned with ROBOT (the nominal URDF "
                                    "or calibrated.urdf): a CSV with a header of joint names "
                                    "(an image or id column may lead) [rad or m]")
    sp.add_argument("--calibration", required=True, help="report.json written by fit")
    sp.add_argument("-o", "--out", required=True, help="commanded.csv to write")

    sp = add("plan", "choose N robot poses that add most to identifiability", cmd_plan)
    sp.add_argument("urdf", help="the nominal robot URDF the calibration started from")
    sp.add_argument("--capture", required=True, metavar="capture.yaml",
                    help="the rig: board, camera, tool frame, mount (its folder's joints.csv "
                         "counts as the poses already captured)")
    sp.add_argument("--calibration", required=True, help="report.json of a first fit")
    sp.add_argument("-o", "--out", required=True, help="joints.csv to write")
    sp.add_argument("--existing", metavar="joints.csv",
                    help="poses already captured (default: joints.csv beside capture.yaml)")
    sp.add_argument("--srdf", metavar="ROBOT.srdf",
                    help="its disabled collision pairs are allowed (default: adjacent links)")
    sp.add_argument("--package-path", action="append", default=[], metavar="DIR",
                    help="a folder holding the packages of package:// mesh paths "
                         "(repeatable; ROS_PACKAGE_PATH and AMENT_PREFIX_PATH are read too)")
    sp.add_argument("--no-collision-check", action="store_true",
                    help="leave the robot's geometry out (only the camera's view and the "
                         "joint limits are checked)")
    sp.add_argument("--task", metavar="task.csv",
                    help="the poses the robot will work at: plan the poses that lower the "
                         "predicted error there most (--strategy task), as many as "
                         "--target-mm needs, at most -n")
    sp.add_argument("--point", metavar="x,y,z|target",
                    help="the tool point of --task: x,y,z [m] in the tool frame, or target; "
                         "default the tool frame's origin")
    add_option_flags(sp, PlanOptions)

    sp = add("demo", "run the paper's arm end to end on simulated images", cmd_demo)
    sp.add_argument("out", nargs="?", default="pincal-demo",
                    help="output folder, kept (default ./pincal-demo/)")
    sp.add_argument("--overwrite", action="store_true",
                    help="reuse an output folder that holds files")
    return p


def _hand_eye_robot(args) -> None:
    """``--hand-eye CAPTURES/``: no URDF; the robot is the capture's tool poses
    (:mod:`pincal.inputs.toolposes`), written as a URDF into a folder removed at exit, and the
    fit holds its kinematics (``--params placements``)."""
    import atexit
    import shutil
    import tempfile

    from .inputs.captures import read_yaml
    from .inputs.toolposes import pose_robot_urdf

    folder = Path(args.urdf)
    if getattr(args, "captures", None):
        raise InputError(f"--hand-eye takes the capture folder alone (no URDF): got "
                         f"{args.urdf} and {args.captures}", culprit=str(args.captures))
    if not (folder / "tool_poses.csv").is_file():
        raise InputError(f"{folder}: --hand-eye needs tool_poses.csv (image,x,y,z,qw,qx,qy,qz: "
                         "the tool in the robot's base frame) in the capture folder",
                         culprit=str(folder / "tool_poses.csv"))
    tool = read_yaml(folder / "capture.yaml").get("tool_frame") or "tool0"
    if getattr(args, "params", "placements") not in ("full", "placements"):
        raise InputError("--hand-eye fits the placements alone (the robot is its tool poses): "
                         f"drop --params {args.params}", culprit="--params")
    if hasattr(args, "params"):
        args.params = "placements"
    tmp = Path(tempfile.mkdtemp(prefix="pincal-handeye-"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    urdf = tmp / "tool_poses.urdf"
    urdf.write_text(pose_robot_urdf(str(tool)))
    args.captures, args.urdf = str(folder), str(urdf)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    t0 = time.perf_counter()
    try:
        if getattr(args, "hand_eye", False):
            _hand_eye_robot(args)
        if getattr(args, "urdf", None):  # a path, a known robot's name, or a xacro expanded
            args.urdf = str(robot_description(args.urdf, getattr(args, "xacro_arg", None)))
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"pincal: error: {exc}", file=sys.stderr)
        return 2
    except PincalError as exc:
        if args.debug:
            raise
        print(f"pincal: internal error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pincal: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (| head): not an error of pincal's
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # noqa: BLE001 - a last resort: one line, not a traceback
        if args.debug:
            raise
        msg = textwrap.shorten(f"{type(exc).__name__}: {exc}", 300)
        print(f"pincal: internal error ({msg}); rerun with --debug for the traceback",
              file=sys.stderr)
        return 1
    finally:
        if getattr(args, "command", None) not in (None, "info"):
            print(f"[{args.command}: {time.perf_counter() - t0:.1f} s]", file=sys.stderr)
