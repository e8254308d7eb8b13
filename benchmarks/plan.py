"""Planned poses against random ones (issue 8): the held-out error after adding N poses to the
paper's sweeps.

Per arm (simulate's defaults, seed 1): fit the paper's protocol alone; then plan N more poses
with that fit's report.json (D-optimal, ``pincal plan``), and as baselines N poses drawn at random
from the same visible candidates (``plan --strategy random``) and simulate's own N random poses
(every joint within +-40 degrees of home, kept when visible). Each set is rendered on the same
rig (same seed: same robot, camera, board and held-out poses), fitted, and evaluated on the base
set's 20 held-out poses: mean pixel error and robot-frame board-corner error against the truth.
Goal: the planned poses cut the 3D error by >= 20% against the random ones.

Run: python benchmarks/plan.py [-n 20] [--seed 1] [--cache DIR] [--arms offset7,panda,ur5]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402
from fit import heldout_figures  # noqa: E402

from pincal.fine import FitOptions  # noqa: E402
from pincal.pipeline import run_fit, write_outputs  # noqa: E402
from pincal.plan import PlanOptions, plan  # noqa: E402
from pincal.robots import robot  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--arms", default="offset7,panda,ur5")
    ap.add_argument("--mount", default="eye-to-hand")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    work = Path(tmp.name)
    print(f"{'arm':8s} {'poses':34s} {'images':>6s} {'held-out [px]':>13s} {'3D [mm]':>8s} "
          f"{'pred. std [mm]':>14s}")
    for name in args.arms.split(","):
        spec = robot(name)
        kw = {"mount": args.mount}
        base = simulated(root, name, args.seed, **kw)
        fo = run_fit(spec.urdf, base / "captures", FitOptions())
        rep = write_outputs(fo, FitOptions(), spec.urdf, work / f"{name}-fit", figures=False)
        rows = [("paper sweeps only", fo, rep)]
        truth = json.loads((base / "truth" / "truth.json").read_text())
        for strategy in ("d-optimal", "random"):
            csv = work / f"{name}-{strategy}.csv"
            plan(spec.urdf, base / "captures" / "capture.yaml",
                 work / f"{name}-fit" / "report.json", csv,
                 PlanOptions(n=args.n, seed=args.seed, strategy=strategy))
            sim = simulated(root, name, args.seed, extra_poses=str(csv), **kw)
            t = json.loads((sim / "truth" / "truth.json").read_text())
            assert t["camera_T_base" if args.mount == "eye-to-hand" else "tool_T_camera"] == \
                truth["camera_T_base" if args.mount == "eye-to-hand" else "tool_T_camera"]
            assert t["heldout"] == truth["heldout"], "the rig changed"
            skipped = [k for k in t["skipped"] if k["image"].startswith("plan_")]
            assert not skipped, f"planned poses not visible: {skipped}"
            f2 = run_fit(spec.urdf, sim / "captures", FitOptions())
            label = (f"+{args.n} planned (D-optimal)" if strategy == "d-optimal"
                     else f"+{args.n} random of the same candidates")
            rows.append((label, f2, None))
        sim = simulated(root, name, args.seed, n_random=args.n, **kw)
        rows.append((f"+{args.n} random (simulate --random)",
                     run_fit(spec.urdf, sim / "captures", FitOptions()), None))
        figs = {}
        for label, f, _ in rows:
            from pincal.pipeline import predicted_accuracy

            b, a, e3, _ = heldout_figures(f, base)
            figs[label] = e3
            std = predicted_accuracy(f)["tool_position_std_m"]["mean"]
            print(f"{name:8s} {label:34s} {len(f.used_images):6d} {a:13.3f} {e3 * 1e3:8.4f} "
                  f"{std * 1e3:14.4f}")
        planned = figs[f"+{args.n} planned (D-optimal)"]
        rnd = figs[f"+{args.n} random of the same candidates"]
        sim_rnd = figs[f"+{args.n} random (simulate --random)"]
        print(f"{name:8s} planned vs random: 3D error {100 * (1 - planned / rnd):.1f}% lower "
              f"(vs simulate's random poses: {100 * (1 - planned / sim_rnd):.1f}% lower)\n")


if __name__ == "__main__":
    main()
