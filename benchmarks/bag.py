"""A recording of 1000 frames through `python -m pincal fit`: wall time and peak memory of the
whole process tree (the recording is read one message at a time; detection holds at most two
frames per worker).

The Panda's sweeps and 930 random poses (rendered once, cached with --cache) are written as a
ROS 2 bag (mcap, mono8 frames, joint_states at 50 Hz, a frame mid-move every 4th move), then
fitted; the same captures as PNG files are fitted beside it.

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

from pincal.simulate import recording_of_capture  # noqa: E402

GOAL_PEAK_MB = 1024.0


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
    ok = bag["peak_mb"] < GOAL_PEAK_MB
    print(f"\ngoal: peak memory of the bag fit < {GOAL_PEAK_MB:g} MB: "
          f"{'met' if ok else 'MISSED'} ({bag['peak_mb']:.0f} MB)")


if __name__ == "__main__":
    main()
