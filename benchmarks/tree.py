"""Trees in one fit (docs/spec.md 1f), on the path a user runs (``python -m pincal simulate``
and ``fit --validate``), per rig and seed, scored against the simulator's truth:

* ``g1-head``: the Unitree G1's torso camera (d435_link) seeing a board on each wrist, 17
  moving joints (waist 3, arms 14; the waist moves the camera and both wrists alike: held);
* ``g1-fixed``: the G1 with a camera fixed in front (the waist on both wrists' paths);
* ``baxter``: Baxter, a camera fixed in front seeing a board on each hand (14 joints);
* ``cell8``: a 6-axis arm carrying the camera, a two-axis positioner carrying the board.

Figures per rig (50 images, 20 held out):

* held-out px (mean and RMS; ``evaluate`` of heldout/ with the fit's placements) against a
  single-chain rig's at the same image noise: for a fixed camera each arm fitted apart from the
  same images (``tool_frame`` and its board alone, eye-to-hand); for a carried camera the fit's
  own in-sample mean (there is no single chain of such a rig). Goal: within 1.2x;
* each joint's zero offset against the truth in the fit's own terms
  (:mod:`pincal.simulate.truth`): z = (fit - truth*) / std over the free offsets, the fraction
  within 2 std (goal >= 90%) and z's std over every free parameter;
* observed over predicted error at the held-out poses: each row's board centre (in the root
  frame, or the carried sensor's frame), fit against truth after the best rigid alignment over
  the rows, RMS, over ``fit``'s predicted RMS there (``--point target``). Goal 0.7-1.4;
* for the G1's fixed camera, the waist's error against the truth from the tree fit against
  each arm fitted apart: the RMS over the waist's free parameters of (fit - truth*) [mm, mrad],
  of their stds, and of z. Goal: smaller;
* the fine stage's time (report.json seconds.fine). Goal: the 17-joint G1 with 50 images
  <= 1 s on 2 cores.

    python benchmarks/tree.py [--seeds 1,2,3] [--rigs g1-head,g1-fixed,baxter,cell8] [--cache DIR]

``--auto-speed [--poses N]``: ``fit --model auto`` timed on Baxter seen by a tracker (two
arms, 14 joints, 2 markers a hand, N = 250 poses, compliant in the truth), beside the geometric
fit. Goal: <= 15 s on 2 cores.

``--compliant C``: the G1 with its camera in front and every revolute joint compliant in the
truth (C rad/(N m) times the torque of the URDF's inertias, ``simulate --compliance``), fitted
``--model geometric``, ``compliance`` (the inertias' torques, a compliance per joint) and
``compliance`` on the URDF stripped of its inertias (one unknown point mass per segment) and
``auto``: held-out mean px of each, and the compliances against the truth (z within 3 std,
the share within 2). Goals: the terms within 3 std of the truth, held out at the noise.

``--compliant C --lateral``: the same with C of lateral compliance in the truth too
(``simulate --lateral C``), and ``--model lateral`` fitted (with the inertias and with point
masses); the lateral fit's terms against the truth.

``--tracker C [--poses 200 --heldout 100]``: the Justin anchor's kind of data, simulated: the
G1 seen by a tracker fixed in front (one marker on each hand, 0.05 mm per coordinate), every
revolute joint with C rad/(N m) of compliance about its axis and of lateral compliance across
it in the truth (``simulate --compliance C --lateral C``), fitted as the anchor's table is:
nominal (the placements alone), ``--params offsets``, geometric, ``--model compliance`` and
``--model lateral``, the last two also on the URDF stripped of its inertias (one unknown point
mass per segment, as the anchor's data have no CAD masses); held-out mean and RMS [mm] of
each, and the lateral fit's terms against the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _product import run  # noqa: E402

RIGS = {"g1-head": ("g1", []), "g1-fixed": ("g1", ["--sensor-frame", "world"]),
        "baxter": ("baxter", []), "cell8": ("cell8", [])}
WAIST = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")


def _urdf(name: str) -> Path:
    from pincal.inputs.robots import robot

    return robot(name).urdf


def _ok(res: dict, what: str) -> None:
    if res["rc"] not in (0, 3):
        raise SystemExit(f"{what} failed ({res['rc']}): {res['stderr'][-2000:]}")


def _evaluate(name: str, folder: Path, report: Path, out: Path) -> dict:
    _ok(run(["evaluate", name, str(folder), "--calibration", str(report), "-o", str(out)]),
        "evaluate")
    return json.loads(out.read_text())


def _observed_over_predicted(name: str, fit: Path, truth: dict, heldout: Path) -> tuple:
    """(observed RMS [mm], predicted RMS [mm]) of the held-out rows' board centres (module
    docstring)."""
    from pincal.identify.accuracy import PointSpec
    from pincal.model.chain import KinematicModel
    from pincal.model.geometry import inverts, rigid_fit
    from pincal.outputs.report.accuracy import accuracy_at
    from pincal.pipeline import fit_outcome

    fo = fit_outcome(_urdf(name), observations=fit / "observations.json")
    tree = fo.observations.tree
    names = [t.name for t in tree.targets]
    Q, tgt = [], []
    for row in truth["heldout"].values():
        for t in row["targets"]:
            Q.append(row["joints"])
            tgt.append(names.index(t))
    Q, tgt = np.array(Q), np.array(tgt)
    frames = tree.frames
    act = KinematicModel.from_urdf(Path(truth["robot"]), frames[0], frames=frames[1:])
    act = act.with_corrections(np.array([truth["joint_corrections"][n] for n in act.joint_names]))
    cal, _, G_fit, _ = fo.model.state(fo.fine.x)
    G_true = {t["name"]: np.array(t["frame_T_board"]) for t in truth["targets"]}
    centre = np.array([b.centre() for b in fo.observations.boards])

    def points(kin, G_of):
        P = np.empty((len(Q), 3))
        for k, t in enumerate(tree.targets):
            rows = tgt == k
            if not rows.any():
                continue
            F = kin.forward(Q[rows], t.frame)
            if tree.carried:
                F = inverts(kin.forward(Q[rows], tree.sensor_frame)) @ F
            G = G_of(k)
            c = G[:3, :3] @ centre[k] + G[:3, 3]
            P[rows] = F[:, :3, :3] @ c + F[:, :3, 3]
        return P

    P_fit = points(cal, lambda k: G_fit[k])
    P_true = points(act, lambda k: G_true[names[k]])
    A = rigid_fit(P_fit, P_true)
    moved = P_fit @ A[:3, :3].T + A[:3, 3]
    observed = float(np.sqrt(np.mean(np.sum((moved - P_true) ** 2, axis=1)))) * 1e3
    predicted = accuracy_at(fo, Q, PointSpec("target"), tgt).summary()["tool_rms_mm"]
    return observed, predicted, fo


def _single_chain(sim: Path, target: dict, root: Path) -> Path:
    """The tree's capture folder as one chain: ``tool_frame`` and that target's board alone
    (the same images, joints.csv and intrinsics images), eye-to-hand."""
    folder = root / f"single-{target['name']}"
    if folder.exists():
        return folder
    folder.mkdir(parents=True)
    for sub in ("images", "intrinsics"):
        if (sim / sub).exists():
            (folder / sub).symlink_to((sim / sub).resolve())
    (folder / "joints.csv").symlink_to((sim / "joints.csv").resolve())
    doc = yaml.safe_load((sim / "capture.yaml").read_text())
    one = {"board": target["board"], "camera": doc["camera"], "tool_frame": target["frame"]}
    (folder / "capture.yaml").write_text(yaml.safe_dump(one, sort_keys=False))
    return folder


def _waist_errors(pe) -> tuple[float, float, float, int]:
    """(RMS error against the truth [mm or mrad], RMS of std [mm or mrad], RMS of z, count)
    over the waist's free parameters, each fit against its own equivalent truth."""
    sel = [i for i, n in enumerate(pe["names"]) if n.split(".")[0] in WAIST]
    if not sel:
        return float("nan"), float("nan"), float("nan"), 0
    e, s, z = (pe["estimate"] - pe["truth"])[sel], pe["std"][sel], pe["z"][sel]
    return (float(np.sqrt(np.mean(e ** 2))) * 1e3, float(np.sqrt(np.mean(s ** 2))) * 1e3,
            float(np.sqrt(np.mean(z ** 2))), len(sel))


def one_rig(label: str, seed: int, cache: Path) -> dict:
    from pincal.pipeline import fit_outcome
    from pincal.simulate.truth import offset_name, parameter_errors

    name, flags = RIGS[label]
    sim = cache / f"{label}-s{seed}"
    if not (sim / "truth" / "truth.json").exists():
        _ok(run(["simulate", name, str(sim), "--seed", str(seed), *flags]), "simulate")
    fit = cache / f"fit-{label}-s{seed}"
    res = run(["fit", name, str(sim / "captures"), "--validate", str(sim / "heldout"), "-o",
               str(fit), "--overwrite"])
    _ok(res, "fit")
    rep = json.loads((fit / "report.json").read_text())
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    ev = _evaluate(name, sim / "heldout", fit / "report.json", cache / f"ev-{label}-s{seed}.json")
    observed, predicted, fo = _observed_over_predicted(name, fit, truth, sim / "heldout")
    pe = parameter_errors(fo.model, fo.fine.x, fo.fine.free, fo.fine.covariance,
                          fo.data.observations, truth, prior=fo.fine.prior,
                            prior_scale=fo.fine.prior_scale)
    offsets = {offset_name(fo.kin, k) for k in range(fo.kin.n)}
    z_off = np.array([z for n, z in zip(pe["names"], pe["z"], strict=True) if n in offsets])
    out = {"rig": label, "seed": seed, "rc": res["rc"], "joints": fo.kin.n,
           "images": len({i["image"].rsplit("@", 1)[0] for i in rep["images"]}),
           "fine_s": rep["seconds"]["fine"], "fit_wall_s": res["wall"],
           "held_mean_px": ev["after"]["px"]["mean"], "held_rms_px": ev["after"]["px"]["rms"],
           "sigma_px": rep["residuals_px"]["sigma_px"],
           "in_sample_mean_px": rep["residuals_px"]["mean_after"],
           "offsets_free": len(z_off), "offsets_within2": float(np.mean(np.abs(z_off) < 2)),
           "z_std": float(np.std(pe["z"])), "truth_residual_px": pe["residual_px"],
           "observed_mm": observed, "predicted_mm": predicted}
    out["waist_tree"] = _waist_errors(pe) if "g1" in label else None
    if not (rep.get("sensor_frame")):  # a fixed camera: each arm fitted apart
        singles = []
        for t in truth["targets"]:
            one = _single_chain(sim / "captures", {**t, "board": next(
                x["board"] for x in yaml.safe_load((sim / "captures" / "capture.yaml")
                                                   .read_text())["targets"]
                if x["name"] == t["name"])}, cache / f"single-{label}-s{seed}")
            held = _single_chain(sim / "heldout", {**t, "board": next(
                x["board"] for x in yaml.safe_load((sim / "heldout" / "capture.yaml")
                                                   .read_text())["targets"]
                if x["name"] == t["name"])}, cache / f"single-held-{label}-s{seed}")
            # the held-out folder gives K and dist
            hdoc = yaml.safe_load((held / "capture.yaml").read_text())
            hdoc["camera"] = yaml.safe_load((sim / "heldout" / "capture.yaml")
                                            .read_text())["camera"]
            (held / "capture.yaml").write_text(yaml.safe_dump(hdoc, sort_keys=False))
            sfit = cache / f"fit-{label}-s{seed}-{t['name']}"
            r1 = run(["fit", name, str(one), "-o", str(sfit), "--overwrite"])
            _ok(r1, "fit of one arm")
            ev1 = _evaluate(name, held, sfit / "report.json",
                            cache / f"ev-{label}-s{seed}-{t['name']}.json")
            fo1 = fit_outcome(_urdf(name), observations=sfit / "observations.json")
            pe1 = parameter_errors_single(fo1, truth, t)
            singles.append({"target": t["name"], "held_mean_px": ev1["after"]["px"]["mean"],
                            "held_rms_px": ev1["after"]["px"]["rms"],
                            "waist": _waist_errors(pe1) if pe1 is not None else None})
        out["singles"] = singles
    return out


def parameter_errors_single(fo, truth: dict, target: dict):
    """parameter_errors of one arm's fit (eye-to-hand, one target), against the same truth:
    the tree's truth written as that chain's (camera_T_base, tool_T_board)."""
    from pincal.simulate.truth import parameter_errors

    return parameter_errors(fo.model, fo.fine.x, fo.fine.free, fo.fine.covariance,
                            fo.data.observations, truth, target["name"], prior=fo.fine.prior,
                            prior_scale=fo.fine.prior_scale)


def _bare_g1(cache: Path) -> Path:
    """The G1's URDF stripped of its inertias (what one unknown point mass per segment is
    for), written once into ``cache``."""
    import re

    bare = cache / "g1_bare.urdf"
    if not bare.exists():
        bare.write_text(re.sub(r"<inertial>.*?</inertial>", "", _urdf("g1").read_text(),
                               flags=re.S))
    return bare


def _term_scores(fit: Path, sim: Path, model: str) -> dict:
    """The non-geometric terms of a G1 fit (its observations.json, refitted with ``model``)
    against the simulator's truth: {terms, within3, within2, max_z}."""
    from pincal.options import FitOptions
    from pincal.pipeline import fit_outcome
    from pincal.simulate.truth import parameter_errors

    fo = fit_outcome(_urdf("g1"), observations=fit / "observations.json",
                     opts=FitOptions(model=model))
    truth = json.loads((sim / "truth" / "truth.json").read_text())
    pe = parameter_errors(fo.model, fo.fine.x, fo.fine.free, fo.fine.covariance,
                          fo.data.observations, truth, prior=fo.fine.prior,
                            prior_scale=fo.fine.prior_scale)
    z = np.array([v for n, v in zip(pe["names"], pe["z"], strict=True)
                  if n.startswith(("compliance.", "lateral."))])
    return {"terms": len(z), "within3": float(np.mean(np.abs(z) < 3)),
            "within2": float(np.mean(np.abs(z) < 2)), "max_z": float(np.abs(z).max())}


def compliant(seed: int, c: float, cache: Path, lateral: bool = False) -> dict:
    """One seed of ``--compliant`` (module docstring); ``lateral``: C of lateral compliance in
    the truth too, and the lateral fits."""
    sim = cache / f"g1-compliant{'-lateral' if lateral else ''}-s{seed}"
    if not (sim / "truth" / "truth.json").exists():
        _ok(run(["simulate", "g1", str(sim), "--seed", str(seed), "--sensor-frame", "world",
                 "--compliance", str(c), *(["--lateral", str(c)] if lateral else [])]),
            "simulate")
    bare = _bare_g1(cache)
    out = {"seed": seed}
    fits = [("geometric", "g1", "geometric"), ("compliance", "g1", "compliance"),
            ("point masses", str(bare), "compliance")]
    if lateral:
        fits += [("lateral", "g1", "lateral"), ("lateral, point masses", str(bare), "lateral")]
    fits.append(("auto", "g1", "auto"))
    scored = "lateral" if lateral else "compliance"
    for label, urdf, model in fits:
        fit = cache / (f"fit-compliant{'-lateral' if lateral else ''}-s{seed}-"
                       f"{label.replace(' ', '_').replace(',', '')}")
        _ok(run(["fit", urdf, str(sim / "captures"), "--validate", str(sim / "heldout"), "-o",
                 str(fit), "--overwrite", "--model", model]), "fit")
        rep = json.loads((fit / "report.json").read_text())
        out[label] = rep["accuracy"]["validation"]["mean_px"]
        if label == "auto":
            out["auto_chose"] = rep["model"].get("auto", {}).get("chosen")
        if label == scored:
            out.update(_term_scores(fit, sim, scored),
                       sigma_px=rep["residuals_px"]["sigma_px"])
    return out


TRACKER_FITS = (("nominal", "g1", None), ("offsets", "g1", "offsets"),
                ("geometric", "g1", "geometric"), ("compliance", "g1", "compliance"),
                ("lateral", "g1", "lateral"), ("compliance, point masses", "bare", "compliance"),
                ("lateral, point masses", "bare", "lateral"))
"""``--tracker``: (label, URDF: the G1's or stripped of its inertias, --model or --params)."""


def tracker(seed: int, c: float, cache: Path, poses: int, heldout: int) -> dict:
    """One seed of ``--tracker`` (module docstring): held-out mean and RMS [mm] per fit, the
    terms against the truth for the lateral fit with inertias."""
    sim = cache / f"g1-tracker-s{seed}"
    if not (sim / "truth" / "truth.json").exists():
        _ok(run(["simulate", "g1", str(sim), "--seed", str(seed), "--sensor-frame", "world",
                 "--observations", "points", "--markers", "1", "--random", str(poses),
                 "--heldout", str(heldout), "--compliance", str(c), "--lateral", str(c)]),
            "simulate")
    bare = _bare_g1(cache)
    out = {"seed": seed}
    for label, urdf, how in TRACKER_FITS:
        fit = cache / f"fit-tracker-s{seed}-{label.replace(' ', '_').replace(',', '')}"
        flags = (["--params", "offsets"] if how == "offsets" else
                 ["--model", how] if how else [])
        res = run(["fit", str(bare) if urdf == "bare" else "g1", str(sim / "captures"),
                   "--validate", str(sim / "heldout"), "-o", str(fit), "--overwrite", *flags])
        _ok(res, "fit")
        val = json.loads((fit / "report.json").read_text())["accuracy"]["validation"]
        out[label] = ((val["classic_mean_mm"], float("nan")) if how is None  # no RMS kept
                      else (val["mean_mm"], val["rms_mm"]))
        if label == "lateral":
            out.update(_term_scores(fit, sim, "lateral"))
    return out


def auto_speed(seed: int, cache: Path, poses: int) -> dict:
    """``fit --model auto`` of Baxter (two arms, 14 joints) seen by a tracker, 2 markers a
    hand, ``poses`` poses and 20 held out, its joints compliant in the truth (3e-4 rad/(N m)):
    the whole command's wall time and peak memory, the fine stage's and the choice's time
    (report.json seconds), the model chosen and the held-out RMS, beside the geometric fit's."""
    sim = cache / f"auto-baxter-{seed}-{poses}"
    if not (sim / "truth" / "truth.json").exists():
        r = run(["simulate", "baxter", str(sim), "--sensor-frame", "world", "--observations",
                 "points", "--markers", "2", "--random", str(poses), "--heldout", "20",
                 "--seed", str(seed), "--compliance", "3e-4"])
        if r["rc"] != 0:
            raise RuntimeError(r["stderr"][-800:])
    out = {}
    for model in ("geometric", "auto"):
        fit = cache / f"auto-fit-{seed}-{poses}-{model}"
        r = run(["fit", "baxter", str(sim / "captures"), "-o", str(fit), "--overwrite",
                 "--model", model, "--validate", str(sim / "heldout")])
        if r["rc"] not in (0, 3):
            raise RuntimeError(r["stderr"][-800:])
        rep = json.loads((fit / "report.json").read_text())
        out[model] = {"wall": r["wall"], "peak_mb": r["peak_mb"], "rc": r["rc"],
                      "auto_s": rep["seconds"].get("auto", 0.0), "fine_s": rep["seconds"]["fine"],
                      "kind": rep["model"]["kind"],
                      "held_mm": rep["accuracy"]["validation"]["rms_mm"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--auto-speed", action="store_true",
                    help="time fit --model auto on a two-arm tree seen by a tracker (Baxter, "
                         "--poses poses, default 250) instead of the rigs")
    ap.add_argument("--compliant", type=float, metavar="C",
                    help="the compliant G1 (module docstring) instead of the rigs")
    ap.add_argument("--lateral", action="store_true",
                    help="--compliant: lateral compliance C in the truth too, and the lateral "
                         "fits")
    ap.add_argument("--tracker", type=float, metavar="C",
                    help="the G1 seen by a tracker, C rad/(N m) of joint and lateral compliance "
                         "in its truth (module docstring) instead of the rigs")
    ap.add_argument("--poses", type=int, default=200, help="--tracker: poses captured")
    ap.add_argument("--heldout", type=int, default=100, help="--tracker: poses held out")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--rigs", default=",".join(RIGS))
    ap.add_argument("--cache", help="keep the simulated rigs here (default: a temporary folder)")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    rigs = args.rigs.split(",")
    tmp = None
    if args.cache:
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory()
        cache = Path(tmp.name)
    if args.auto_speed:
        n = args.poses if args.poses != 200 else 250
        print(f"Baxter, a tracker, {n} poses: python -m pincal fit --model auto (2 cores)")
        worst = 0.0
        for seed in seeds:
            r = auto_speed(seed, cache, n)
            g, a = r["geometric"], r["auto"]
            worst = max(worst, a["wall"])
            print(f"seed {seed}: auto {a['wall']:.1f} s wall (choice {a['auto_s']:.1f} s, fine "
                  f"{a['fine_s']:.2f} s, {a['peak_mb']:.0f} MB), chose {a['kind']}, held-out "
                  f"{a['held_mm']:.4f} mm; geometric {g['wall']:.1f} s, {g['held_mm']:.4f} mm",
                  flush=True)
        print(f"goal: auto on the two-arm tree <= 15 s: {'met' if worst <= 15 else 'MISSED'} "
              f"(worst {worst:.1f} s)")
        if tmp is not None:
            tmp.cleanup()
        return 0
    if args.tracker:
        labels = [f[0] for f in TRACKER_FITS]
        print("held-out mean / rms [mm] per fit; lateral's terms within 3 / 2 std of the truth")
        print("seed  " + "  ".join(labels))
        rows = []
        for seed in seeds:
            r = tracker(seed, args.tracker, cache, args.poses, args.heldout)
            rows.append(r)
            print(f"{seed:4d}  " + "  ".join(f"{r[k][0]:.4f}/{r[k][1]:.4f}" for k in labels)
                  + f"   {r['terms']} terms: {r['within3']:.0%} / {r['within2']:.0%} "
                  f"(max |z| {r['max_z']:.2f})", flush=True)
        print("mean  " + "  ".join(f"{np.mean([r[k][0] for r in rows]):.4f}" for k in labels))
        if tmp is not None:
            tmp.cleanup()
        return 0
    if args.compliant:
        lat = ("  lateral  lateral, point masses" if args.lateral else "")
        print(f"seed  held-out mean [px]: geometric  compliance  point masses{lat}  auto (chose)"
              f"   {'lateral' if args.lateral else 'compliance'} fit's terms within 3 std / 2 "
              "std (max |z|)")
        for seed in seeds:
            r = compliant(seed, args.compliant, cache, args.lateral)
            more = (f"  {r['lateral']:.4f}  {r['lateral, point masses']:.4f}" if args.lateral
                    else "")
            print(f"{seed:4d}  {r['geometric']:.4f}  {r['compliance']:.4f}  "
                  f"{r['point masses']:.4f}{more}  {r['auto']:.4f} ({r['auto_chose']})   "
                  f"{r['terms']} terms: {r['within3']:.0%} / {r['within2']:.0%} "
                  f"({r['max_z']:.2f}); sigma {r['sigma_px']:.4f} px", flush=True)
        if tmp is not None:
            tmp.cleanup()
        return 0
    rows = []
    for label in rigs:
        for seed in seeds:
            r = one_rig(label, seed, cache)
            rows.append(r)
            print(json.dumps(r), flush=True)
    print()
    print("rig        seed joints images fine[s] held mean/rms [px] reference mean [px] ratio "
          "offsets<2std  z std  obs/pred [mm]   waist error [mm|mrad] tree | each arm apart")
    for r in rows:
        if r.get("singles"):
            ref = np.mean([s["held_mean_px"] for s in r["singles"]])
            ref_what = "apart"
        else:
            ref, ref_what = r["in_sample_mean_px"], "in-sample"
        waist = ""
        if r.get("waist_tree") and r.get("singles"):
            w = r["waist_tree"]
            waist = (f"{w[0]:.4f} (std {w[1]:.4f}, z {w[2]:.2f}) | "
                     + ", ".join(f"{s['waist'][0]:.4f} (std {s['waist'][1]:.4f}, z "
                                 f"{s['waist'][2]:.2f})" for s in r["singles"] if s["waist"]))
        print(f"{r['rig']:10s} {r['seed']:4d} {r['joints']:6d} {r['images']:6d} "
              f"{r['fine_s']:7.3f} {r['held_mean_px']:8.4f}/{r['held_rms_px']:.4f} "
              f"{ref:8.4f} ({ref_what}) {r['held_mean_px'] / ref:5.2f} "
              f"{r['offsets_within2']:6.2f} ({r['offsets_free']:2d}) {r['z_std']:5.2f} "
              f"{r['observed_mm']:.4f}/{r['predicted_mm']:.4f}="
              f"{r['observed_mm'] / r['predicted_mm']:.2f} "
              f"{waist}")
    print()
    for label in rigs:
        mine = [r for r in rows if r["rig"] == label]
        ratio = np.sqrt(np.mean([r["observed_mm"] ** 2 for r in mine])) / np.sqrt(
            np.mean([r["predicted_mm"] ** 2 for r in mine]))
        within = np.mean([r["offsets_within2"] for r in mine])
        fine = max(r["fine_s"] for r in mine)
        print(f"{label}: observed/predicted over seeds {ratio:.2f} (goal 0.7-1.4: "
              f"{'met' if 0.7 <= ratio <= 1.4 else 'MISSED'}); offsets within 2 std "
              f"{within:.0%} (goal >= 90%: {'met' if within >= 0.9 else 'MISSED'}); fine stage "
              f"max {fine:.3f} s")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
