"""Images as a real camera takes them (``simulate --realism``) against clean renders: detection
and the fit on the offset arm, the Panda and the UR5.

Each arm: the paper's sweeps plus 20 random poses, 20 held-out poses, seed 1, rendered clean and
with :class:`pincal.vision.render.Realism`'s defaults (defocus with distance, motion smear, a
light gradient and glare, signal-dependent noise, JPEG at 90, a cable across one board in ten).
Printed per set: boards found (of them, found again where the first fit put them after the search
missed them: ``again``, :mod:`pincal.observe.recovery`), the detected corners' error against the
truth (mean, 99th percentile, worst) [px], the RMS of that error over the corners detection's model
fit refined beside the RMS of their predicted std (``pixel_std``: equal if the corners are as
precise as their pixels allow), the fit's held-out mean pixel error and its robot-frame 3-D error
on the held-out poses [mm] (benchmarks/fit.py's measures) and the fit's own predicted relative tool
std [mm] (report.json's ``predicted_accuracy``: what its corners' noise allows); each set is fitted
the default way (K and dist calibrated from the images, then refined with the kinematics near that
estimate) and with ``--hold-intrinsics`` (K and dist held at calibrateCamera's estimate). Each
realistic set is compared with the clean set fitted the same way. Then the same with the robot
drawn (``simulate --draw-links``: the arm's links rendered from its collision meshes, hiding the
board where they pass in front of it; the board on a flange plate). Goal: on each arm, the 3-D
error on realistic images within 2x of the clean images' (with ``--seeds K``: seeds N .. N + K - 1,
judged on the mean 3-D error over them, as one seed's ratio of two small errors moves by tens of
percent from seed to seed).

Run: python benchmarks/realism.py [--cache DIR] [--seed N] [--seeds K]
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
from pincal.model.camera import Intrinsics, project  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.model.placement import Mount  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.accuracy import predicted_accuracy  # noqa: E402
from pincal.pipeline import fit_outcome  # noqa: E402
from pincal.vision.render import Realism  # noqa: E402

GOAL_RATIO = 2.0
ARMS = ("offset7", "panda", "ur5")


def corner_errors(fo, sim: Path) -> tuple[np.ndarray, np.ndarray]:
    """|detected - true| [px] of every corner of every used robot image (the true corners:
    the actual robot, camera and board of truth.json, projected with the true K and dist), and
    each corner's predicted std from detection's model fit [px] (NaN where not fitted)."""
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    mount = Mount(t["mount"])
    S, G = mount.from_report(t, "truth.json")
    intr = Intrinsics(np.array(t["K"]), np.array(t["dist"]), tuple(t["image_size"])).vector()
    obs = fo.observations
    out, std = [], []
    for rec in obs.images:
        if not rec.found:
            continue
        q = np.array(t["images"][rec.image])
        T = mount.compose(S, actual.forward(q[None]), G)[0]
        P = obs.board.object_points(rec.ids) @ T[:3, :3].T + T[:3, 3]
        out.append(np.linalg.norm(project(P, intr) - rec.pixels, axis=1))
        std.append(np.full(len(rec.ids), np.nan) if rec.pixel_std is None else rec.pixel_std)
    return np.concatenate(out), np.concatenate(std)


LOOKS = (("clean", False, False, False), ("clean, held K", False, True, False),
         ("realism", True, False, False), ("realism, held K", True, True, False),
         ("arm drawn, clean", False, False, True), ("arm drawn, clean, held K", False, True, True),
         ("arm drawn, realism", True, False, True),
         ("arm drawn, realism, held K", True, True, True))
"""(label, realistic, intrinsics held, links drawn) of each set of an arm."""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--seed", type=int, default=1, help="the first seed")
    ap.add_argument("--seeds", type=int, default=1,
                    help="seeds --seed, --seed + 1, ...: the goals are judged on the mean 3-D "
                         "error over them (one seed's ratio of two errors is a noisy figure)")
    args = ap.parse_args()
    tmp = None if args.cache else tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    seeds = list(range(args.seed, args.seed + args.seeds))
    print(f"{'set':40s} {'boards':>9s} {'again':>5s} {'corner mean':>11s} {'p99':>6s} "
          f"{'worst':>6s} {'RMS':>6s} {'pred':>6s} {'held-out px':>11s} {'3D [mm]':>8s} "
          f"{'pred 3D':>8s}")
    err3d: dict = {}  # (arm, look) -> 3-D error [mm] per seed
    std3d: dict = {}  # (arm, look) -> the fit's predicted relative tool std [mm] per seed
    for seed in seeds:
        for name in ARMS:
            spec = robot(name)
            for look, real, held, links in LOOKS:
                kw = {"draw_links": True} if links else {}
                sim = simulated(root, name, seed, n_random=20,
                                realism=Realism() if real else None, **kw)
                fo = fit_outcome(spec.urdf, sim / "captures",
                                 FitOptions(hold_intrinsics=True) if held else FitOptions())
                n = len(fo.observations.images)
                found = sum(r.found for r in fo.observations.images)
                again = sum(r.recovered for r in fo.observations.images)
                e, std = corner_errors(fo, sim)
                _, after, e3, _ = heldout_figures(fo, sim)
                err3d.setdefault((name, look), []).append(e3 * 1e3)
                s3 = predicted_accuracy(fo.model, fo.fine, fo.data.observations.joint_values)[
                    "tool_position_relative_std_m"]["mean"] * 1e3
                std3d.setdefault((name, look), []).append(s3)
                fitted = np.isfinite(std)
                rms = np.sqrt(np.mean(e[fitted] ** 2))
                pred = np.sqrt(np.mean(std[fitted] ** 2))
                label = f"{name}, {look}" + (f" (seed {seed})" if len(seeds) > 1 else "")
                print(f"{label:40s} {found:4d}/{n:<4d} {again:5d} {e.mean():11.3f} "
                      f"{np.percentile(e, 99):6.2f} {e.max():6.2f} {rms:6.3f} {pred:6.3f} "
                      f"{after:11.4f} {e3 * 1e3:8.4f} {s3:8.4f}", flush=True)
    mean = {k: float(np.mean(v)) for k, v in err3d.items()}
    smean = {k: float(np.mean(v)) for k, v in std3d.items()}
    over = f" (mean 3-D error over seeds {seeds[0]}-{seeds[-1]})" if len(seeds) > 1 else ""
    if len(seeds) > 1:
        print(f"\nratios per seed (realistic / clean 3-D error), then of the means{over}:")
        for name in ARMS:
            for look, clean in (("realism", "clean"), ("arm drawn, realism", "arm drawn, clean")):
                per = [a / b for a, b in zip(err3d[(name, look)], err3d[(name, clean)],
                                             strict=True)]
                print(f"  {name + ', ' + look:30s} "
                      + " ".join(f"{x:5.2f}x" for x in per)
                      + f"   mean {mean[(name, look)]:.4f} / {mean[(name, clean)]:.4f} mm = "
                        f"{mean[(name, look)] / mean[(name, clean)]:.2f}x")
    print(f"\nwhat the images allow{over}: the fits' own predicted relative tool std "
          "(report.json's predicted_accuracy), realistic / clean, against the observed ratio:")
    for name in ARMS:
        for look, clean in (("realism", "clean"), ("arm drawn, realism", "arm drawn, clean")):
            lim = smean[(name, look)] / smean[(name, clean)]
            obs = mean[(name, look)] / mean[(name, clean)]
            print(f"  {name + ', ' + look:30s} predicted {smean[(name, look)]:.4f} / "
                  f"{smean[(name, clean)]:.4f} mm = {lim:.2f}x; observed {obs:.2f}x "
                  f"({obs / lim:.2f} of it)")
    verdicts, notes = [], []
    for name in ARMS:
        for look, clean in (("realism", "clean"), ("arm drawn, realism", "arm drawn, clean")):
            ratio = mean[(name, look)] / mean[(name, clean)]
            verdicts.append((f"{name}: 3-D error on realistic images ({look}) within "
                             f"{GOAL_RATIO:g}x of clean{over} ({ratio:.2f}x)",
                             ratio <= GOAL_RATIO))
        for look, clean in (("realism, held K", "clean, held K"),
                            ("arm drawn, realism, held K", "arm drawn, clean, held K")):
            notes.append(f"{name}: {look} / {clean}: "
                         f"{mean[(name, look)] / mean[(name, clean)]:.2f}x; against the "
                         f"default clean fit: {mean[(name, look)] / mean[(name, clean[:-8])]:.2f}x")
    print(f"\nwith K held (--hold-intrinsics), for comparison{over}:")
    for text in notes:
        print(f"  {text}")
    print("\ngoals:")
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
