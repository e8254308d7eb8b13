"""The fine stage against the truth and against the paper's optimiser.

Sets (simulate's defaults, seed 1): offset7 with the paper's protocol alone; offset7, the Panda
and the UR5 with 20 random poses added; offset7 with 8% of the joint readings corrupted by 3
degrees and 3 boards occluded (plus 20 random poses). Each fit is evaluated on its set's 20
held-out poses. Goals:

* held-out mean pixel error cut by >= 98% against the classic model (the paper: 87%);
* robot-frame board-corner error on the held-out poses <= 0.05 mm (after one rigid alignment of
  the root frame, which the camera cannot see);
* the corrupted set: the bad images named, accuracy within 2x of the clean fit;
* speed on the paper set (K held, as the paper did), from the same rough start and the same
  free parameters: our analytic
  Levenberg-Marquardt against least squares with a numeric Jacobian (>= 10x) and against BFGS on
  the sum of pixel distances with numeric gradients, what the paper's fminunc did (>= 100x), at
  an equal or lower final cost. Ours is shown twice: on the exact per-image compression that
  pincal uses (:meth:`CornerModel.compressed`: the same LM steps on 35 rows instead of 7000),
  and on all the pixel rows (where MINPACK's own QR takes most of the time).

The SCARA (scara4: RRPR, all axes vertical) and the gantry (gantry4: PPPR), each in both
mounts with sweeps and 30 random poses, are scored beside the reference LM of the speed tables
(every parameter, numeric Jacobian, the same rough start and images): robot-frame 3D error and
held-out px within 1.1x of the reference's, the fine stage at least 25x faster.

Eye-in-hand sets (the camera on the tool, the board fixed) meet the same goals: the
3D error there is of a board-sized grid on the camera body, carried by the tool (the eye-to-hand
board's counterpart); the error of the same grid 0.6 m in front of the camera is printed too.

The product's own speed (``--speed``; the accuracy tables are skipped): for each rig of the
speed table (offset7 with the paper's protocol; the Panda and the UR5 with sweeps + 30 random
poses; the Panda with a ChArUco board; the Panda with the camera on the wrist), the stage times
of ``python -m pincal fit`` itself (report.json ``seconds``), the whole command's wall time,
with images and with ``--observations``, and the reference: a plain numeric-Jacobian
``least_squares(method='lm')`` over every corner and every parameter (each joint placement,
camera_T_base, tool_T_board, and the intrinsics with their prior's rows when the fit refines
them) from the same rough start, on the same captures, in the same run (its residuals are the
fit's own, computed without the Jacobian: the kinematics alone, no regressor);
every figure the fastest of ``--repeats`` runs, quiet and with one busy process beside it. The
reference's whole fit is its LM after the same corner search made serially (one process, image
after image); the Panda with sweeps + 30 random poses has the goal whole <= 0.30x that, timed
in the same run. Then
detection (serial against parallel: time and identical output; an image with a board against
one without), and a scaling table (100, 300, 1000 images of the Panda: the whole command with
images and with --observations, with peak memory of the whole process tree).

Run: python benchmarks/fit.py [--seed N] [--cache DIR] [--no-bfgs] [--speed]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, minimize

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402

from pincal.identify.fine import solve  # noqa: E402
from pincal.inputs.captures import read_capture  # noqa: E402
from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.camera import Intrinsics  # noqa: E402
from pincal.model.chain import KinematicModel, invert  # noqa: E402
from pincal.model.parameters import ParameterMap  # noqa: E402
from pincal.model.predict import chain_model  # noqa: E402
from pincal.observe.record import observe  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.build import errors_by_row  # noqa: E402
from pincal.pipeline import fit_outcome, run_fit  # noqa: E402
from pincal.simulate.evaluation import robot_frame_corner_error  # noqa: E402

GOAL_CUT = 98.0
"""[%] held-out mean pixel error cut against the classic model (the paper: 87%)."""
GOAL_3D_MM = 0.05
"""[mm] robot-frame 3D error on the held-out poses."""
GOAL_FAULT_RATIO = 2.0
"""3D error on the corrupted set over the clean one's."""
GOAL_SPEEDUP = {"least squares, numeric Jacobian": 10.0, "BFGS, numeric gradient (paper)": 100.0}


def heldout_figures(fo, sim: Path, x: np.ndarray | None = None):
    """Held-out mean pixel error (classic, calibrated), robot-frame 3D error [m] and the truth,
    on the path ``pincal evaluate`` takes (the calibration's own intrinsics); of the fit's
    solution, or of ``x`` (a vector of the fit's model, the reference's)."""
    x_fit = fo.fine.x if x is None else np.asarray(x, float)
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    held_cap = read_capture(sim / "heldout")
    cal, C, B, iv = fo.model.state(x_fit)
    intr = Intrinsics.from_vector(iv, fo.observations.camera.image_size)
    held = observe(held_cap, intrinsics=(intr.K, intr.dist))
    Q = held.joint_values(fo.kin)
    data = held.chain_data(Q)
    before = errors_by_row(fo.classic_model, fo.classic.x, data)[0]["px"]
    pm = ParameterMap(fo.kin.joint_names, mount=fo.observations.mount)
    fm = fo.model.full_parameters
    x = pm.with_joint_corrections(pm.zeros(), fm.joint_corrections(fo.model.full_vector(x_fit)))
    calibrated = chain_model(fo.kin, pm, C, B, intr)  # the calibration's own intrinsics
    after = errors_by_row(calibrated, x, data)[0]["px"]
    mount = held.mount
    if mount == "eye-in-hand":
        # a board-sized grid on the camera body, carried by the tool (tool_T_camera . p): the
        # counterpart of the board corners on the tool eye-to-hand; and the same grid 0.6 m in
        # front of the camera, where it looks (orientation errors there count 0.6 m long)
        grid = held.board.object_points() - held.board.centre()
        err3d = robot_frame_corner_error(cal, invert(C), actual,
                                         np.array(t["tool_T_camera"]), Q, grid)
        far = robot_frame_corner_error(cal, invert(C), actual, np.array(t["tool_T_camera"]), Q,
                                       grid + [0.0, 0.0, 0.6])
        t = dict(t, far_mm=float(far.mean() * 1e3))
    else:
        err3d = robot_frame_corner_error(cal, B, actual, np.array(t["tool_T_board"]), Q,
                                         held.board.object_points())
    return before["mean"], after["mean"], err3d.mean(), t


def speed(fo, bfgs: bool, repeats: int):
    """Our LM against numeric-Jacobian least squares and BFGS, same start, same free set; every
    method timed the same way: the fastest of ``repeats`` runs (the machine may be busy)."""
    model, free = fo.model, fo.fine.free
    obs = fo.data.observations.subset(fo.fine.inliers)
    x0 = fo.x_rough
    opts = FitOptions()
    rows = []

    def best_of(f):  # wall time of the fastest of the runs
        times, out = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = f()
            times.append(time.perf_counter() - t0)
        return min(times), out

    sec, s = best_of(lambda: solve(model, obs, x0, free, opts, compress=False))
    rows.append(("pincal: LM, analytic J, all rows", sec, s.cost, s.nfev))
    sec, s = best_of(lambda: solve(model, obs, x0, free, opts))
    rows.insert(0, ("pincal: LM, analytic J, compressed", sec, s.cost, s.nfev))

    def fun(z):
        x = x0.copy()
        x[free] = z
        return model.residuals(x, obs)

    sec, sol = best_of(lambda: least_squares(fun, x0[free], jac="2-point", method="lm",
                                             x_scale="jac", ftol=opts.ftol, xtol=opts.xtol,
                                             gtol=opts.gtol))
    rows.append(("least squares, numeric Jacobian", sec, sol.cost, sol.nfev))
    if bfgs:
        def dist_sum(z):  # the paper's Eq. 12: sum of pixel distances
            return float(np.linalg.norm(fun(z).reshape(-1, 2), axis=1).sum())

        # metres and radians scaled like the pixels they move (fminunc has no x_scale)
        scale = 1.0 / np.maximum(np.linalg.norm(model.evaluate(x0, obs)[1][:, free], axis=0),
                                 1e-12)
        sec, res = best_of(lambda: minimize(lambda u: dist_sum(x0[free] + u * scale),
                                            np.zeros(len(free)), method="BFGS",
                                            options={"maxiter": 2000, "gtol": 1e-8}))
        r = fun(x0[free] + res.x * scale)
        rows.append(("BFGS, numeric gradient (paper)", sec, 0.5 * float(r @ r), res.nfev))
    return rows


SPEED_RIGS = [("offset7", "paper protocol", {}),
              ("panda", "sweeps + 30 random", {"n_random": 30}),
              ("ur5", "sweeps + 30 random", {"n_random": 30}),
              ("panda", "ChArUco board", {"n_random": 30, "board": "charuco"}),
              ("panda", "camera on the wrist", {"n_random": 30, "mount": "eye-in-hand"})]
GOAL_FINE_RATIO = 25.0
"""The reference LM's time over the fine stage's."""
GOAL_REF_RATIO = 1.1
"""The robots that are not six-axis arms: robot-frame 3D error and held-out px at most this
times the reference LM's on the same images."""
FAMILY_SETS = [("scara4", "eye-to-hand", {"n_random": 30}),
               ("scara4", "eye-in-hand", {"n_random": 30, "mount": "eye-in-hand"}),
               ("gantry4", "eye-to-hand", {"n_random": 30}),
               ("gantry4", "eye-in-hand", {"n_random": 30, "mount": "eye-in-hand"})]
"""The SCARA (RRPR, all axes vertical) and the gantry (PPPR) beside the arms."""
GOAL_PAPER_FINE_S = 0.1
GOAL_WHOLE_S = 4.0
GOAL_OBSERVATIONS_S = 1.5
GOAL_LOAD_RATIO = 2.5
GOAL_PEAK_MB = 1024.0
GOAL_WHOLE_RATIO = 0.30
"""The whole ``pincal fit`` (wall time, the interpreter's start and every import included) over
the reference's serial detection plus its LM, on the Panda with sweeps + 30 random poses."""


def reference_whole(t: dict) -> float:
    """[s] The reference's whole fit: its serial detection and its LM (no imports counted)."""
    return t["serial_detect"] + t["reference"]


def reference_lm(robot_name: str, observations: Path, repeats: int) -> float:
    """Fastest of ``repeats`` numeric-Jacobian LM solves over every corner and parameter, from
    the rough start of the same observations (BLAS on one thread, as in the product)."""
    from pincal.observe.record import Observations

    rec = Observations.read(observations)
    kin = KinematicModel.from_urdf(robot(robot_name).urdf, rec.tool_frame)
    return reference_solution(run_fit(kin, rec, FitOptions()), repeats)[0]


def reference_solution(fo, repeats: int = 1) -> tuple[float, np.ndarray]:
    """(seconds, x): the fastest of ``repeats`` runs of a plain numeric-Jacobian
    ``least_squares(method='lm')`` over every corner and every parameter of the fit's model,
    from the fit's rough start (BLAS on one thread, as in the product), and its solution."""
    from threadpoolctl import threadpool_limits

    from pincal.pipeline import intrinsics_prior

    obs, model, x0 = fo.data.observations, fo.model, fo.x_rough
    opts = FitOptions()
    # the same objective as the fit's: with the intrinsics refined, their prior's rows too
    prior = intrinsics_prior(fo.observations, model, opts)
    every = np.arange(model.parameters.size)

    def fun(z):
        r = model.residuals(z, obs)
        if prior is None:
            return r
        return np.concatenate([r, prior.rows(z, every, fo.fine.sigma_px)[0]])

    best, x = np.inf, x0
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(repeats):
            t0 = time.perf_counter()
            x = least_squares(fun, x0, jac="2-point", method="lm", x_scale="jac",
                              ftol=opts.ftol, xtol=opts.xtol, gtol=opts.gtol).x
            best = min(best, time.perf_counter() - t0)
    return best, x


def product_times(name: str, captures: Path, work: Path, repeats: int) -> dict:
    """Fastest of ``repeats`` of each: the stages and wall time of ``pincal fit`` on images, the
    wall time with --observations, and the reference LM."""
    from _product import fit_command

    runs = [fit_command(name, captures, work / "images") for _ in range(repeats)]
    obs = work / "images" / "observations.json"
    reruns = [fit_command(name, None, work / "obs", observations=obs) for _ in range(repeats)]
    out = {k: min(r["seconds"][k] for r in runs) for k in ("detect", "rough", "fine")}
    out["whole"] = min(r["wall"] for r in runs)
    out["observations"] = min(r["wall"] for r in reruns)
    out["reference"] = reference_lm(name, obs, repeats)
    out["serial_detect"] = serial_detection(captures, repeats)
    out["peak_mb"] = max(r["peak_mb"] for r in runs)
    return out


def _search(captures: Path):
    """(capture, its robot images' paths, their follows flags as the fit searches them)."""
    from pincal.inputs.captures import read_capture
    from pincal.observe.detection import capture_follows

    cap = read_capture(captures)
    paths = [cap.image_path(n) for n in cap.images]
    return cap, paths, capture_follows(cap)[:len(paths)]


def serial_detection(captures: Path, repeats: int) -> float:
    """Fastest of ``repeats``: the corner search of every image of a capture folder on one
    process, image after image (the reference's detection: the same search pincal makes,
    without its workers)."""
    from pincal.observe.detection import find_corners
    from pincal.observe.kept import forget

    cap, paths, follows = _search(captures)
    best = np.inf
    for _ in range(repeats):
        forget()  # every image searched (a process keeps the corners it found)
        t0 = time.perf_counter()
        find_corners(paths, cap.board, workers=1, follows=follows)
        best = min(best, time.perf_counter() - t0)
    return best


def detection_figures(captures: Path) -> dict:
    """Serial against parallel detection of a capture folder (time, identical corners), and
    one image with its board against the same image with the board painted over."""
    import cv2

    from pincal.observe.detection import find_corners
    from pincal.observe.kept import forget
    from pincal.vision.render import write_png

    cap, paths, follows = _search(captures)
    forget()  # every image searched (a process keeps the corners it found)
    t0 = time.perf_counter()
    serial = find_corners(paths, cap.board, workers=1, follows=follows)
    t_serial = time.perf_counter() - t0
    forget()
    t0 = time.perf_counter()
    parallel = find_corners(paths, cap.board, workers=0, follows=follows)
    t_parallel = time.perf_counter() - t0
    same = all((a.found == b.found) and (not a.found or (np.array_equal(a.pixels, b.pixels)
                                                         and np.array_equal(a.ids, b.ids)))
               for a, b in ((serial[p], parallel[p]) for p in paths))
    with_board = next(p for p in paths if serial[p].found)
    # the image as stored (grey stays grey: a colour copy would cost a colour decode)
    img = cv2.imread(str(with_board), cv2.IMREAD_UNCHANGED)
    px = serial[with_board].pixels
    lo, hi = np.floor(px.min(axis=0)).astype(int) - 60, np.ceil(px.max(axis=0)).astype(int) + 60
    lo = np.maximum(lo, 0)
    img[lo[1]:hi[1], lo[0]:hi[0]] = img[lo[1]:hi[1], lo[0]:hi[0]].mean(axis=(0, 1))
    tmp = Path(tempfile.mkdtemp()) / "no_board.png"
    write_png(tmp, img)  # stored as the simulator stores the capture's (a decode costs alike)
    one = {}
    for label, p in (("with a board", with_board), ("board painted over", tmp)):
        t0 = time.perf_counter()
        for _ in range(5):
            forget()
            c = find_corners([p], cap.board, workers=1)[p]
        one[label] = ((time.perf_counter() - t0) / 5, c.found)
    return {"n": len(paths), "serial": t_serial, "parallel": t_parallel, "same": same,
            "one": one}


def speed_section(root: Path, seed: int, repeats: int) -> list:
    """The product's speed tables; returns the verdicts."""
    from _product import Busy, fit_command

    from pincal.board import BoardSpec

    charuco = BoardSpec("charuco", 9, 6, 0.03, 0.022, "DICT_5X5_100")
    verdicts = []
    rigs = []
    for name, label, kw in SPEED_RIGS:
        kw = dict(kw)
        if kw.get("board") == "charuco":
            kw["board"] = charuco
        sim = simulated(root, name, seed, **kw)
        n = len(list((sim / "captures" / "images").glob("*.png")))
        rigs.append((name, label, sim, n))
    table = {}
    for cond in ("quiet", "one busy process beside it"):
        print(f"\npincal fit, {cond} (fastest of {repeats}; python -m pincal fit ROBOT "
              "CAPTURES -o OUT; seconds from report.json, whole = wall time of the command; "
              "pincal's bytecode compiled first, as pip install does):")
        print(f"  {'rig':32s} {'images':>6s} {'detect':>7s} {'rough':>6s} {'fine':>6s} "
              f"{'whole':>6s} {'--obs':>6s} {'ref LM':>7s} {'ref/fine':>8s} {'peak MB':>8s} "
              f"{'ref all':>7s} {'whole/ref':>9s}")
        for name, label, sim, n in rigs:
            work = Path(tempfile.mkdtemp(prefix="pincal-speed-"))
            if cond == "quiet":
                t = product_times(name, sim / "captures", work, repeats)
            else:
                with Busy():
                    t = product_times(name, sim / "captures", work, repeats)
            table[(cond, name, label)] = t
            print(f"  {name + ', ' + label:32s} {n:6d} {t['detect']:7.2f} {t['rough']:6.2f} "
                  f"{t['fine']:6.3f} {t['whole']:6.2f} {t['observations']:6.2f} "
                  f"{t['reference']:7.2f} {t['reference'] / t['fine']:7.1f}x "
                  f"{t['peak_mb']:8.0f} {reference_whole(t):7.2f} "
                  f"{t['whole'] / reference_whole(t):8.2f}x")
    print("\nunder load, each stage against quiet (busy / quiet):")
    for name, label, _, _ in rigs:
        q, b = table[("quiet", name, label)], table[("one busy process beside it", name, label)]
        ratios = {k: b[k] / q[k] for k in ("detect", "rough", "fine", "whole", "observations")}
        print(f"  {name + ', ' + label:32s} " + "  ".join(f"{k} {v:.2f}x"
                                                          for k, v in ratios.items()))
        verdicts.append((f"speed {name} {label}: under load no stage > {GOAL_LOAD_RATIO}x",
                         max(ratios[k] for k in ("rough", "fine")) <= GOAL_LOAD_RATIO))
    for name, label, _, _ in rigs:
        q = table[("quiet", name, label)]
        verdicts.append((f"speed {name} {label}: fine >= {GOAL_FINE_RATIO:g}x faster than the "
                         f"reference LM ({q['reference'] / q['fine']:.1f}x)",
                         q["reference"] / q["fine"] >= GOAL_FINE_RATIO))
        verdicts.append((f"speed {name} {label}: whole fit < {GOAL_WHOLE_S:g} s "
                         f"({q['whole']:.2f} s)", q["whole"] < GOAL_WHOLE_S))
        verdicts.append((f"speed {name} {label}: fit --observations < {GOAL_OBSERVATIONS_S:g} s "
                         f"({q['observations']:.2f} s)", q["observations"] < GOAL_OBSERVATIONS_S))
    q = table[("quiet", "panda", "sweeps + 30 random")]
    verdicts.append((f"speed panda sweeps + 30 random: whole fit <= {GOAL_WHOLE_RATIO:g}x the "
                     f"reference's serial detection + LM ({q['whole']:.2f} s against "
                     f"{reference_whole(q):.2f} s: {q['whole'] / reference_whole(q):.2f}x)",
                     q["whole"] <= GOAL_WHOLE_RATIO * reference_whole(q)))
    paper = table[("quiet", "offset7", "paper protocol")]
    verdicts.append((f"speed: paper protocol fine < {GOAL_PAPER_FINE_S} s "
                     f"({paper['fine']:.3f} s)", paper["fine"] < GOAL_PAPER_FINE_S))
    d = detection_figures(rigs[1][2] / "captures")
    print(f"\ndetection of {d['n']} images ({rigs[1][0]}, {rigs[1][1]}): serial "
          f"{d['serial']:.2f} s, parallel ({os.cpu_count()} processes) {d['parallel']:.2f} s, "
          f"identical corners: {'yes' if d['same'] else 'NO'}")
    for label, (sec, found) in d["one"].items():
        print(f"  one image, {label}: {sec * 1e3:.0f} ms (found: {found})")
    verdicts.append(("detection: parallel identical to serial", d["same"]))
    verdicts.append(("detection: an image without a board costs no more than one with",
                     d["one"]["board painted over"][0] <= 1.2 * d["one"]["with a board"][0]))
    print("\nscaling (Panda: sweeps + random poses; one run each, quiet):")
    print(f"  {'images':>6s} {'detect':>7s} {'rough':>6s} {'fine':>6s} {'whole':>6s} "
          f"{'peak MB':>8s} {'--obs':>6s} {'peak MB':>8s}")
    for n_random in (30, 230, 930):
        sim = simulated(root, "panda", seed, n_random=n_random)
        n = len(list((sim / "captures" / "images").glob("*.png")))
        work = Path(tempfile.mkdtemp(prefix="pincal-scale-"))
        a = fit_command("panda", sim / "captures", work / "images")
        b = fit_command("panda", None, work / "obs",
                        observations=work / "images" / "observations.json")
        s_ = a["seconds"]
        print(f"  {n:6d} {s_['detect']:7.2f} {s_['rough']:6.2f} {s_['fine']:6.3f} "
              f"{a['wall']:6.2f} {a['peak_mb']:8.0f} {b['wall']:6.2f} {b['peak_mb']:8.0f}")
        if n_random == 930:
            verdicts.append((f"scale: peak memory at {n} images < {GOAL_PEAK_MB:g} MB "
                             f"({a['peak_mb']:.0f} MB)", a["peak_mb"] < GOAL_PEAK_MB))
    return verdicts


def family_section(root: Path, seed: int, repeats: int) -> list:
    """The SCARA and the gantry in both mounts against the reference LM: prints the table,
    returns the goals' verdicts."""
    verdicts = []
    print("\nrobots that are not six-axis arms (sweeps + 30 random poses), against the "
          "reference LM (numeric Jacobian, every parameter, same start, same images):")
    print(f"{'set':32s} {'classic':>8s} {'held [px]':>10s} {'ref':>8s} {'3D [mm]':>8s} "
          f"{'ref':>8s} {'fine [s]':>8s} {'ref [s]':>8s} {'faster':>7s}")
    for name, label, kw in FAMILY_SETS:
        sim = simulated(root, name, seed, **kw)
        fo = fit_outcome(robot(name).urdf, sim / "captures", FitOptions())
        b, a, e3, _ = heldout_figures(fo, sim)
        ref_s, x_ref = reference_solution(fo, repeats)
        _, a_ref, e3_ref, _ = heldout_figures(fo, sim, x_ref)
        fine_s = min([fo.seconds["fine"]] + [run_fit(fo.kin, fo.observations,
                                                     FitOptions()).seconds["fine"]
                                             for _ in range(repeats - 1)])  # as the reference
        print(f"{name + ' ' + label:32s} {b:8.3f} {a:10.4f} {a_ref:8.4f} {e3 * 1e3:8.4f} "
              f"{e3_ref * 1e3:8.4f} {fine_s:8.3f} {ref_s:8.2f} {ref_s / fine_s:6.0f}x")
        tag = f"{name} {label}"
        verdicts.append((f"{tag}: 3D within {GOAL_REF_RATIO:g}x of the reference's "
                         f"({e3 / e3_ref:.2f}x)", e3 <= GOAL_REF_RATIO * e3_ref))
        verdicts.append((f"{tag}: held-out px within {GOAL_REF_RATIO:g}x of the reference's "
                         f"({a / a_ref:.2f}x)", a <= GOAL_REF_RATIO * a_ref))
        verdicts.append((f"{tag}: fine stage >= {GOAL_FINE_RATIO:g}x faster than the reference "
                         f"({ref_s / fine_s:.0f}x)", ref_s / fine_s >= GOAL_FINE_RATIO))
    return verdicts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--no-bfgs", action="store_true", help="skip the slow BFGS baseline")
    ap.add_argument("--repeats", type=int, default=3, help="runs per method (the fastest counts)")
    ap.add_argument("--speed", action="store_true",
                    help="the product's speed tables only (pincal fit as a user runs it)")
    ap.add_argument("--family", action="store_true",
                    help="the SCARA and gantry table against the reference LM only")
    args = ap.parse_args()
    tmp = None if args.cache else tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    if args.speed or args.family:
        section = speed_section if args.speed else family_section
        print_goals(section(root, args.seed, args.repeats))
        return
    sets = [("offset7", "paper protocol", {}),
            ("offset7", "paper protocol, --params paper", {}),
            ("offset7", "+20 random", {"n_random": 20}),
            ("panda", "+20 random", {"n_random": 20}),
            ("ur5", "+20 random", {"n_random": 20}),
            ("offset7", "+20 random, 8% corrupt, 3 occluded",
             {"n_random": 20, "corrupt_fraction": 0.08, "n_occluded": 3}),
            ("offset7", "eye-in-hand, paper protocol", {"mount": "eye-in-hand"}),
            ("offset7", "eye-in-hand, +20 random", {"mount": "eye-in-hand", "n_random": 20}),
            ("panda", "eye-in-hand, +20 random", {"mount": "eye-in-hand", "n_random": 20}),
            ("ur5", "eye-in-hand, +20 random", {"mount": "eye-in-hand", "n_random": 20})]
    print(f"{'set':45s} {'classic [px]':>12s} {'after [px]':>10s} {'cut':>6s} "
          f"{'3D [mm]':>8s} {'fine [s]':>8s} {'rejected (true bad)':>20s}")
    results = {}
    verdicts = []
    paper_fo = None
    for name, label, kw in sets:
        sim = simulated(root, name, args.seed, **kw)
        spec = robot(name)
        fo = fit_outcome(spec.urdf, sim / "captures",
                         FitOptions(params="paper" if "--params paper" in label else "full"))
        b, a, e3, t = heldout_figures(fo, sim)
        rejected = sorted(fo.observations.names[int(fo.data.rows[k])]
                          for k in fo.fine.rejected_images)
        truth_bad = sorted(c["image"] for c in t["corrupted"])
        results[(name, label)] = e3
        cut = 100 * (1 - a / b)
        verdicts.append((f"{name} {label}: cut >= {GOAL_CUT:g}%", cut >= GOAL_CUT))
        verdicts.append((f"{name} {label}: 3D <= {GOAL_3D_MM} mm", e3 * 1e3 <= GOAL_3D_MM))
        tag = f"{len(rejected)} ({len(truth_bad)})" + (" same" if rejected == truth_bad else "")
        print(f"{name + ' ' + label:45s} {b:12.3f} {a:10.3f} {100 * (1 - a / b):5.1f}% "
              f"{e3 * 1e3:8.4f} {fo.seconds['fine']:8.2f} {tag:>20s}")
        if "far_mm" in t:
            print(f"    3D error 0.6 m in front of the camera: {t['far_mm']:.4f} mm")
        if truth_bad:
            print(f"    occluded boards (left out by detection): {', '.join(t['occluded'])}")
            print(f"    rejected: {', '.join(rejected)}")
            clean = results[("offset7", "+20 random")]
            print(f"    3D error {e3 * 1e3:.4f} mm vs clean {clean * 1e3:.4f} mm: "
                  f"{e3 / clean:.2f}x")
            verdicts.append((f"{name} {label}: the bad images named exactly",
                             rejected == truth_bad))
            verdicts.append((f"{name} {label}: within {GOAL_FAULT_RATIO:g}x of the clean fit",
                             e3 / clean <= GOAL_FAULT_RATIO))
        if paper_fo is None:  # the paper's problem: the intrinsics held, as the paper did
            paper_fo = fit_outcome(spec.urdf, sim / "captures", FitOptions(hold_intrinsics=True))
    verdicts += family_section(root, args.seed, args.repeats)
    print("\nspeed on offset7, paper protocol, K held (same rough start, same identifiable "
          "set):")
    rows = speed(paper_fo, not args.no_bfgs, args.repeats)
    base = rows[0][1]
    for label, sec, cost, nfev in rows:
        print(f"  {label:34s} {sec:8.3f} s  {sec / base:7.1f}x  final cost {cost:.6f} px^2  "
              f"({nfev} evaluations)")
    # pincal's solves stop where the Gauss-Newton step left would lower the cost by at most
    # step_tol^2 / (m - p) of it (the step within step_tol standard deviations): a method
    # that goes on to the exact minimum may end that much lower, not more
    obs = paper_fo.data.observations.subset(paper_fo.fine.inliers)
    settle = FitOptions().step_tol ** 2 / (obs.n_units * obs.group - len(paper_fo.fine.free))
    for label, sec, cost, _ in rows[2:]:
        goal = GOAL_SPEEDUP[label]
        lower = 1.0 - cost / rows[0][2]
        verdicts.append((f"speed: {label} >= {goal:g}x slower, cost not lower (by "
                         f"{lower:.1e} of it; the settling test allows {settle:.1e})",
                         sec / base >= goal and lower <= settle + 1e-9))
    print_goals(verdicts)


def print_goals(verdicts) -> None:
    print("\ngoals:")
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
