"""Is the reported uncertainty honest? Observed held-out tool error against the predicted tool
std, and each parameter's error divided by its reported std, over many seeds.

For each robot (offset7 with the paper's protocol, the Panda and the UR5 with 20 random poses
added, the SCARA scara4 and the gantry gantry4 with 30) and each seed, a rendered rig with
known truth is fitted as ``pincal fit`` does, then:

* observed: the board's centre at the 20 held-out configurations by the calibrated chain and
  board mount against the true ones, after the one rigid alignment of the root frame a camera
  cannot see (Kabsch over those 20 points: it absorbs 6 of the 60 coordinates, so the observed
  RMS is biased low by about sqrt(54/60) = 0.95). The board, not the flange: the flange's slide
  along the last axis merges into the board mount, so only what the board carries is seen;
* predicted: that point's position std at the same configurations from the fit's covariance
  (sqrt(trace) of its 3x3 covariance, through a numeric Jacobian over the free parameters);
* z-scores: (estimate - equivalent truth) in units of the reported covariance, along each
  direction the data see (:func:`seen_z`: at least ``SEEN_SHARE`` of its precision from
  them; along one only the prior bounds both fits sit at its centre), the
  equivalent truth being the same fit (same start, same identifiable set) with the true
  intrinsics on noise-free corners rendered from the truth: the parameters the images fix are
  merged as in the fit, so the difference is what the corner noise and the estimated
  intrinsics did (the reported covariance carries both: the intrinsics refined with their
  prior, or held and their share added, pincal.identify.models.intrinsics_sensitivity). With the
  intrinsics refined, the reference refines them too, about the true ones with the same
  prior (held ones at the fit's values: a k3 held at calibrateCamera's estimate moves the
  k1 and k2 that fit the truth).

Goals: observed RMS / predicted RMS in 0.7-1.4 on every arm; the z-scores' std in 0.7-1.4.

``--task``: the accuracy at task poses as a user asks for it, on the path a user runs: ``pincal
fit`` on the captures, then ``pincal predict ROBOT task.csv --calibration OUT/report.json
--point target`` with the 20 held-out configurations as the task. Observed: the carried target
(the board's centre eye-to-hand, the camera's centre eye-in-hand) by the calibration
(calibrated.urdf and report.json's placements) against the truth at the task poses, after the
best rigid alignment over them (the same alignment the prediction removes); predicted:
predicted.csv's ``tool_mm``; z-scores along each pose's principal axes of its predicted
covariance. ``target_px`` against the model's own pixel error there (the board's centre
projected by the calibration against the truth: no detection noise). Robots offset7, the Panda,
the UR5 and the SCARA in both mounts. Goals: observed over predicted RMS and the z-scores' std
within 0.8-1.25, for the tool point and for the pixels.

``--white-corners SIGMA`` (both tables): every corner detection found moved to the
truth's projection plus white noise of SIGMA px (benchmarks/_white.py): the fit's noise model
made true, so that what then remains of a miss is the fit's and what goes is the renderer's
and the detector's systematic error.

``--motoman DIR``: the real tracker data (motoman-leica-right-A): each of 5 folds of
cross-validation by pose is fitted on the others, and its held-out poses are the task
(``predict --point target``: the reflector); observed, the tracker's points against the
calibration's after re-registering the tracker (evaluate --reregister: the same alignment),
predicted, predicted.csv's ``expected_mm`` (the model's error and each pose's own, the tracker's
noise in it: pincal.identify.pose_noise). Goals: observed over expected RMS within 0.8-1.25, and
90-98% of the held-out poses within ``expected_p95_mm``.

Run: python benchmarks/uncertainty.py [--seeds 20] [--cache DIR] [--robots scara4 gantry4]
     python benchmarks/uncertainty.py --task [--seeds 20] [--cache DIR] [--white-corners 0.05]
     python benchmarks/uncertainty.py --motoman PATH/TO/motoman-leica-right-A
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402

from pincal.identify.fine import fine_fit  # noqa: E402
from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.camera import Intrinsics  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.model.geometry import rigid_fit as rigid_align  # noqa: E402
from pincal.model.observations import CornerObservations  # noqa: E402
from pincal.model.parameters import ParameterMap  # noqa: E402
from pincal.model.placement import Mount  # noqa: E402
from pincal.model.predict import chain_model  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.accuracy import aligned_position_std  # noqa: E402
from pincal.pipeline import fit_outcome, intrinsics_prior  # noqa: E402

GOAL = (0.7, 1.4)
SEEN_SHARE = 0.9
"""z-scores along the directions that take at least this share of their precision from the
data (:func:`seen_z`)."""
ARMS = (("offset7", 0), ("panda", 20), ("ur5", 20), ("scara4", 30), ("gantry4", 30))
"""(robot, random poses added to the sweeps): the arms, the SCARA and the gantry."""


def one(root: Path, name: str, n_random: int, seed: int) -> dict:
    sim = simulated(root, name, seed, n_random=n_random)
    spec = robot(name)
    opts = FitOptions()
    fo = fit_outcome(spec.urdf, sim / "captures", opts)
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    Q = np.array(list(t["heldout"].values()))
    centre = fo.observations.board.centre()

    def board_centres(x):  # root frame [m]
        kin_x, _, G, _ = fo.model.state(x)
        T = kin_x.forward(Q) @ G
        return T[:, :3, :3] @ centre + T[:, :3, 3]

    # observed board-centre error after the root alignment
    Pa = board_centres(fo.fine.x)
    Tb = actual.forward(Q) @ np.array(t["tool_T_board"])
    Pb = Tb[:, :3, :3] @ centre + Tb[:, :3, 3]
    A = rigid_align(Pa, Pb)
    observed = np.linalg.norm(Pa @ A[:3, :3].T + A[:3, 3] - Pb, axis=1)
    # predicted std of the same points
    free = fo.fine.free
    Jp = np.empty((len(Q), 3, len(free)))
    for k, i in enumerate(free):
        e = np.zeros_like(fo.fine.x)
        e[i] = 1e-6
        Jp[:, :, k] = (board_centres(fo.fine.x + e) - board_centres(fo.fine.x - e)) / 2e-6
    cov_p = Jp @ fo.fine.covariance @ np.transpose(Jp, (0, 2, 1))
    predicted_root = np.sqrt(np.trace(cov_p, axis1=1, axis2=2))
    predicted = aligned_position_std(Pa, Jp.reshape(-1, len(free)), fo.fine.covariance)
    # the equivalent truth: the same fit on noise-free corners of the true rig
    mount = Mount(t.get("mount", "eye-to-hand"))
    S_true, G_true = mount.from_report(t, "truth.json")
    truth_model = chain_model(actual, ParameterMap(actual.joint_names, mount=mount.name),
                              S_true, G_true, Intrinsics(np.array(t["K"]), np.array(t["dist"]),
                                                         tuple(t["image_size"])))
    obs = fo.data.observations
    pixels = truth_model.evaluate(np.zeros(truth_model.parameters.size), obs, jacobian=False)[0]
    clean = CornerObservations(obs.joint_values, obs.image_index, obs.board_points, pixels)
    # the reference: the fit's own map and start on noise-free corners, about the true
    # intrinsics; intrinsics the fit held (fixed) are held at the fit's values, and refined
    # ones carry the same prior (centred on the truth here), so the same set is identifiable
    pm = fo.model.parameters
    x0 = np.array(fo.x_rough, float)
    true_intr = truth_model.intrinsics_ref
    prior = None
    if pm.has_intrinsics:
        sl = pm.slice("intrinsics")
        x0[sl] = fo.model.state(fo.fine.x)[3] - true_intr.vector()  # held ones: the fit's
        x0[np.intersect1d(free, np.arange(sl.start, sl.stop))] = 0.0  # refined: from the truth
        prior = intrinsics_prior(fo.observations, fo.model, opts)
    true_k = chain_model(fo.kin, pm, fo.model.sensor_ref, fo.model.target_ref, true_intr)
    # the fit's identifiable set is the reference's candidates: on noise-free corners the
    # weak directions would be judged again at a residual of zero and all be freed
    # and the same tolerance prior (every candidate with a width estimated, as in the fit)
    ref = fine_fit(true_k, clean, x0, replace(opts, robust=False), candidates=free,
                   prior=prior, tolerance=fo.fine.prior_widths)
    same_set = np.array_equal(ref.free, free)
    z = np.array([])
    if same_set:
        est, eq = np.array(fo.fine.x, float), np.array(ref.x, float)
        if pm.has_intrinsics:  # intrinsics compared as values (their references differ)
            est[sl] = fo.model.state(fo.fine.x)[3]
            eq[sl] = true_k.state(ref.x)[3]
        z = seen_z(est[free] - eq[free], fo.fine.covariance,
                   None if fo.fine.prior_widths is None else fo.fine.prior_widths[free])
    return {"observed": observed, "predicted": predicted, "predicted_root": predicted_root,
            "z": z, "same_set": same_set,
            "sigma_px": fo.fine.sigma_px}


def seen_z(d: np.ndarray, C: np.ndarray, widths: np.ndarray | None) -> np.ndarray:
    """z-scores of an estimate's difference d from the equivalent truth along the directions
    the data see. With the tolerance prior P (1 / widths^2; none where inf) the posterior
    precision is C^-1 = D + P, D what the corners (and the intrinsics' prior) give; in C's
    whitened frame M = C^1/2 D C^1/2 = I - C^1/2 P C^1/2 has eigenvalues in [0, 1], each its
    direction's share of precision from the data. Both fits sit at the prior's centre along
    what the prior alone bounds (their z near 0 whatever the std; a placement merged with a
    joint's tilt carries that std), so the z-scores are u_k^T C^-1/2 d for the eigenvectors u_k
    with a share of at least SEEN_SHARE: each N(0, share_k) when C is honest."""
    w, V = np.linalg.eigh(C)
    keep = w > 1e-14 * w.max()  # a direction C gives no variance: no z-score along it
    w, V = w[keep], V[:, keep]
    half, ihalf = V * np.sqrt(w), V / np.sqrt(w)  # C = half half^T, whitened: ihalf^T d
    P = np.zeros(len(d)) if widths is None else np.where(np.isfinite(widths),
                                                         1.0 / np.square(widths), 0.0)
    share, U = np.linalg.eigh(np.eye(len(w)) - half.T @ (P[:, None] * half))
    return U[:, share >= SEEN_SHARE].T @ (ihalf.T @ d)


TASK_GOAL = (0.8, 1.25)
TASK_ARMS = (("offset7", 0), ("panda", 20), ("ur5", 20), ("scara4", 30))


def _target_points(kin, Q, rep_or_truth: dict, mount: str, centre) -> np.ndarray:
    """The carried target's centre in the root frame (N, 3) [m]: the board's centre on the tool
    (eye-to-hand), the camera's centre (eye-in-hand), by a chain and its placements."""
    F = kin.forward(Q)
    if mount == "eye-in-hand":
        T = F @ np.array(rep_or_truth["tool_T_camera"])
        return T[:, :3, 3]
    T = F @ np.array(rep_or_truth["tool_T_board"])
    return T[:, :3, :3] @ centre + T[:, :3, 3]


def _image_of_centre(kin, Q, placements: dict, mount: str, centre, K, dist) -> np.ndarray:
    """The board's centre in the image (N, 2) [px] by a chain, its placements and a camera."""
    from pincal.model.camera import project

    F = kin.forward(Q)
    if mount == "eye-in-hand":
        C = np.linalg.inv(F @ np.array(placements["tool_T_camera"]))  # camera_T_base
        T = C @ np.array(placements["base_T_board"])
        T = np.broadcast_to(T, (len(Q), 4, 4)) if T.ndim == 2 else T
    else:
        T = np.array(placements["camera_T_base"]) @ F @ np.array(placements["tool_T_board"])
    p = T[:, :3, :3] @ centre + T[:, :3, 3]
    return project(p, Intrinsics(np.array(K), np.array(dist), (1, 1)).vector())


def task_one(root: Path, work: Path, name: str, n_random: int, seed: int, mount: str,
             white: float | None = None, fit_args: tuple = ()) -> dict:
    """One rig: fit and predict as a user runs them, the truth's errors at the task poses
    (``white``: the fit's corners the truth's plus white noise of this std [px],
    benchmarks/_white.py)."""
    import csv

    sys.path.insert(0, str(Path(__file__).parent))
    from _product import run

    from pincal.commands.predict import predict, read_task
    from pincal.model.calibration import Calibration

    sim = simulated(root, name, seed, n_random=n_random, mount=mount)
    out = work / f"{name}-{mount}-{seed}"
    task = work / f"{name}-{mount}-{seed}-task.csv"
    lines = (sim / "heldout" / "joints.csv").read_text().splitlines()
    task.write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:]]) + "\n")
    runner = (None if white is None else
              [str(Path(__file__).parent / "_white.py"), repr(float(white))])
    r = run(["fit", name, str(sim / "captures"), "-o", str(out), "--overwrite", *fit_args],
            runner=runner)
    if r["rc"] not in (0, 3):
        raise RuntimeError(f"fit {name}: {r['stderr'][-600:]}")
    pred = out / "predicted.csv"
    r = run(["predict", name, str(task), "--calibration", str(out / "report.json"),
             "--point", "target", "-o", str(pred)])
    if r["rc"] != 0:
        raise RuntimeError(f"predict {name}: {r['stderr'][-600:]}")
    with pred.open() as fh:
        rows = list(csv.DictReader(fh))
    tool_mm = np.array([float(row["tool_mm"]) for row in rows])
    target_px = np.array([float(row["target_px"]) for row in rows])
    rep = json.loads((out / "report.json").read_text())
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    cal = KinematicModel.from_urdf(out / rep["model_file"], rep["tool_frame"])
    _, Q = read_task(task, cal)
    board = read_board(rep)
    centre = board.centre()
    Pc = _target_points(cal, Q, rep, mount, centre)
    Pt = _target_points(actual, Q, t, mount, centre)
    A = rigid_align(Pc, Pt)
    e = Pc @ A[:3, :3].T + A[:3, 3] - Pt  # (N, 3) [m]
    observed = np.linalg.norm(e, axis=1) * 1e3
    # z-scores along each pose's principal axes of its predicted covariance (the API's)
    _, _, acc, _ = predict(robot(name).urdf, task, Calibration.load(out / "report.json"),
                           "target")
    lam, V = np.linalg.eigh(acc.tool_cov)
    z = (np.einsum("nkj,nk->nj", V, e) / np.sqrt(np.maximum(lam, 1e-30))).ravel()
    z = z[np.repeat(lam.max(axis=1), 3) > 0]
    # the model's own pixel error at the task poses: the board's centre in the image
    uv_c = _image_of_centre(cal, Q, rep, mount, centre, rep["intrinsics"]["K"],
                            rep["intrinsics"]["dist"])
    uv_t = _image_of_centre(actual, Q, t, mount, centre, t["K"], t["dist"])
    px = np.linalg.norm(uv_c - uv_t, axis=1)
    return {"observed": observed, "predicted": tool_mm, "z": z, "px": px,
            "px_predicted": target_px}


def rms(v) -> float:
    return float(np.sqrt(np.mean(np.asarray(v) ** 2)))


def read_board(rep: dict):
    from pincal.board import BoardSpec

    b = rep["board"]
    if b["type"] == "chessboard":
        return BoardSpec("chessboard", *b["inner_corners"], b["square_size"])
    return BoardSpec("charuco", b["squares"][0] - 1, b["squares"][1] - 1, b["square_size"],
                     b["marker_size"], b["dictionary"])


def main_task(args, root: Path) -> None:
    work = Path(tempfile.mkdtemp(prefix="pincal-task-"))
    print("the accuracy at task poses (the held-out configurations), pincal fit then pincal "
          "predict --point target, against the truth after the rigid alignment over them")
    print(f"{'robot':8s} {'mount':12s} {'seeds':>5s} {'observed [mm]':>13s} "
          f"{'predicted [mm]':>14s} {'ratio':>6s} {'z std':>6s} {'obs [px]':>9s} "
          f"{'pred [px]':>9s} {'ratio':>6s}")
    verdicts = []
    for name, n_random in [a for a in TASK_ARMS if a[0] in args.robots]:
        for mount in ("eye-to-hand", "eye-in-hand"):
            runs = [task_one(root, work, name, n_random, s, mount, args.white_corners,
                             tuple(args.fit_args.split()))
                    for s in range(1, args.seeds + 1)]
            o = np.concatenate([r["observed"] for r in runs])
            p = np.concatenate([r["predicted"] for r in runs])
            z = np.concatenate([r["z"] for r in runs])
            po = np.concatenate([r["px"] for r in runs])
            pp = np.concatenate([r["px_predicted"] for r in runs])
            ratio, zs, pratio = rms(o) / rms(p), float(np.std(z)), rms(po) / rms(pp)
            print(f"{name:8s} {mount:12s} {len(runs):5d} {rms(o):13.5f} {rms(p):14.5f} "
                  f"{ratio:6.2f} {zs:6.2f} {rms(po):9.5f} {rms(pp):9.5f} {pratio:6.2f}",
                  flush=True)
            lo, hi = TASK_GOAL
            verdicts += [(f"{name} {mount}: tool observed / predicted in {TASK_GOAL}",
                          lo <= ratio <= hi),
                         (f"{name} {mount}: z std in {TASK_GOAL}", lo <= zs <= hi),
                         (f"{name} {mount}: target_px observed / predicted in {TASK_GOAL}",
                          lo <= pratio <= hi)]
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


def main_motoman(args) -> None:
    import csv

    sys.path.insert(0, str(Path(__file__).parent))
    from _product import run
    from nongeometric import folds

    a = args.motoman
    urdf = a / "motoman_dual_leica.urdf"
    work = Path(tempfile.mkdtemp(prefix="pincal-task-motoman-"))
    obs, pred, inside, alarms = [], [], [], []
    print("Motoman MA1400, real tracker data: each fold's held-out poses as the task")
    for f, (train, test, n) in enumerate(folds(a, work / "folds", 5, 0)):
        out = work / f"fold{f}"
        r = run(["fit", str(urdf), str(train), "-o", str(out), "--overwrite"])
        if r["rc"] not in (0, 3):
            raise RuntimeError(r["stderr"][-600:])
        task = work / f"task{f}.csv"
        rows = (test / "points.csv").read_text().splitlines()
        header = rows[0].split(",")
        seen, lines = set(), ["id," + ",".join(header[5:])]
        for row in rows[1:]:
            c = row.split(",")
            if c[0] not in seen:
                seen.add(c[0])
                lines.append(",".join([c[0], *c[5:]]))
        task.write_text("\n".join(lines) + "\n")
        r = run(["predict", str(urdf), str(task), "--calibration", str(out / "report.json"),
                 "--point", "target", "-o", str(out / "predicted.csv")])
        if r["rc"] != 0:
            raise RuntimeError(r["stderr"][-600:])
        with (out / "predicted.csv").open() as fh:
            table = list(csv.DictReader(fh))
        tool = np.array([float(row["tool_mm"]) for row in table])
        per = np.array([float(row["expected_mm"]) for row in table])
        p95 = np.array([float(row["expected_p95_mm"]) for row in table])
        ev = out / "ev.json"
        r = run(["evaluate", str(urdf), str(test), "--calibration", str(out / "report.json"),
                 "--reregister", "-o", str(ev)])
        e = json.loads(ev.read_text())
        errs = np.array([i["position_mm_after"] for i in e["images"] if i["found"]])
        # the same session's rows at the placement held: no alarm is due
        r = run(["evaluate", str(urdf), str(test), "--calibration", str(out / "report.json"),
                 "-o", str(out / "ev_held.json")])
        alarms.append(r["rc"] == 3)
        obs.append(errs)
        pred.append(per)
        inside.append(errs <= p95)
        print(f"fold {f}: {n} poses, observed {np.sqrt(np.mean(errs ** 2)):.3f} mm RMS, "
              f"expected_mm {np.sqrt(np.mean(per ** 2)):.3f} (the model's part "
              f"{np.sqrt(np.mean(tool ** 2)):.3f}); within expected_p95_mm: "
              f"{np.mean(errs <= p95):.0%}", flush=True)
    o, p = np.concatenate(obs), np.concatenate(pred)
    ratio = np.sqrt(np.mean(o ** 2)) / np.sqrt(np.mean(p ** 2))
    lo, hi = TASK_GOAL
    held = float(np.mean(np.concatenate(inside)))
    print(f"observed / expected_mm RMS {ratio:.2f}: {'met' if lo <= ratio <= hi else 'MISSED'} "
          f"(goal {TASK_GOAL}); held-out poses within expected_p95_mm {held:.1%}: "
          f"{'met' if 0.90 <= held <= 0.98 else 'MISSED'} (goal 90-98%)")
    print(f"evaluate at the placement held (the fit's own session): exit 3 on {sum(alarms)} of "
          f"{len(alarms)} folds: {'met' if not any(alarms) else 'MISSED'} (goal: none)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", action="store_true",
                    help="the accuracy at task poses, through fit and predict (TASK_ARMS)")
    ap.add_argument("--motoman", type=Path, help="the motoman-leica-right-A folder")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--fit-args", default="", metavar="'ARGS'",
                    help="for --task: more options of pincal fit, e.g. '--hold-intrinsics'")
    ap.add_argument("--white-corners", type=float, default=None, metavar="SIGMA",
                    help="every detected corner moved to the truth's projection "
                         "plus white noise of SIGMA px (the fit's noise model made true)")
    ap.add_argument("--robots", nargs="*", default=[name for name, _ in ARMS],
                    help="which of " + ", ".join(name for name, _ in ARMS))
    args = ap.parse_args()
    tmp = None if args.cache else tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    if args.motoman:
        main_motoman(args)
        return
    if args.white_corners is not None:
        print(f"the corners detection found moved to the truth's projection plus white noise "
              f"of {args.white_corners:g} px (benchmarks/_white.py)")
    if args.task:  # its fits run as `python benchmarks/_white.py SIGMA fit ...`
        main_task(args, root)
        return
    if args.white_corners is not None:  # the fits run here, in this process
        from _white import patch

        patch(args.white_corners)
    print(f"{'arm':8s} {'seeds':>5s} {'observed RMS [mm]':>17s} {'predicted RMS [mm]':>18s} "
          f"{'ratio':>6s} {'z std':>6s} {'|z| > 3':>8s} {'sets differ':>11s}")
    verdicts = []
    for name, n_random in [a for a in ARMS if a[0] in args.robots]:
        runs = [one(root, name, n_random, s) for s in range(1, args.seeds + 1)]
        obs = np.concatenate([r["observed"] for r in runs])
        pred = np.concatenate([r["predicted"] for r in runs])
        z = np.concatenate([r["z"] for r in runs])
        ratio = np.sqrt(np.mean(obs ** 2)) / np.sqrt(np.mean(pred ** 2))
        root_rms = np.sqrt(np.mean(np.concatenate([r["predicted_root"] for r in runs]) ** 2))
        zs = float(np.std(z)) if z.size else float("nan")
        differ = sum(not r["same_set"] for r in runs)
        print(f"{name:8s} {len(runs):5d} {np.sqrt(np.mean(obs ** 2)) * 1e3:17.4f} "
              f"{np.sqrt(np.mean(pred ** 2)) * 1e3:18.4f} {ratio:6.2f} {zs:6.2f} "
              f"{np.mean(np.abs(z) > 3) * 100 if z.size else float('nan'):7.1f}% "
              f"{differ:11d}   (predicted in the root frame, unaligned: "
              f"{root_rms * 1e3:.4f} mm)", flush=True)
        verdicts.append((f"{name}: observed / predicted in {GOAL}", GOAL[0] <= ratio <= GOAL[1]))
        verdicts.append((f"{name}: z-score std in {GOAL}", GOAL[0] <= zs <= GOAL[1]))
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
