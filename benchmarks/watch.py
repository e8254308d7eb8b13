"""pincal watch on the path a user runs: how long from a new image to watch.json counting it.

A simulated capture (the Panda, its sweeps and 30 random poses; cached with ``--cache``) is
fed into an empty folder one image a second (written whole under another name, then renamed,
then its joints.csv row appended), while ``python -m pincal watch ROBOT FOLDER/ -o OUT/
--no-page --task task.csv --target-mm 1e-9 --point target`` follows it (the task: 20 held-out
configurations; a target it never reaches, so that it follows every image). For each image,
the time from its row's append to the first watch.json whose per-image list has it fitted and
whose ``updated`` is later: the latency of one new image, with the fit from the last solution
and the new prediction at the task poses. The next poses are left out of the figure (watch
computes them when idle, after the status).

Goal: at most 0.5 s at 50 images (median over images 45-55), on 2 cores.

    python benchmarks/watch.py [--cache DIR] [--every 1.0] [--images 60]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sets import simulated  # noqa: E402

GOAL_S = 0.5


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--every", type=float, default=1.0, help="seconds between images")
    ap.add_argument("--images", type=int, default=60)
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-watch-sets-"))
    sim = simulated(root, "panda", 1, n_random=30)
    work = Path(tempfile.mkdtemp(prefix="pincal-watch-"))
    src, live, out = sim / "captures", work / "live", work / "out"
    (live / "images").mkdir(parents=True)
    shutil.copy(src / "capture.yaml", live / "capture.yaml")
    shutil.copytree(src / "intrinsics", live / "intrinsics")
    lines = (src / "joints.csv").read_text().splitlines()
    (live / "joints.csv").write_text(lines[0] + "\n")
    held = (sim / "heldout" / "joints.csv").read_text().splitlines()
    task = work / "task.csv"
    task.write_text("\n".join(["id" + held[0][len("image"):], *held[1:]]) + "\n")
    proc = subprocess.Popen([sys.executable, "-m", "pincal", "watch", "panda", str(live), "-o",
                             str(out), "--no-page", "--task", str(task), "--target-mm", "1e-9",
                             "--point", "target"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)  # its start: the libraries, the intrinsics images
    latencies = []
    try:
        for k, row in enumerate(lines[1:args.images + 1]):
            name = row.split(",")[0]
            shutil.copy(src / "images" / name, live / "images" / (name + ".part"))
            (live / "images" / (name + ".part")).rename(live / "images" / name)
            with open(live / "joints.csv", "a") as fh:
                fh.write(row + "\n")
            t0, wall0 = time.monotonic(), time.time()
            seen = None
            while time.monotonic() - t0 < 10.0:
                try:
                    w = json.loads((out / "watch.json").read_text())
                    ok = any(p["image"] == name and p["status"] != "waiting for its image"
                             for p in w.get("per_image", [])) and w["updated"] >= wall0
                    if ok or (k + 1 < 6 and w["images"] >= k + 1 and w["updated"] >= wall0):
                        seen = time.monotonic() - t0
                        break
                except (OSError, ValueError, KeyError):
                    pass
                time.sleep(0.005)
            latencies.append(np.nan if seen is None else seen)
            print(f"image {k + 1:3d} {name:12s} in watch.json after "
                  f"{'-' if seen is None else f'{seen:.3f}'} s", flush=True)
            time.sleep(max(args.every - (time.monotonic() - t0), 0.0))
    finally:
        proc.terminate()
        proc.communicate(timeout=60)
    lat = np.array(latencies)
    at50 = lat[44:55] if len(lat) >= 55 else lat[-10:]
    med = float(np.nanmedian(at50))
    print(f"latency at 50 images (median of images 45-55): {med:.3f} s, max "
          f"{np.nanmax(at50):.3f} s; over all: median {np.nanmedian(lat):.3f} s")
    print(f"goal: at most {GOAL_S} s at 50 images: {'met' if med <= GOAL_S else 'MISSED'}")


if __name__ == "__main__":
    main()
