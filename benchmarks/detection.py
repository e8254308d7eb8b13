"""Corner accuracy against the truth's projection, and detection throughput, on simulated sets.

For offset7 (the paper's protocol: 70 sweep images + 12 intrinsics images = 82 at 1920x1080),
the Panda and the UR5 (with 12 random poses added): simulate, detect, then compare every detected
corner with the projection of the true board corner through the true robot, camera and lens.
Goals: mean <= 0.1 px; 82 images in <= 5 s wall on a 2-core machine.

Run: python benchmarks/detection.py [--board charuco] [--seed N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from pincal.board import BoardSpec
from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.camera import project
from pincal.model.chain import KinematicModel
from pincal.observe.detection import detect_capture
from pincal.simulate.rig import SimulationOptions, simulate


def corner_errors(sim: Path, det) -> np.ndarray:
    t = json.loads((sim / "truth" / "truth.json").read_text())
    kin = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    cam, board_mount = np.array(t["camera_T_base"]), np.array(t["tool_T_board"])
    iv = np.concatenate([np.array(t["K"])[[0, 1, 0, 1], [0, 1, 2, 2]], t["dist"]])
    errs = []
    for r in det.images:
        if r.found:
            T = cam @ kin.forward(np.array(t["images"][r.image])[None])[0] @ board_mount
            pts = det.board.object_points(r.ids) @ T[:3, :3].T + T[:3, 3]
            errs.append(r.pixels - project(pts, iv))
    return np.vstack(errs)


GOAL_MEAN_PX = 0.1
"""Mean corner error against the truth [px]."""
GOAL_SECONDS = 5.0
"""Wall time of detecting the paper's 82 images on 2 cores [s]."""


def main():
    verdicts = []
    ap = argparse.ArgumentParser()
    ap.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    board = (BoardSpec("charuco", 9, 6, 0.03, 0.022, "DICT_5X5_100") if args.board == "charuco"
             else BoardSpec("chessboard", 9, 6, 0.03))
    print(f"board: {args.board} 9x6 inner corners, 30 mm; seed {args.seed}")
    print(f"{'arm':8s} {'images':>6s} {'detect [s]':>10s} {'[ms/img]':>8s} {'corners':>7s} "
          f"{'mean [px]':>9s} {'rms [px]':>8s} {'bias u,v [px]':>15s} {'fx err [px]':>11s}")
    with tempfile.TemporaryDirectory() as tmp:
        # offset7: the paper's 70 sweep poses (an operator skips those out of view), 12
        # intrinsics images, and random poses to make up the paper's 82 images when some are skipped
        for name, n_random in (("offset7", 2), ("panda", 12), ("ur5", 12)):
            spec = robot(name)
            sim = Path(tmp) / name
            simulate(spec.urdf, sim, SimulationOptions(seed=args.seed, tool_frame=spec.tool_frame,
                                                       board=board, n_random=n_random))
            cap = read_capture(sim / "captures")
            t0 = time.perf_counter()
            det = detect_capture(cap)
            dt = time.perf_counter() - t0
            n_img = len(cap.images) + len(cap.intrinsics_images)
            e = corner_errors(sim, det)
            d = np.linalg.norm(e, axis=1)
            fx = json.loads((sim / "truth" / "truth.json").read_text())["K"][0][0]
            print(f"{name:8s} {n_img:6d} {dt:10.2f} {dt / n_img * 1e3:8.1f} {len(d):7d} "
                  f"{d.mean():9.4f} {np.sqrt((d ** 2).mean()):8.4f} "
                  f"{e.mean(0)[0]:+7.4f},{e.mean(0)[1]:+7.4f} {det.K[0, 0] - fx:+11.3f}")
            verdicts.append((f"{name}: mean corner error <= {GOAL_MEAN_PX} px",
                             d.mean() <= GOAL_MEAN_PX))
            verdicts.append((f"{name}: {n_img} images in <= {GOAL_SECONDS * n_img / 82:.1f} s",
                             dt <= GOAL_SECONDS * n_img / 82))
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
