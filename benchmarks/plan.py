"""Planned poses against random ones: the held-out error after adding N poses to the
paper's sweeps.

Per arm (simulate's defaults, seed 1): fit the paper's protocol alone; then plan N more poses
with that fit's report.json (``pincal plan``: the default workspace criterion, and D-optimal),
and as baselines N poses drawn at random
from the same visible candidates (``plan --strategy random``) and simulate's own N random poses
(every joint within +-40 degrees of home, kept when visible). Each set is rendered on the same
rig (same seed: same robot, camera, board and held-out poses), fitted, and evaluated on the base
set's 20 held-out poses: mean pixel error and robot-frame board-corner error against the truth.
Goal: the planned poses cut the 3D error by >= 20% against the random ones.

Run: python benchmarks/plan.py [-n 20] [--seeds 1,2,3] [--cache DIR] [--arms offset7,panda,ur5]

``--task``: poses planned for the task, on the path a user runs (``pincal plan --task task.csv
--target-mm T --point target``, the task the base set's 20 held-out configurations, T 0.6 of
the predicted RMS tool_mm there after the paper's sweeps), against D-optimal, workspace and
random plans with the same count: each set rendered on the same rig, fitted, and the carried
target's actual error at the task poses against the truth (after the rigid alignment over
them, as predict removes it). Then the count: a task plan of 2.5x as many poses (no target)
is rendered once, and fits on its first k rows find the least k whose actual task error is at
or below T, against the count plan's predicted_mm says. Goals: the task plan's actual error at
most 0.8x D-optimal's; the predicted count within +-30% of the true one.

Run: python benchmarks/plan.py --task [--seeds 1,2,3] [--arms offset7,panda,ur5] [-n 40]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402
from fit import heldout_figures  # noqa: E402

from pincal.inputs.robots import robot  # noqa: E402
from pincal.options import FitOptions, PlanOptions  # noqa: E402
from pincal.outputs.fit_files import write_outputs  # noqa: E402
from pincal.outputs.report.accuracy import predicted_accuracy  # noqa: E402
from pincal.pipeline import fit_outcome  # noqa: E402
from pincal.plan.poses import plan  # noqa: E402


def run_arm(name: str, seed: int, n: int, mount: str, root: Path, work: Path) -> dict:
    """{label: held-out 3D error [m]} for one arm and seed; prints a row per set."""

    spec = robot(name)
    kw = {"mount": mount}
    base = simulated(root, name, seed, **kw)
    fo = fit_outcome(spec.urdf, base / "captures", FitOptions())
    fit_dir = work / f"{name}-{seed}-fit"
    write_outputs(fo, FitOptions(), spec.urdf, fit_dir, figures=False)
    rows = [("paper sweeps only", fo)]
    truth = json.loads((base / "truth" / "truth.json").read_text())
    key = "camera_T_base" if mount == "eye-to-hand" else "tool_T_camera"
    for strategy in ("workspace", "d-optimal", "random"):
        csv = work / f"{name}-{seed}-{strategy}.csv"
        plan(spec.urdf, base / "captures" / "capture.yaml", fit_dir / "report.json", csv,
             PlanOptions(n=n, seed=seed, strategy=strategy))
        sim = simulated(root, name, seed, extra_poses=str(csv), **kw)
        t = json.loads((sim / "truth" / "truth.json").read_text())
        assert t[key] == truth[key] and t["heldout"] == truth["heldout"], "the rig changed"
        skipped = [k for k in t["skipped"] if k["image"].startswith("plan_")]
        assert not skipped, f"planned poses not visible: {skipped}"
        rows.append((LABELS[strategy].format(n=n), fit_outcome(spec.urdf, sim / "captures",
                                                           FitOptions())))
    sim = simulated(root, name, seed, n_random=n, **kw)
    rows.append((f"+{n} random (simulate --random)",
                 fit_outcome(spec.urdf, sim / "captures", FitOptions())))
    figs = {}
    for label, f in rows:
        _, a, e3, _ = heldout_figures(f, base)
        figs[label] = e3
        acc = predicted_accuracy(f.model, f.fine, f.data.observations.joint_values)
        std = acc["tool_position_std_m"]["mean"]
        print(f"{name:8s} {seed:4d} {label:34s} {len(f.data.rows):6d} {a:13.3f} "
              f"{e3 * 1e3:8.4f} {std * 1e3:14.4f}", flush=True)
    return figs


LABELS = {"workspace": "+{n} planned (workspace)", "d-optimal": "+{n} planned (D-optimal)",
          "random": "+{n} random of the same candidates"}


def _task_error_mm(sim: Path, out: Path, task: Path) -> float:
    """The carried target's actual error at the task poses [mm RMS] of the fit in OUT, against
    the truth, after the rigid alignment over them."""
    from uncertainty import _target_points, read_board

    from pincal.inputs.task import read_task
    from pincal.model.chain import KinematicModel
    from pincal.model.geometry import rigid_fit as rigid_align

    rep = json.loads((out / "report.json").read_text())
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    cal = KinematicModel.from_urdf(out / rep["model_file"], rep["tool_frame"])
    _, Q = read_task(task, cal)
    centre = read_board(rep).centre()
    Pc = _target_points(cal, Q, rep, rep["mount"], centre)
    Pt = _target_points(actual, Q, t, rep["mount"], centre)
    A = rigid_align(Pc, Pt)
    return float(np.sqrt(np.mean(np.sum((Pc @ A[:3, :3].T + A[:3, 3] - Pt) ** 2, 1))) * 1e3)


def _first_rows(captures: Path, k: int, dst: Path) -> Path:
    """captures/ with only the first k planned rows (plan_*) of its joints.csv."""
    import shutil

    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for name in ("capture.yaml",):
        shutil.copy(captures / name, dst / name)
    for name in ("images", "intrinsics"):
        if (captures / name).exists():
            (dst / name).symlink_to(captures / name)
    lines = (captures / "joints.csv").read_text().splitlines()
    planned = [ln for ln in lines[1:] if ln.startswith("plan_")]
    keep = set(planned[:k])
    (dst / "joints.csv").write_text("\n".join([lines[0]] + [ln for ln in lines[1:] if not
                                               ln.startswith("plan_") or ln in keep]) + "\n")
    return dst


def run_task(name: str, seed: int, n_max: int, mount: str, root: Path, work: Path) -> dict:
    """One arm and seed of --task (the module docstring)."""
    import csv as csvmod

    from _product import run

    base = simulated(root, name, seed, mount=mount)
    fit_dir = work / f"{name}-{seed}-taskfit"
    r = run(["fit", name, str(base / "captures"), "-o", str(fit_dir), "--overwrite"])
    assert r["rc"] in (0, 3), r["stderr"][-500:]
    task = work / f"{name}-{seed}-task.csv"
    lines = (base / "heldout" / "joints.csv").read_text().splitlines()
    task.write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:]]) + "\n")
    cap = base / "captures" / "capture.yaml"
    common = ["--capture", str(cap), "--calibration", str(fit_dir / "report.json"),
              "--no-collision-check", "--seed", str(seed)]
    probe = work / f"{name}-{seed}-now.csv"
    r = run(["predict", name, str(task), "--calibration", str(fit_dir / "report.json"),
             "--point", "target", "-o", str(probe)])
    assert r["rc"] == 0, r["stderr"][-500:]
    with probe.open() as fh:
        now = float(np.sqrt(np.mean([float(row["tool_mm"]) ** 2
                                     for row in csvmod.DictReader(fh)])))
    target = 0.6 * now
    res = {"target_mm": target, "now_mm": now}
    plans = {}
    csv = work / f"{name}-{seed}-task-plan.csv"
    r = run(["plan", name, *common, "--task", str(task), "--point", "target", "--target-mm",
             f"{target:.9g}", "-n", str(n_max), "-o", str(csv)])
    assert r["rc"] == 0, r["stderr"][-500:]
    k = len((csv).read_text().splitlines()) - 1
    plans["task"] = csv
    for strategy in ("d-optimal", "workspace", "random"):
        other = work / f"{name}-{seed}-{strategy}-plan.csv"
        r = run(["plan", name, *common, "--strategy", strategy, "-n", str(k), "-o", str(other)])
        assert r["rc"] == 0, r["stderr"][-500:]
        plans[strategy] = other
    for label, path in plans.items():
        sim = simulated(root, name, seed, mount=mount, extra_poses=str(path))
        out = work / f"{name}-{seed}-{label}-fit"
        r = run(["fit", name, str(sim / "captures"), "-o", str(out), "--overwrite"])
        assert r["rc"] in (0, 3), r["stderr"][-500:]
        res[label] = _task_error_mm(sim, out, task)
    res["count"] = k
    # the true count: a longer task plan rendered once, fits on its first rows
    long_csv = work / f"{name}-{seed}-task-long.csv"
    r = run(["plan", name, *common, "--task", str(task), "--point", "target", "--target-mm",
             "1e-9", "-n", str(max(int(2.5 * k), k + 4)), "-o", str(long_csv)])
    assert r["rc"] == 0, r["stderr"][-500:]
    with long_csv.open() as fh:
        pred = [float(row["predicted_mm"]) for row in csvmod.DictReader(fh)]
    predicted_count = next((i + 1 for i, v in enumerate(pred) if v <= target), len(pred))
    sim = simulated(root, name, seed, mount=mount, extra_poses=str(long_csv))
    errors = {}

    def error_at(j):
        if j not in errors:
            out = work / f"{name}-{seed}-long-{j}"
            capj = _first_rows(sim / "captures", j, work / f"{name}-{seed}-cap-{j}")
            run(["fit", name, str(capj), "-o", str(out), "--overwrite"])
            errors[j] = _task_error_mm(sim, out, task)
        return errors[j]

    lo, hi = 0, len(pred)
    if error_at(hi) > target:
        true_count = None
    else:
        while hi - lo > 1:  # the least j whose actual error is at or below the target
            mid = (lo + hi) // 2
            if mid and error_at(mid) <= target:
                hi = mid
            else:
                lo = mid
        true_count = hi
    res.update(predicted_count=predicted_count, true_count=true_count, errors=errors)
    return res


def main_task(args, root: Path, work: Path) -> None:
    seeds = [int(v) for v in args.seeds.split(",")]
    print(f"{'arm':8s} {'seed':>4s} {'target':>8s} {'poses':>5s} {'task':>8s} "
          f"{'D-opt':>8s} {'workspace':>9s} {'random':>8s}  {'count pred/true':>15s}  [mm]")
    ratios, counts = [], []
    for name in args.arms.split(","):
        for seed in seeds:
            r = run_task(name, seed, args.n, args.mount, root, work)
            ratios.append(r["task"] / r["d-optimal"])
            tc = r["true_count"]
            if tc:
                counts.append(r["predicted_count"] / tc)
            print(f"{name:8s} {seed:4d} {r['target_mm']:8.5f} {r['count']:5d} {r['task']:8.5f} "
                  f"{r['d-optimal']:8.5f} {r['workspace']:9.5f} {r['random']:8.5f}  "
                  f"{r['predicted_count']:>7d}/{tc if tc else 'not reached':<7}", flush=True)
    ratio = float(np.mean(ratios))
    print(f"goal: the task plan's actual error at most 0.8x D-optimal's: mean ratio "
          f"{ratio:.2f} ({'met' if ratio <= 0.8 else 'MISSED'}; per rig "
          + ", ".join(f"{v:.2f}" for v in ratios) + ")")
    within = [abs(c - 1) <= 0.3 for c in counts]
    print(f"goal: the predicted count within +-30% of the true one: {sum(within)} of "
          f"{len(ratios)} rigs ({'met' if len(within) == len(ratios) and all(within) else 'MISSED'}"
          "; predicted / true " + ", ".join(f"{c:.2f}" for c in counts) + ")")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", action="store_true", help="plans for the task poses (docstring)")
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seeds", default="1", help="seeds of the rigs, e.g. 1,2,3 (default 1)")
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--arms", default="offset7,panda,ur5")
    ap.add_argument("--mount", default="eye-to-hand")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    work = Path(tmp.name)
    if args.task:
        main_task(args, root, work)
        return
    print(f"{'arm':8s} {'seed':>4s} {'poses':34s} {'images':>6s} {'held-out [px]':>13s} "
          f"{'3D [mm]':>8s} {'pred. std [mm]':>14s}")
    seeds = [int(v) for v in args.seeds.split(",")]
    n = args.n
    summary = []
    for name in args.arms.split(","):
        per_seed = [run_arm(name, seed, n, args.mount, root, work) for seed in seeds]
        mean = {k: float(np.mean([f[k] for f in per_seed])) for k in per_seed[0]}
        rnd = mean[LABELS["random"].format(n=n)]
        sim_rnd = mean[f"+{n} random (simulate --random)"]
        for crit in ("workspace", "d-optimal"):
            planned = mean[LABELS[crit].format(n=n)]
            summary.append(f"{name:8s} {crit:10s} mean 3D {planned * 1e3:.4f} mm over "
                           f"{len(seeds)} seed(s): {100 * (1 - planned / rnd):5.1f}% below random "
                           f"of the same candidates ({rnd * 1e3:.4f}), "
                           f"{100 * (1 - planned / sim_rnd):5.1f}% below simulate's random "
                           f"({sim_rnd * 1e3:.4f})")
    print()
    print("\n".join(summary))


if __name__ == "__main__":
    main()
