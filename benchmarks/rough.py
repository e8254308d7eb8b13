"""Rough identification against the truth: per joint, the angle and distance between the
measured axis and the true one, and the rough model's pixel error beside the nominal model's.

Sets: offset7 with the paper's protocol, the Panda and the UR5 (each with 20 random poses too,
which the rough stage leaves to the fine one). Goals: small angles and distances, and
rough pixel error below the nominal (classic) model's.

Run: python benchmarks/rough.py [--seed N] [--cache DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402

from pincal.identify.rough import line_errors  # noqa: E402
from pincal.inputs.robots import robot  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.build import build_report  # noqa: E402
from pincal.pipeline import fit_outcome  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    args = ap.parse_args()
    tmp = None if args.cache else tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    import json

    from pincal.model.chain import KinematicModel

    for name, n_random in (("offset7", 0), ("panda", 20), ("ur5", 20)):
        sim = simulated(root, name, args.seed, n_random=n_random)
        spec = robot(name)
        fo = fit_outcome(spec.urdf, sim / "captures", FitOptions())
        t = json.loads((sim / "truth" / "truth.json").read_text())
        actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
        C = np.array(t["camera_T_base"])
        pts, dirs = actual.joint_axes(fo.rough.sweeps.home)
        pts, dirs = pts @ C[:3, :3].T + C[:3, 3], dirs @ C[:3, :3].T
        print(f"\n{name} (seed {args.seed}): {fo.observations.n_rows} robot images, "
              f"{sum(len(v) for v in fo.rough.sweeps.groups.values())} in single-joint sweeps")
        print(f"  {'joint':22s} {'images':>6s} {'angle [mrad]':>12s} {'dist [mm]':>10s} "
              f"{'std [mrad]':>10s} {'std [mm]':>9s} {'m_p [mm]':>9s} {'m_c [mm]':>9s} "
              f"{'radius [mm]':>11s}")
        for j, a in enumerate(fo.rough.axes):
            if a is None:
                print(f"  {fo.kin.joint_names[j]:22s}   no axis")
                continue
            ang, dist = line_errors(pts[j], dirs[j], a.point, a.direction)
            print(f"  {a.joint:22s} {len(a.images):6d} {ang * 1e3:12.3f} {dist * 1e3:10.3f} "
                  f"{a.direction_std * 1e3:10.3f} {a.point_std * 1e3:9.3f} {a.m_p * 1e3:9.4f} "
                  f"{a.m_c * 1e3:9.4f} {np.median([c.radius for c in a.circles]) * 1e3:11.1f}")
        rep = build_report(fo, FitOptions(), spec.urdf)
        r = rep["residuals_px"]
        print(f"  pixel error (all {len(fo.data.rows)} images, mean / rms): nominal with best "
              f"camera and board {r['mean_before']:.3f} / {r['rms_before']:.3f} px;  rough "
              f"{r['mean_rough']:.3f} / {r['rms_rough']:.3f} px  -> goal (rough below nominal): "
              + ("met" if r["rms_rough"] < r["rms_before"] else "MISSED"))


if __name__ == "__main__":
    main()
