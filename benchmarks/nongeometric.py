"""Non-geometric terms (--model) on real laser-tracker data, by k-fold cross-validation.

The Yaskawa Motoman MA1400 set (``--motoman DIR``: the data set folder motoman-leica-right-A,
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

``--simulated`` (seeds 1 .. ``--seeds``): offset7 and the Panda, eye-to-hand images (40 random
poses, 10 held out), with the truth's compliance (1e-4 rad/(N m) on the first three joints, the
URDFs' inertias) and harmonics (std 0.3 mrad each), and the same rig and poses without them.
``--model full`` on the first against the geometric fit of the second: how many identifiable
terms lie within 2 std of the truth (compliance and harmonics apart: a cos q over a range about
zero is nearly a constant and a quadratic, which the joint offset and cos 2q share, so its true
value leaks into them once it is fixed), the held-out RMS, and the robot-frame 3-D board error
against the truth (its geometry at its actual joint values), after the rigid alignment a camera
cannot see: of the full model (its corrections at the readings plus its terms), and of its
geometric part alone (which differs from the truth's geometry by what the terms and the
geometry share: a harmonic's constant part is a joint offset). Goal: the full model within
1.1x of the geometric fit on the data without the terms.

    python benchmarks/nongeometric.py --motoman PATH/TO/motoman-leica-right-A
    python benchmarks/nongeometric.py --simulated [--seeds 3]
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


GEOMETRY_RATIO = 1.1


def _three_d_mm(sim: Path, rep: dict, terms: bool) -> float:
    """Held-out robot-frame 3-D board error [mm] against the truth (its geometry at its actual
    joint values, with its terms) of a report's model: its joint corrections, at the readings
    plus its terms (``terms``) or at the readings (its geometric part alone)."""
    from pincal.inputs.captures import read_capture
    from pincal.model.calibration import Calibration
    from pincal.model.chain import KinematicModel
    from pincal.model.geometry import rigid_fit
    from pincal.model.terms import TermSet

    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    nominal = KinematicModel.from_urdf(rep["robot"], rep["tool_frame"])
    cal = nominal.with_corrections(Calibration(rep).joint_corrections(nominal))
    held = read_capture(sim / "heldout")
    Q = held.joint_table[:, cal.column_indices(list(held.joint_header), "heldout")]

    def at(entry, q):
        if not (entry or {}).get("terms"):
            return q
        ts = TermSet.from_dict(entry, nominal)
        return q + ts.deltas(nominal, q, np.array([x["value"] for x in entry["terms"]]))

    board = held.board.object_points()
    Ta = cal.forward(at(rep.get("model") if terms else None, Q)) @ np.array(rep["tool_T_board"])
    Tb = actual.forward(at(t.get("model"), Q)) @ np.array(t["tool_T_board"])
    Pa = np.concatenate([board @ T[:3, :3].T + T[:3, 3] for T in Ta])
    Pb = np.concatenate([board @ T[:3, :3].T + T[:3, 3] for T in Tb])
    G = rigid_fit(Pa, Pb)
    return float(np.linalg.norm(Pa @ G[:3, :3].T + G[:3, 3] - Pb, axis=1).mean() * 1e3)


def simulated(seeds: int) -> None:
    from _sets import simulated as sim_set

    root = Path(tempfile.mkdtemp(prefix="pincal-nongeometric-sim-"))
    print(f"{'arm':8} {'seed':>4}  {'compl. in 2 std':>15} {'harm. in 2 std':>14}  "
          f"{'held-out px: full':>17} {'geo clean':>9} {'geo on terms':>12}  "
          f"{'3-D mm: full':>10} {'geom part':>10} {'geo clean':>9} {'ratio':>6}")
    ratios, zc, zh = [], [], []
    for arm in ("offset7", "panda"):
        for seed in range(1, seeds + 1):
            kw = dict(sweep_count=0, n_random=40, n_heldout=10)
            with_terms = sim_set(root, arm, seed, compliance=1e-4, harmonic=3e-4, **kw)
            clean = sim_set(root, arm, seed, **kw)
            res = {}
            for label, sim, model in (("full", with_terms, "full"),
                                      ("geo_terms", with_terms, "geometric"),
                                      ("geo_clean", clean, "geometric")):
                out = root / f"{arm}-{seed}-{label}"
                r = run(["fit", arm, str(sim / "captures"), "--validate", str(sim / "heldout"),
                         "--model", model, "-o", str(out), "--overwrite"])
                if r["rc"] not in (0, 3):
                    raise RuntimeError(f"{arm} {seed} {label}: {r['stderr'][-800:]}")
                res[label] = json.loads((out / "report.json").read_text())
            truth = {t["name"]: t["value"] for t in json.loads(
                (with_terms / "truth" / "truth.json").read_text())["model"]["terms"]}
            within = {"compliance": [], "harmonic": []}
            for t in res["full"]["model"]["terms"]:
                if t["identifiable"] and t["std"]:
                    z = abs(t["value"] - truth[t["name"]]) / t["std"]
                    within["compliance" if t["kind"] == "compliance" else "harmonic"].append(z)
            zc += within["compliance"]
            zh += within["harmonic"]
            g_full = _three_d_mm(with_terms, res["full"], terms=True)
            g_part = _three_d_mm(with_terms, res["full"], terms=False)
            g_clean = _three_d_mm(clean, res["geo_clean"], terms=False)
            ratios.append(g_full / g_clean)

            def share(z):
                return f"{sum(v < 2 for v in z)}/{len(z)}"

            val = {k: v["accuracy"]["validation"]["rms_px"] for k, v in res.items()}
            print(f"{arm:8} {seed:4d}  {share(within['compliance']):>15} "
                  f"{share(within['harmonic']):>14}  {val['full']:17.4f} {val['geo_clean']:9.4f} "
                  f"{val['geo_terms']:12.4f}  {g_full:10.4f} {g_part:10.4f} {g_clean:9.4f} "
                  f"{g_full / g_clean:6.3f}", flush=True)
    zc, zh, ratios = np.array(zc), np.array(zh), np.array(ratios)
    print(f"terms within 2 std of the truth: compliance {np.mean(zc < 2):.0%} of {len(zc)}, "
          f"harmonics {np.mean(zh < 2):.0%} of {len(zh)} (95% expected of unbiased estimates)")
    print(f"goal: the full model (geometry and terms, against the truth's) within "
          f"{GEOMETRY_RATIO}x of the geometric fit on the data without the terms: worst "
          f"{ratios.max():.3f}, median {np.median(ratios):.3f} "
          f"({'met' if ratios.max() <= GEOMETRY_RATIO else 'MISSED'})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--motoman", type=Path, help="the Motoman data set folder")
    ap.add_argument("--simulated", action="store_true")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models", default=",".join(MODELS))
    args = ap.parse_args()
    if args.simulated:
        simulated(args.seeds)
    if args.motoman is None:
        return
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
