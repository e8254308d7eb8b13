"""Several sessions in one fit, against one folder of the same images and against one session.

The issue's capture, simulated: three sessions of the same 12 random joint configurations (no
sweeps), the camera and the board moved between sessions (``pincal simulate --sessions 3``:
20 mm and 2 degrees, 10 mm and 2 degrees), each session with 8 held-out poses of its own rig.
On the path a user runs (``python -m pincal``), per arm, mount and seed:

* ``sessions``: ``fit ROBOT s1/ s2/ s3/``;
* ``one folder``: the 36 images as one capture folder (what a user without sessions does);
* ``s3 alone``: the last session by itself (12 images);

each scored on the last session's held-out poses: the pixel RMS with the calibration's own
placements (``evaluate``: the report's are the last session's, or the one folder's), and the
robot-frame 3-D error of the board (eye-in-hand: of a board-sized grid on the camera) against
the truth, after the one rigid alignment a camera cannot see.

Goals: the sessions' fit at the noise (held-out RMS under 0.05 px, the renderer's floor), and a
3-D error below that of the last session alone (three sessions pin the kinematics better than
one); the one folder's figures show what a moved rig costs when it is not said.

``--unequal F1,F2,F3``: the sessions' noise multiplied by these factors (the grey-level noise
of the renders, ``simulate --session-noise``), each scored on the most precise session's
held-out poses: ``sessions`` (each weighed by its own noise), ``one level`` (``fit
--no-session-noise``) and ``best alone`` (the most precise session by itself). Goals: each
session's noise estimated in the ratio of the factors (within 20% of the first session's times
the factor), and the sessions' 3-D error no worse than the best session's alone.

    python benchmarks/sessions.py [--cache DIR] [--seeds 5] [--arms offset7,panda]
    python benchmarks/sessions.py --unequal 1,4,4 [--seeds 5]

``--motoman A/ --grid GRID/ [--half-b B/]``: real tracker sessions (the data sets
motoman-leica-right-A, August 2019, and motoman-leica-right-grid2019, February 2019, the tracker
placed metres and about 100 degrees apart; read by path, never copied). Five-fold
cross-validation on A by pose: each fold's held-out poses predicted (``evaluate --reregister``)
by A's other folds alone, with the grid as a second session (weighed by its own noise), and
with one noise level for both; with ``--half-b``, half B (the other half of August) predicted
the same way by all of A. Goals: the grid added no worse than A alone (B: <= 2.30 mm; A alone
2.252).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _product import run  # noqa: E402
from start import three_d_mm  # noqa: E402

from benchmarking import joined  # noqa: E402

NOISE_PX = 0.05
"""The sessions' held-out RMS goal [px]."""


def _fit(arm: str, folders: list[Path], out: Path) -> dict:
    r = run(["fit", arm, *map(str, folders), "-o", str(out), "--overwrite"])
    if r["rc"] not in (0, 3):
        raise RuntimeError(f"fit {arm} {folders}: {r['stderr'][-800:]}")
    rep = json.loads((out / "report.json").read_text())
    return {"rep": rep, "wall": r["wall"]}


def _heldout_px(arm: str, heldout: Path, out: Path) -> float:
    ev = out / "heldout.json"
    r = run(["evaluate", arm, str(heldout), "--calibration", str(out / "report.json"),
             "-o", str(ev)])
    if r["rc"] != 0:
        raise RuntimeError(f"evaluate {heldout}: {r['stderr'][-800:]}")
    return float(json.loads(ev.read_text())["after"]["px"]["rms"])


def one(root: Path, work: Path, arm: str, mount: str, seed: int) -> dict:
    sim = root / f"{arm}-{mount}-{seed}"
    if not (sim / "s3" / "truth" / "truth.json").exists():
        r = run(["simulate", arm, str(sim), "--sessions", "3", "--no-sweeps", "--random", "12",
                 "--heldout", "8", "--mount", mount, "--seed", str(seed)])
        if r["rc"] != 0:
            raise RuntimeError(f"simulate {arm}: {r['stderr'][-800:]}")
    folders = [sim / f"s{k}" / "captures" for k in (1, 2, 3)]
    last = sim / "s3"
    one_folder = work / f"{arm}-{mount}-{seed}-joined"
    if not one_folder.exists():
        joined(folders, one_folder)
    res = {"arm": arm, "mount": mount, "seed": seed}
    for label, given in (("sessions", folders), ("one folder", [one_folder]),
                         ("s3 alone", folders[2:])):
        out = work / f"{arm}-{mount}-{seed}-{label.replace(' ', '_')}"
        f = _fit(arm, given, out)
        res[label] = {"rms_px": f["rep"]["residuals_px"]["rms_after_all"],
                      "heldout_px": _heldout_px(arm, last / "heldout", out),
                      "mm": three_d_mm(last, out), "ok": f["rep"]["verdict"]["ok"],
                      "diagnosis": len(f["rep"]["diagnosis"]), "wall": f["wall"]}
    return res


def true_noise_px(sim: Path, observations: Path, k: int) -> float:
    """The detected corners' own noise [px, per coordinate] of session k of a fit: their
    distance from where the truth (its robot, camera and board) puts them."""
    from pincal.model.camera import Intrinsics
    from pincal.model.chain import KinematicModel
    from pincal.model.parameters import ParameterMap
    from pincal.model.placement import Mount
    from pincal.model.predict import chain_model
    from pincal.observe.record import Observations

    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    rec = Observations.read(observations).session_record(k)
    data = rec.chain_data(rec.joint_values(actual))
    mount = Mount(t["mount"])
    keys = mount.report_keys
    S, G = mount.from_report({keys[0]: t[keys[0]], keys[1]: t[keys[1]]}, "truth")
    intr = Intrinsics(np.array(t["K"]), np.array(t["dist"]), tuple(t["image_size"]))
    pm = ParameterMap(actual.joint_names, mount=t["mount"])
    r = chain_model(actual, pm, S, G, intr).residuals(pm.zeros(), data.observations)
    return float(np.sqrt(np.mean(r ** 2)))


def scored_at(out: Path, k: int, view: Path) -> Path:
    """OUT as session k saw the rig: its report.json with that session's placements on top (a
    copy in ``view``, beside the fit's model file)."""
    from pincal.model.calibration import Calibration

    rep = json.loads((out / "report.json").read_text())
    view.mkdir(parents=True, exist_ok=True)
    seen = Calibration(rep).at_session(rep["sessions"][k])
    (view / "report.json").write_text(json.dumps(seen.report))
    model = view / rep["model_file"]
    if not model.exists():
        model.symlink_to(out / rep["model_file"])
    return view


def unequal(root: Path, work: Path, arm: str, mount: str, seed: int, factors) -> dict:
    """One rig of sessions of unequal noise: the weighed fit, one noise level, the most precise
    session alone, scored on that session's held-out poses."""
    tag = "-".join(f"{f:g}" for f in factors)
    sim = root / f"{arm}-{mount}-{seed}-noise{tag}"
    k = len(factors)
    if not (sim / f"s{k}" / "truth" / "truth.json").exists():
        r = run(["simulate", arm, str(sim), "--sessions", str(k), "--no-sweeps", "--random",
                 "12", "--heldout", "8", "--mount", mount, "--seed", str(seed),
                 "--session-noise", ",".join(f"{f:g}" for f in factors)])
        if r["rc"] != 0:
            raise RuntimeError(f"simulate {arm}: {r['stderr'][-800:]}")
    folders = [sim / f"s{i}" / "captures" for i in range(1, k + 1)]
    best = int(np.argmin(factors))
    ref = sim / f"s{best + 1}"
    res = {"arm": arm, "mount": mount, "seed": seed}
    for label, given, extra in (("sessions", folders, []),
                                ("one level", folders, ["--no-session-noise"]),
                                ("best alone", [folders[best]], [])):
        out = work / f"{arm}-{mount}-{seed}-{tag}-{label.replace(' ', '_')}"
        r = run(["fit", arm, *map(str, given), "-o", str(out), "--overwrite", *extra])
        if r["rc"] not in (0, 3):
            raise RuntimeError(f"fit {arm} {given}: {r['stderr'][-800:]}")
        rep = json.loads((out / "report.json").read_text())
        scored = out if len(given) == 1 else scored_at(out, best, out.parent / (out.name + "-v"))
        res[label] = {"mm": three_d_mm(ref, scored), "ok": rep["verdict"]["ok"],
                      "noise": [(s.get("noise") or {}).get("sigma")
                                for s in rep.get("sessions") or []]}
        if label == "sessions":
            res["true_noise"] = [true_noise_px(sim / f"s{i + 1}", out / "observations.json", i)
                                 for i in range(k)]
    return res


def main_unequal(args, root: Path, work: Path) -> None:
    factors = [float(v) for v in args.unequal.split(",")]
    print(f"sessions of noise x {', '.join(f'{f:g}' for f in factors)} (grey levels), scored "
          "on the most precise session's held-out poses: robot-frame 3-D error [mm]; each "
          "session's own noise [px]")
    print(f"{'arm':8} {'mount':12} {'seed':>4}  {'sessions':>9} {'one level':>9} "
          f"{'best alone':>10}  own noise [px]")
    results = []
    for item in args.arms.split(","):
        arm, mount = item.split(":")
        for seed in range(1, args.seeds + 1):
            r = unequal(root, work, arm, mount, seed, factors)
            results.append(r)
            print(f"{arm:8} {mount:12} {seed:4d}  {r['sessions']['mm']:9.4f} "
                  f"{r['one level']['mm']:9.4f} {r['best alone']['mm']:10.4f}  "
                  + " ".join(f"{v:.4f}" for v in r["sessions"]["noise"]) + "  (true "
                  + " ".join(f"{v:.4f}" for v in r["true_noise"]) + ")", flush=True)
    ratios = np.array([np.array(r["sessions"]["noise"]) / np.array(r["true_noise"])
                       for r in results])
    within = np.all(np.abs(ratios - 1) < 0.2, axis=1)
    better = sum(r["sessions"]["mm"] <= r["best alone"]["mm"] for r in results)
    one = sum(r["sessions"]["mm"] <= r["one level"]["mm"] for r in results)
    for lab in ("sessions", "one level", "best alone"):
        mm = np.array([r[lab]["mm"] for r in results])
        print(f"{lab:10}: 3-D median {np.median(mm):.4f} mm (worst {mm.max():.4f})")
    print(f"goal: each session's noise within 20% of its corners' true noise: {within.sum()} "
          f"of {len(results)} ({'met' if within.all() else 'MISSED'}); estimated over true, "
          "median per session: " + ", ".join(f"{v:.2f}" for v in np.median(ratios, axis=0)))
    print(f"goal: the sessions' 3-D error no worse than the best session alone: {better} of "
          f"{len(results)} ({'met' if better == len(results) else 'MISSED'}); no worse than "
          f"one noise level: {one} of {len(results)}")


def main_motoman(args, work: Path) -> None:
    from nongeometric import folds

    a, grid = args.motoman, args.grid
    urdf = a / "motoman_dual_leica.urdf"
    # (label, folders before A's, after it, flags): with --per-session the grid comes first,
    # so that A (August, the later session) is the last: the rig as it stands now, whose
    # kinematics calibrated.urdf and evaluate hold
    variants = (("A alone", [], [], []), ("A + grid", [], [grid], []),
                ("A + grid, one level", [], [grid], ["--no-session-noise"]),
                ("grid + A, per-session auto", [grid], [], ["--per-session", "auto"]))

    def predicted(train: Path, test: Path, before, after, flags, out: Path) -> dict:
        r = run(["fit", str(urdf), *map(str, before), str(train), *map(str, after), "-o",
                 str(out), "--overwrite", *flags])
        if r["rc"] not in (0, 3):
            raise RuntimeError(f"fit {train}: {r['stderr'][-800:]}")
        ev = out / "ev.json"
        r = run(["evaluate", str(urdf), str(test), "--calibration", str(out / "report.json"),
                 "--reregister", "-o", str(ev)])
        if r["rc"] != 0:
            raise RuntimeError(f"evaluate {test}: {r['stderr'][-800:]}")
        rep = json.loads((out / "report.json").read_text())
        return {"rms": json.loads(ev.read_text())["after"]["position_mm"]["rms"],
                "noise": [(s.get("noise") or {}) for s in rep.get("sessions") or []],
                "per_session": list((rep.get("per_session") or {}).get("joints") or [])}

    print("Motoman MA1400, real tracker data: held-out RMS [mm] (evaluate --reregister)")
    pooled = {v[0]: [] for v in variants}
    for f, (train, test, n) in enumerate(folds(a, work / "folds", 5, 0)):
        cells = []
        for label, before, after, flags in variants:
            r = predicted(train, test, before, after, flags,
                          work / f"fold{f}-{label.replace(' ', '_').replace(',', '')}")
            pooled[label].append((r["rms"], n))
            cells.append(f"{label} {r['rms']:.3f}"
                         + (f" ({', '.join(r['per_session']) or 'none'} per session)"
                            if "per-session" in label else ""))
            if label == "A + grid":
                noise = r["noise"]
        print(f"fold {f} ({n} poses): " + ", ".join(cells) + "; own noise "
              + ", ".join(f"{x['sigma']:.3f}" for x in noise) + " mm, kinematics disagree: "
              + ", ".join(str(x["kinematics_disagree"]) for x in noise), flush=True)
    rms = {k: float(np.sqrt(sum(r * r * n for r, n in v) / sum(n for _, n in v)))
           for k, v in pooled.items()}
    print("pooled over the folds: " + ", ".join(f"{k} {v:.3f} mm" for k, v in rms.items()))
    for label in rms:
        if label != "A alone":
            print(f"goal: the grid added no worse than A alone, {label}: "
                  f"{'met' if rms[label] <= rms['A alone'] else 'MISSED'} "
                  f"({rms[label] / rms['A alone']:.3f}x)")
    if args.half_b:
        for label, before, after, flags in variants:
            r = predicted(a, args.half_b, before, after, flags,
                          work / f"B-{label.replace(' ', '_').replace(',', '')}")
            print(f"half B predicted by {label}: {r['rms']:.3f} mm"
                  + (" (goal <= 2.30 mm: " + ("met" if r["rms"] <= 2.30 else "MISSED") + ")"
                     if label != "A alone" else ""))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--motoman", type=Path, help="the motoman-leica-right-A folder")
    ap.add_argument("--grid", type=Path, help="the motoman-leica-right-grid2019 folder")
    ap.add_argument("--half-b", type=Path, help="half B of August (a points capture folder)")
    ap.add_argument("--cache", type=Path, help="keep the simulated sets here")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default="offset7:eye-to-hand,panda:eye-in-hand")
    ap.add_argument("--unequal", metavar="F1,F2,...",
                    help="sessions of unequal noise: each one's noise times these factors")
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-sessions-"))
    work = Path(tempfile.mkdtemp(prefix="pincal-sessions-fits-"))
    if args.unequal:
        main_unequal(args, root, work)
        return
    if args.motoman:
        if not args.grid:
            ap.error("--motoman needs --grid")
        main_motoman(args, work)
        return
    labels = ("sessions", "one folder", "s3 alone")
    print(f"{'arm':8} {'mount':12} {'seed':>4}  " + "  ".join(
        f"{lab + ': fit/held-out px, 3-D mm':>36}" for lab in labels))
    results = []
    for item in args.arms.split(","):
        arm, mount = item.split(":")
        for seed in range(1, args.seeds + 1):
            r = one(root, work, arm, mount, seed)
            results.append(r)
            cells = [f"{r[lab]['rms_px']:8.3f} {r[lab]['heldout_px']:8.3f} {r[lab]['mm']:9.4f}"
                     f"{'' if r[lab]['ok'] else ' S'}{' D' if r[lab]['diagnosis'] else ''}"
                     for lab in labels]
            print(f"{arm:8} {mount:12} {seed:4d}  " + "  ".join(f"{c:>36}" for c in cells),
                  flush=True)
    print("(S: suspect, the fit failed a gate; D: the report has a diagnosis)")
    for lab in labels:
        h = np.array([r[lab]["heldout_px"] for r in results])
        mm = np.array([r[lab]["mm"] for r in results])
        print(f"{lab:11}: held-out RMS median {np.median(h):.3f} px (worst {h.max():.3f}), "
              f"3-D median {np.median(mm):.4f} mm (worst {mm.max():.4f}), "
              f"wall median {np.median([r[lab]['wall'] for r in results]):.1f} s")
    noise = all(r["sessions"]["heldout_px"] < NOISE_PX for r in results)
    better = sum(r["sessions"]["mm"] < r["s3 alone"]["mm"] for r in results)
    print(f"goal: the sessions' held-out RMS under {NOISE_PX} px in every run: "
          f"{'met' if noise else 'MISSED'}")
    print(f"goal: the sessions' 3-D error below the last session alone's: {better} of "
          f"{len(results)} runs ({'met' if better == len(results) else 'MISSED'})")


if __name__ == "__main__":
    main()
