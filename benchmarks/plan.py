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
from pincal.outputs.report.build import predicted_accuracy  # noqa: E402
from pincal.pipeline import fit_outcome, write_outputs  # noqa: E402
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seeds", default="1", help="seeds of the rigs, e.g. 1,2,3 (default 1)")
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--arms", default="offset7,panda,ur5")
    ap.add_argument("--mount", default="eye-to-hand")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    work = Path(tmp.name)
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
