"""pincal check over many seeds: how often it says valid on an unchanged rig, moved on a moved
camera, and changed on a changed robot, with 5, 10 and 20 check images.

Per seed: offset7 simulated from 30 random poses (no sweeps) and calibrated by ``pincal fit
--validate`` (10 held-out images, so that the check's yardstick is a held-out figure); then
new images (20, K and dist given) of the same seed's rig: unchanged; with the camera moved by
5 mm in a random direction and 1 degree about a random axis; and with the placement of one
joint between the second and the second-to-last (the first one's change is a camera move, the
last one's a board move: re-registration takes them up, and check rightly calls them moved)
changed by a translation of 0.05-0.5 mm or a rotation of 0.01-0.1 degrees, in a random
direction. Each folder is checked on its first 5, 10 and 20 images (``pincal.commands.check``,
the code ``pincal check`` runs).

Goals: valid on the unchanged rig >= 95% of the seeds; moved on the moved camera >= 95%;
changed on a joint moved by 0.5 mm or 0.1 degrees; the table prints how often each change is
caught and the smallest one caught 95% of the time. On the unchanged rig, how far the camera
and the board were re-registered against check.json's ``moved_std`` (the new rows' noise):
RMS of moved / moved_std over the seeds, goal within 0.7-1.4.

    python benchmarks/check.py [--cache DIR] [--seeds 20]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _product import run  # noqa: E402
from _sets import simulated  # noqa: E402

from pincal.commands.check import check  # noqa: E402
from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402

URDF = robot("offset7").urdf

GOAL = 0.95
COUNTS = (5, 10, 20)
MM = (0.05, 0.1, 0.2, 0.5)
DEG = (0.01, 0.02, 0.05, 0.1)


def unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def first(folder: Path, n: int, out: Path) -> Path:
    """A capture folder of the first n rows of ``folder`` (its images linked)."""
    if out.exists():
        return out
    out.mkdir(parents=True)
    lines = (folder / "joints.csv").read_text().splitlines()
    (out / "joints.csv").write_text("\n".join(lines[:n + 1]) + "\n")
    shutil.copy(folder / "capture.yaml", out / "capture.yaml")
    (out / "images").symlink_to((folder / "images").resolve())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, help="keep the simulated sets here")
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-check-"))
    work = Path(tempfile.mkdtemp(prefix="pincal-check-fits-"))
    new = dict(sweep_count=0, n_random=0, n_heldout=20, n_intrinsics=0)
    scenarios = ["same", "camera"] + [f"{v} mm" for v in MM] + [f"{v} deg" for v in DEG]
    verdicts = {(s, n): [] for s in scenarios for n in COUNTS}
    ratios = {n: [] for n in COUNTS}
    for seed in range(1, args.seeds + 1):
        sim = simulated(root, "offset7", seed, sweep_count=0, n_random=30, n_heldout=10)
        fit = work / f"fit-{seed}"
        r = run(["fit", "offset7", str(sim / "captures"), "-o", str(fit), "--validate",
                 str(sim / "heldout"), "--overwrite"])
        if r["rc"] not in (0, 3):
            raise RuntimeError(f"seed {seed}: fit failed: {r['stderr'][-800:]}")
        rng = np.random.default_rng([seed, 31])
        n_joints = KinematicModel.from_urdf(URDF, "flange").n
        moves = {"same": {}, "camera": {"camera_moved": tuple(np.r_[0.005 * unit(rng),
                                                                     np.radians(1) * unit(rng)])}}
        for v in MM:
            j = int(rng.integers(1, n_joints - 1))
            moves[f"{v} mm"] = {"joint_moved": (j, *(v * 1e-3 * unit(rng)), 0, 0, 0)}
        for v in DEG:
            j = int(rng.integers(1, n_joints - 1))
            moves[f"{v} deg"] = {"joint_moved": (j, 0, 0, 0, *(np.radians(v) * unit(rng)))}
        row = []
        for name, kw in moves.items():
            folder = simulated(root, "offset7", seed, **new, **kw) / "heldout"
            for n in COUNTS:
                sub = first(folder, n, work / f"{seed}-{name.replace(' ', '')}-{n}")
                c = check(URDF, sub, fit / "report.json")
                verdicts[(name, n)].append(c["verdict"])
                if name == "same":
                    ratios[n].append([c["moved"][b] / c["moved_std"][b]
                                      for b in ("camera_mm", "board_mm")])
            row.append(f"{name}: {'/'.join(verdicts[(name, n)][-1][0] for n in COUNTS)}")
        print(f"seed {seed:2d}  " + "  ".join(row), flush=True)
    print(f"\nverdicts over {args.seeds} seeds (v valid, m moved, c changed), with 5/10/20 "
          "check images:")
    print(f"{'scenario':12} {'want':8} " + " ".join(f"{n:>9}" for n in COUNTS))
    met = []
    for s in scenarios:
        want = "valid" if s == "same" else "moved" if s == "camera" else "changed"
        shares = [np.mean([v == want for v in verdicts[(s, n)]]) for n in COUNTS]
        goal = s in ("same", "camera", "0.5 mm", "0.1 deg")
        ok = [f >= GOAL for f in shares]
        if goal:
            met += ok
        print(f"{s:12} {want:8} " + " ".join(f"{100 * f:8.0f}%" for f in shares)
              + ("   goal >= 95%: " + " ".join("met" if o else "MISSED" for o in ok)
                 if goal else ""))
    for unit_, sizes in (("mm", MM), ("deg", DEG)):
        for n in COUNTS:
            caught = [v for v in sizes
                      if np.mean([x == "changed" for x in verdicts[(f"{v} {unit_}", n)]]) >= GOAL]
            print(f"smallest joint change caught 95% of the time with {n:2d} images: "
                  + (f"{min(caught)} {unit_}" if caught else f"none up to {sizes[-1]} {unit_}"))
    print("\nthe unchanged rig: RMS of moved / moved_std over the seeds (camera, board), with "
          "5/10/20 check images")
    cells, ok = [], []
    for n in COUNTS:
        r = np.sqrt(np.mean(np.square(ratios[n]), axis=0))
        cells.append(f"{r[0]:.2f}, {r[1]:.2f}")
        ok.append(bool(np.all((0.7 <= r) & (r <= 1.4))))
    met += ok
    print("   ".join(cells) + "   goal 0.7-1.4: " + " ".join("met" if o else "MISSED" for o in ok))
    print(f"\ngoals met: {sum(met)} of {len(met)}")


if __name__ == "__main__":
    main()
