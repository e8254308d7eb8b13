"""Joint zero offsets only (--params offsets) on rigs whose only error is in the zero offsets.

Per arm (offset7, UR5) and seed: the truth is the nominal URDF with each joint's origin turned
about its axis by a seeded offset (std 0.4 degrees), 30 random poses rendered (no sweeps), 10
held out. ``python -m pincal fit --params offsets`` and ``--params full`` on the same images,
each validated on the held-out ones. Printed: how many identifiable offsets lie within 2 std of
the truth (95% expected), and the held-out mean pixel error of offsets against full.

Goals: offsets within 2 std (about 95%), and --params offsets no worse than full held out
(ratio <= 1.0, up to the noise of the held-out figure).

    python benchmarks/offsets.py [--seeds 5]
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

from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.outputs.urdf import write_corrected_urdf  # noqa: E402
from pincal.simulate.rig import SimulationOptions, simulate  # noqa: E402

OFFSET_STD_DEG = 0.4


def one(root: Path, arm: str, seed: int) -> dict:
    spec = robot(arm)
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng([seed, 11])
    truth = {}
    for c in kin.chain:
        j = int(np.argmax(np.abs(c.axis)))
        t = np.zeros(6)
        t[3 + j] = np.radians(rng.normal(0, OFFSET_STD_DEG)) * np.sign(c.axis[j])
        truth[c.name] = t
    folder = root / f"{arm}-{seed}"
    urdf = write_corrected_urdf(spec.urdf, root / f"{arm}-{seed}-truth.urdf", truth)
    simulate(urdf, folder, SimulationOptions(seed=seed, tool_frame=spec.tool_frame,
                                             sweep_count=0, n_random=30, n_heldout=10,
                                             joint_error_m=0.0, joint_error_rad=0.0))
    res = {"arm": arm, "seed": seed}
    for params in ("offsets", "full"):
        out = root / f"{arm}-{seed}-{params}"
        r = run(["fit", arm, str(folder / "captures"), "--validate", str(folder / "heldout"),
                 "--params", params, "-o", str(out), "--overwrite"])
        if r["rc"] not in (0, 3):
            raise RuntimeError(f"{arm} {seed} {params}: {r['stderr'][-800:]}")
        res[params] = json.loads((out / "report.json").read_text())
    rep = res["offsets"]
    z = []
    for c in kin.chain:
        j = int(np.argmax(np.abs(c.axis)))
        label = "r" + "xyz"[j]
        p = next(p for p in rep["parameters"] if p["joint"] == c.name and p["component"] == label)
        if p["identifiable"] and p["std"]:
            true = float(np.sign(c.axis[j]) * truth[c.name][3 + j])
            z.append(abs(rep["joint_offsets"][c.name] - true) / p["std"])
    res["z"] = z
    res["ratio"] = (rep["accuracy"]["validation"]["mean_px"]
                    / res["full"]["accuracy"]["validation"]["mean_px"])
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default="offset7,ur5")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="pincal-offsets-"))
    print(f"{'arm':8} {'seed':>4}  {'within 2 std':>12}  {'held-out px: offsets':>20} "
          f"{'full':>7} {'ratio':>6}")
    zs, ratios = [], []
    for arm in args.arms.split(","):
        for seed in range(1, args.seeds + 1):
            r = one(root, arm, seed)
            zs += r["z"]
            ratios.append(r["ratio"])
            v = {k: r[k]["accuracy"]["validation"]["mean_px"] for k in ("offsets", "full")}
            print(f"{arm:8} {seed:4d}  {sum(z < 2 for z in r['z']):>5}/{len(r['z']):<6}  "
                  f"{v['offsets']:20.4f} {v['full']:7.4f} {r['ratio']:6.3f}", flush=True)
    zs, ratios = np.array(zs), np.array(ratios)
    print(f"offsets within 2 std of the truth: {np.mean(zs < 2):.0%} of {len(zs)} "
          "(95% expected)")
    print(f"held-out mean px, offsets / full: median {np.median(ratios):.3f}, worst "
          f"{ratios.max():.3f} (goal <= 1.0: {'met' if ratios.max() <= 1.0 else 'MISSED'})")


if __name__ == "__main__":
    main()
