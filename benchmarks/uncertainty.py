"""Is the reported uncertainty honest? Observed held-out tool error against the predicted tool
std, and each parameter's error divided by its reported std, over many seeds.

For each robot (offset7 with the paper's protocol, the Panda and the UR5 with 20 random poses
added, the SCARA scara4 and the gantry gantry4 with 30) and each seed, a rendered rig with
known truth is fitted as ``pincal fit`` does, then:

* observed: the board's centre at the 20 held-out configurations by the calibrated chain and
  board mount against the true ones, after the one rigid alignment of the root frame a camera
  cannot see (Kabsch over those 20 points: it absorbs 6 of the 60 coordinates, so the observed
  RMS is biased low by about sqrt(54/60) = 0.95). The board, not the flange: the flange's slide
  along the last axis merges into the board mount, so only what the board carries is seen;
* predicted: that point's position std at the same configurations from the fit's covariance
  (sqrt(trace) of its 3x3 covariance, through a numeric Jacobian over the free parameters);
* z-scores: (estimate - equivalent truth) / reported std for every identifiable parameter, the
  equivalent truth being the same fit (same start, same identifiable set) with the true
  intrinsics on noise-free corners rendered from the truth: the parameters the images fix are
  merged as in the fit, so the difference is what the corner noise and the estimated
  intrinsics did (the reported covariance carries both: the intrinsics refined with their
  prior, or held and their share added, pincal.pipeline.intrinsics_covariance). With the
  intrinsics refined, the reference refines them too, about the true ones with the same
  prior (held ones at the fit's values: a k3 held at calibrateCamera's estimate moves the
  k1 and k2 that fit the truth).

Goals: observed RMS / predicted RMS in 0.7-1.4 on every arm; the z-scores' std in 0.7-1.4.

Run: python benchmarks/uncertainty.py [--seeds 20] [--cache DIR] [--robots scara4 gantry4]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _sets import simulated  # noqa: E402

from pincal.identify.fine import fine_fit  # noqa: E402
from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.camera import Intrinsics  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.model.parameters import ParameterMap  # noqa: E402
from pincal.model.placement import Mount  # noqa: E402
from pincal.model.predict import CornerObservations, chain_model  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.build import aligned_position_std  # noqa: E402
from pincal.pipeline import fit_outcome, intrinsics_prior  # noqa: E402
from pincal.simulate.evaluation import rigid_align  # noqa: E402

GOAL = (0.7, 1.4)
ARMS = (("offset7", 0), ("panda", 20), ("ur5", 20), ("scara4", 30), ("gantry4", 30))
"""(robot, random poses added to the sweeps): the arms, the SCARA and the gantry."""


def one(root: Path, name: str, n_random: int, seed: int) -> dict:
    sim = simulated(root, name, seed, n_random=n_random)
    spec = robot(name)
    opts = FitOptions()
    fo = fit_outcome(spec.urdf, sim / "captures", opts)
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    Q = np.array(list(t["heldout"].values()))
    centre = fo.observations.board.centre()

    def board_centres(x):  # root frame [m]
        kin_x, _, G, _ = fo.model.state(x)
        T = kin_x.forward(Q) @ G
        return T[:, :3, :3] @ centre + T[:, :3, 3]

    # observed board-centre error after the root alignment
    Pa = board_centres(fo.fine.x)
    Tb = actual.forward(Q) @ np.array(t["tool_T_board"])
    Pb = Tb[:, :3, :3] @ centre + Tb[:, :3, 3]
    A = rigid_align(Pa, Pb)
    observed = np.linalg.norm(Pa @ A[:3, :3].T + A[:3, 3] - Pb, axis=1)
    # predicted std of the same points
    free = fo.fine.free
    Jp = np.empty((len(Q), 3, len(free)))
    for k, i in enumerate(free):
        e = np.zeros_like(fo.fine.x)
        e[i] = 1e-6
        Jp[:, :, k] = (board_centres(fo.fine.x + e) - board_centres(fo.fine.x - e)) / 2e-6
    cov_p = Jp @ fo.fine.covariance @ np.transpose(Jp, (0, 2, 1))
    predicted_root = np.sqrt(np.trace(cov_p, axis1=1, axis2=2))
    predicted = aligned_position_std(Pa, Jp.reshape(-1, len(free)), fo.fine.covariance)
    # the equivalent truth: the same fit on noise-free corners of the true rig
    mount = Mount(t.get("mount", "eye-to-hand"))
    S_true, G_true = mount.from_report(t, "truth.json")
    truth_model = chain_model(actual, ParameterMap(actual.joint_names, mount=mount.name),
                              S_true, G_true, Intrinsics(np.array(t["K"]), np.array(t["dist"]),
                                                         tuple(t["image_size"])))
    obs = fo.data.observations
    pixels = truth_model.evaluate(np.zeros(truth_model.parameters.size), obs, jacobian=False)[0]
    clean = CornerObservations(obs.joint_values, obs.image_index, obs.board_points, pixels)
    # the reference: the fit's own map and start on noise-free corners, about the true
    # intrinsics; intrinsics the fit held (fixed) are held at the fit's values, and refined
    # ones carry the same prior (centred on the truth here), so the same set is identifiable
    pm = fo.model.parameters
    x0 = np.array(fo.x_rough, float)
    true_intr = truth_model.intrinsics_ref
    prior = None
    if pm.has_intrinsics:
        sl = pm.slice("intrinsics")
        x0[sl] = fo.model.state(fo.fine.x)[3] - true_intr.vector()  # held ones: the fit's
        x0[np.intersect1d(free, np.arange(sl.start, sl.stop))] = 0.0  # refined: from the truth
        prior = intrinsics_prior(fo.observations, fo.model, opts)
    true_k = chain_model(fo.kin, pm, fo.model.sensor_ref, fo.model.target_ref, true_intr)
    # the fit's identifiable set is the reference's candidates: on noise-free corners the
    # weak directions would be judged again at a residual of zero and all be freed
    ref = fine_fit(true_k, clean, x0, replace(opts, robust=False), candidates=free,
                   prior=prior)
    same_set = np.array_equal(ref.free, free)
    std = np.sqrt(np.diag(fo.fine.covariance))
    z = np.array([])
    if same_set:
        est, eq = np.array(fo.fine.x, float), np.array(ref.x, float)
        if pm.has_intrinsics:  # intrinsics compared as values (their references differ)
            est[sl] = fo.model.state(fo.fine.x)[3]
            eq[sl] = true_k.state(ref.x)[3]
        z = (est[free] - eq[free]) / std
    return {"observed": observed, "predicted": predicted, "predicted_root": predicted_root,
            "z": z, "same_set": same_set,
            "sigma_px": fo.fine.sigma_px}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cache", default=None, help="keep simulated sets in this folder")
    ap.add_argument("--robots", nargs="*", default=[name for name, _ in ARMS],
                    help="which of " + ", ".join(name for name, _ in ARMS))
    args = ap.parse_args()
    tmp = None if args.cache else tempfile.TemporaryDirectory()
    root = Path(args.cache or tmp.name)
    print(f"{'arm':8s} {'seeds':>5s} {'observed RMS [mm]':>17s} {'predicted RMS [mm]':>18s} "
          f"{'ratio':>6s} {'z std':>6s} {'|z| > 3':>8s} {'sets differ':>11s}")
    verdicts = []
    for name, n_random in [a for a in ARMS if a[0] in args.robots]:
        runs = [one(root, name, n_random, s) for s in range(1, args.seeds + 1)]
        obs = np.concatenate([r["observed"] for r in runs])
        pred = np.concatenate([r["predicted"] for r in runs])
        z = np.concatenate([r["z"] for r in runs])
        ratio = np.sqrt(np.mean(obs ** 2)) / np.sqrt(np.mean(pred ** 2))
        root_rms = np.sqrt(np.mean(np.concatenate([r["predicted_root"] for r in runs]) ** 2))
        zs = float(np.std(z)) if z.size else float("nan")
        differ = sum(not r["same_set"] for r in runs)
        print(f"{name:8s} {len(runs):5d} {np.sqrt(np.mean(obs ** 2)) * 1e3:17.4f} "
              f"{np.sqrt(np.mean(pred ** 2)) * 1e3:18.4f} {ratio:6.2f} {zs:6.2f} "
              f"{np.mean(np.abs(z) > 3) * 100 if z.size else float('nan'):7.1f}% "
              f"{differ:11d}   (predicted in the root frame, unaligned: "
              f"{root_rms * 1e3:.4f} mm)", flush=True)
        verdicts.append((f"{name}: observed / predicted in {GOAL}", GOAL[0] <= ratio <= GOAL[1]))
        verdicts.append((f"{name}: z-score std in {GOAL}", GOAL[0] <= zs <= GOAL[1]))
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
