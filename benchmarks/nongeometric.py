"""Non-geometric terms (--model) on real laser-tracker data, by k-fold cross-validation.

The Yaskawa Motoman MA1400 set (``--motoman DIR``: ../shared/datasets/motoman-leica-right-A,
293 real poses of one reflector seen by a Leica tracker; LGPL-3.0-or-later, from
ctu-vras/multirobot-calibration, see its README; read by path, never copied): its rows split
into ``--folds`` seeded folds; for each fold and each model (geometric, compliance, harmonic,
full, auto), ``python -m pincal fit URDF TRAIN/ --validate TEST/ --model M`` on the other
folds, TRAIN and TEST capture folders written beside the benchmark's work. The held-out RMS
[mm] of every fold, pooled over the folds (the RMS of all held-out rows), and the largest
change of a joint origin against the nominal [mm, rad] (a model that bends the geometry to
fake the terms would show there).

Goals: held-out RMS <= 1.60 mm for full and auto (geometric 2.25 mm), with no joint origin
moved by more than 50 mm or 0.3 rad.

    python benchmarks/nongeometric.py --motoman ../shared/datasets/motoman-leica-right-A
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _product import run  # noqa: E402

GOAL_MM = 1.60
MAX_ORIGIN_M, MAX_ORIGIN_RAD = 0.05, 0.3
MODELS = ("geometric", "compliance", "harmonic", "full", "auto")


def folds(dataset: Path, work: Path, k: int, seed: int) -> list[tuple[Path, Path, int]]:
    """[(TRAIN/, TEST/, test rows)]: capture folders of the set's points.csv, split by pose."""
    lines = (dataset / "points.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    poses = sorted({r.split(",")[0] for r in rows})
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(poses))
    out = []
    for f in range(k):
        test = {poses[i] for i in order[f::k]}
        pair = []
        for name, inside in (("train", False), ("test", True)):
            d = work / f"fold{f}" / name
            d.mkdir(parents=True, exist_ok=True)
            shutil.copy(dataset / "capture.yaml", d / "capture.yaml")
            (d / "points.csv").write_text("\n".join(
                [header] + [r for r in rows if (r.split(",")[0] in test) == inside]) + "\n")
            pair.append(d)
        out.append((pair[0], pair[1], len(test)))
    return out


def origin_change(rep: dict) -> tuple[float, float]:
    """The largest translation [m] and rotation [rad] of a joint correction."""
    t = r = 0.0
    for p in rep["parameters"]:
        if p["kind"] != "joint":
            continue
        if p["component"].startswith("t"):
            t = max(t, abs(p["estimate"]))
        else:
            r = max(r, abs(p["estimate"]))
    return t, r


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--motoman", type=Path, required=True, help="the Motoman data set folder")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models", default=",".join(MODELS))
    args = ap.parse_args()
    urdf = args.motoman / "motoman_dual_leica.urdf"
    work = Path(tempfile.mkdtemp(prefix="pincal-nongeometric-"))
    split = folds(args.motoman, work, args.folds, args.seed)
    models = args.models.split(",")
    print(f"Motoman MA1400, {sum(n for *_, n in split)} poses, {args.folds}-fold "
          f"cross-validation (seed {args.seed}); held-out RMS [mm] per fold")
    print(f"{'model':11} " + " ".join(f"{'fold ' + str(f):>7}" for f in range(args.folds))
          + f" {'pooled':>8} {'geom part':>9} {'max origin':>14} {'rejected':>8} {'fine s':>7}"
          + (" chosen" if "auto" in models else ""))
    summary = {}
    for m in models:
        per, n_rows, geo, t_max, r_max, rej, fine, chosen = [], [], [], 0.0, 0.0, [], [], []
        for f, (train, test, _) in enumerate(split):
            out = work / f"fold{f}" / f"fit-{m}"
            r = run(["fit", str(urdf), str(train), "--validate", str(test), "--model", m,
                     "-o", str(out), "--overwrite"])
            if r["rc"] not in (0, 3):
                raise RuntimeError(f"{m} fold {f}: {r['stderr'][-800:]}")
            rep = json.loads((out / "report.json").read_text())
            val = rep["accuracy"]["validation"]
            per.append(val["rms_mm"])
            n_rows.append(val["rows"])
            geo.append(val.get("geometric_rms_mm", val["rms_mm"]))
            t, rr = origin_change(rep)
            t_max, r_max = max(t_max, t), max(r_max, rr)
            rej.append(sum(i["reason"].startswith("rejected") for i in rep["images"]))
            fine.append(rep["seconds"]["fine"])
            chosen.append(rep["model"]["kind"])
        per, n_rows = np.array(per), np.array(n_rows)
        pooled = float(np.sqrt((per ** 2 * n_rows).sum() / n_rows.sum()))
        pooled_geo = float(np.sqrt((np.array(geo) ** 2 * n_rows).sum() / n_rows.sum()))
        summary[m] = {"pooled": pooled, "t": t_max, "r": r_max, "fine": float(np.median(fine))}
        print(f"{m:11} " + " ".join(f"{v:7.3f}" for v in per) + f" {pooled:8.3f} "
              f"{pooled_geo:9.3f} {t_max * 1e3:7.1f} mm {r_max:.3f}"
              f" {int(np.sum(rej)):8d} {np.median(fine):7.3f}"
              + (" " + ",".join(chosen) if m == "auto" else ""), flush=True)
    print()
    for m in ("full", "auto"):
        if m not in summary:
            continue
        s = summary[m]
        ok = s["pooled"] <= GOAL_MM and s["t"] <= MAX_ORIGIN_M and s["r"] <= MAX_ORIGIN_RAD
        print(f"goal {m}: held-out {s['pooled']:.3f} mm <= {GOAL_MM} mm, origins within "
              f"{MAX_ORIGIN_M * 1e3:.0f} mm / {MAX_ORIGIN_RAD} rad: {'met' if ok else 'MISSED'}")
    if "geometric" in summary and "full" in summary:
        print(f"cost: fine stage {summary['full']['fine']:.3f} s with full, "
              f"{summary['geometric']['fine']:.3f} s geometric "
              f"({summary['full']['fine'] / summary['geometric']['fine']:.2f}x; goal <= 2x)")


if __name__ == "__main__":
    main()
