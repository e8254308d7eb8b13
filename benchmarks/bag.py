"""A recording of 1000 frames through `python -m pincal fit`: wall time and peak memory of the
whole process tree (the recording is read one message at a time; detection holds at most two
chains of up to 8 frames per worker).

The Panda's sweeps and 930 random poses (rendered once, cached with --cache) are written as a
ROS 2 bag (mcap, mono8 frames, joint_states at 50 Hz, a frame mid-move every 4th move), then
fitted; the same captures as PNG files are fitted beside it. Accuracy: the Panda's sweeps and 30
random poses as PNG files and as a recording, each fit's held-out pixel error and robot-frame
3-D error on the set's 20 held-out poses (goal: the recording within 10% of the PNG files).

Run: python benchmarks/bag.py [--cache DIR] [--random N] [--format ros2-mcap|ros2-sqlite3|ros1]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _product import fit_command  # noqa: E402
from _sets import simulated  # noqa: E402
from fit import heldout_figures  # noqa: E402

from pincal.inputs.robots import robot  # noqa: E402
from pincal.pipeline import fit_outcome  # noqa: E402
from pincal.simulate.recording import recording_of_capture  # noqa: E402

GOAL_PEAK_MB = 1024.0
GOAL_ACCURACY_RATIO = 1.1
"""The recording's held-out px and 3-D error over the PNG folder's."""


def accuracy(root: Path, work: Path, seed: int, fmt: str) -> list:
    """Held-out px and 3-D error [mm] of the Panda's sweeps + 30 random poses, as PNG files and
    as a recording; returns the verdicts."""
    sim = simulated(root, "panda", seed, n_random=30)
    cap, moving = recording_of_capture(sim / "captures", work / "acc_bag", fmt)
    print(f"\naccuracy ({len(moving)} frames taken while moving in the recording):")
    print(f"  {'':10s} {'held-out px':>12s} {'3D [mm]':>9s}")
    figures = {}
    for label, c in (("png", sim / "captures"), ("bag", cap)):
        fo = fit_outcome(robot("panda").urdf, c)
        _, after, err3d, _ = heldout_figures(fo, sim)
        figures[label] = (after, err3d * 1e3)
        print(f"  {label:10s} {after:12.4f} {err3d * 1e3:9.4f}")
    (pa, pm), (ba, bm) = figures["png"], figures["bag"]
    return [(f"recording held-out px within {GOAL_ACCURACY_RATIO:g}x of the PNG files' "
             f"({ba:.4f} vs {pa:.4f})", ba <= GOAL_ACCURACY_RATIO * pa),
            (f"recording 3-D error within {GOAL_ACCURACY_RATIO:g}x of the PNG files' "
             f"({bm:.4f} vs {pm:.4f} mm)", bm <= GOAL_ACCURACY_RATIO * pm)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--random", type=int, default=930, help="random poses after the sweeps")
    ap.add_argument("--format", default="ros2-mcap", choices=("ros2-mcap", "ros2-sqlite3",
                                                               "ros1"))
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    sim = simulated(root, "panda", args.seed, n_random=args.random)
    work = Path(tmp.name) / "work"
    t0 = time.perf_counter()
    cap, moving = recording_of_capture(sim / "captures", work / "bag", args.format)
    size = sum(p.stat().st_size for p in (work / "bag").rglob("*") if p.is_file())
    print(f"recording: {args.format}, written in {time.perf_counter() - t0:.1f} s, "
          f"{size / 2 ** 30:.2f} GiB, {len(moving)} frames taken while moving")
    bag = fit_command("panda", cap, work / "fit_bag")
    png = fit_command("panda", sim / "captures", work / "fit_png")
    rb = json.loads((work / "fit_bag" / "report.json").read_text())
    rp = json.loads((work / "fit_png" / "report.json").read_text())
    n = len(rb["images"])
    left = sum(1 for i in rb["images"] if i["reason"].startswith("robot moving"))
    print(f"{'':10s} {'frames':>7s} {'detect':>7s} {'fit':>6s} {'wall':>7s} {'peak MB':>8s} "
          f"{'mean px':>8s}")
    for label, r, rep, k in (("bag", bag, rb, n), ("png", png, rp, len(rp["images"]))):
        s = r["seconds"]
        print(f"{label:10s} {k:7d} {s['detect']:7.1f} {s['rough'] + s['fine']:6.2f} "
              f"{r['wall']:7.1f} {r['peak_mb']:8.0f} {rep['residuals_px']['mean_after']:8.4f}")
    print(f"frames left out as 'robot moving': {left} of {len(moving)} taken while moving")
    verdicts = [(f"peak memory of the {n}-frame recording's fit < {GOAL_PEAK_MB:g} MB "
                 f"({bag['peak_mb']:.0f} MB)", bag["peak_mb"] < GOAL_PEAK_MB),
                ("every frame taken while moving left out", left == len(moving))]
    verdicts += accuracy(root, work, args.seed, args.format)
    print("\ngoals:")
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
