"""Hand-eye from tool poses: pincal's fit against OpenCV's seven closed forms on the same
detections.

Sets: industrial_calibration's real ChArUco hand-eye images (``--ic DIR``: the folder holding
cal_data.yaml, images/ and poses/; read by path, converted here into a capture folder with
tool_poses.csv in a temporary folder, never copied into the repository) and simulated offset7
rigs of both mounts (``--seeds`` each: 30 random poses, the actual robot's tool poses as its
controller would report them).

Per set, leave one out: for each used image, every method is fitted on the others and predicts
the left-out board's corners [px, RMS over the corners]: pincal (``--params placements`` on the
tool-pose chain, its start, robust fit and intrinsics as ``fit --hand-eye`` runs them), and
OpenCV's calibrateHandEye (Tsai, Park, Horaud, Andreff, Daniilidis) and
calibrateRobotWorldHandEye (Shah, Li) on the same images' solvePnP poses, with calibrateCamera's
(or the given) intrinsics. On the simulated rigs the placements fitted on all images are also
scored against the truth [mm, degrees].

Goal: pincal best of all on every set; on IC's images below their own acceptance, RMS 1.5 px,
with no guess given. Honest: the left-out images' RMS over the ``expected_px`` pincal's fit of
the others predicts at their poses (the model's error, each pose's own and the corner noise)
within 0.8-1.25, and 90-98% of the left-out images within the ``expected_p95_px`` predicted for
them.

    python benchmarks/handeye.py --ic PATH/TO/ic-charuco-handeye [--seeds 10] [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _sets import simulated  # noqa: E402

from benchmarking import write_tool_poses  # noqa: E402
from pincal.inputs.captures import read_capture  # noqa: E402
from pincal.inputs.toolposes import pose_robot_urdf  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.model.parameters import ParameterMap  # noqa: E402
from pincal.model.predict import chain_model  # noqa: E402
from pincal.observe.record import observe  # noqa: E402
from pincal.options import FitOptions  # noqa: E402
from pincal.outputs.report.build import errors_by_row  # noqa: E402
from pincal.pipeline import run_fit  # noqa: E402
from pincal.vision.handeye import METHODS, solve  # noqa: E402

IC_ACCEPT_PX = 1.5


def ic_capture(src: Path, dst: Path) -> Path:
    """industrial_calibration's set as a pincal capture folder with tool_poses.csv."""
    import cv2

    (dst / "images").mkdir(parents=True, exist_ok=True)
    cal = yaml.safe_load((src / "cal_data.yaml").read_text())
    rows = ["image,x,y,z,qw,qx,qy,qz"]
    for d in cal["data"]:
        name = Path(d["image"]).name
        shutil.copy(src / d["image"], dst / "images" / name)
        p = yaml.safe_load((src / d["pose"]).read_text())
        rows.append(",".join([name] + [repr(float(p[k])) for k in
                                       ("x", "y", "z", "qw", "qx", "qy", "qz")]))
    (dst / "tool_poses.csv").write_text("\n".join(rows) + "\n")
    h, w = cv2.imread(str(dst / "images" / Path(cal["data"][0]["image"]).name)).shape[:2]
    i, t = cal["intrinsics"], cal["target_finder"]
    cap = {"board": {"type": "charuco", "squares": [t["cols"], t["rows"]],
                     "square_size": t["chessboard_dim"], "marker_size": t["aruco_marker_dim"],
                     "dictionary": "DICT_6X6_250"},
           "camera": {"image_size": [w, h], "K": [[i["fx"], 0, i["cx"]], [0, i["fy"], i["cy"]],
                                                 [0, 0, 1]], "dist": [0, 0, 0, 0, 0]},
           "tool_frame": "tool0", "mount": "eye-to-hand"}
    (dst / "capture.yaml").write_text(yaml.safe_dump(cap, sort_keys=False))
    return dst


def sim_capture(root: Path, seed: int, mount: str, work: Path) -> tuple[Path, dict]:
    """A simulated offset7 rig's captures with tool_poses.csv (the actual robot's poses)."""
    sim = simulated(root, "offset7", seed, sweep_count=0, n_random=30, n_heldout=0,
                    mount=mount)
    dst = work / f"sim-{mount}-{seed}"
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(sim / "captures", dst, symlinks=True)
    write_tool_poses(dst, sim / "truth")
    return dst, json.loads((sim / "truth" / "truth.json").read_text())


def px_error(kin, obs, rows, S, G, intr, which: int) -> float:
    """RMS corner distance [px] of row ``which`` predicted with the placements S, G."""
    sub = obs.subset([int(rows[which])])
    data = sub.chain_data(sub.joint_values(kin))
    pm = ParameterMap(kin.joint_names, mount=obs.mount)
    model = chain_model(kin, pm, S, G, intr)
    return float(errors_by_row(model, pm.zeros(), data)[0]["px"]["rms"])


def pincal_fit(kin, obs, keep, expect_at=None):
    """(S, G, intrinsics) of pincal's fit of the rows ``keep``; with ``expect_at`` (a row),
    also the ``expected_px`` and ``expected_p95_px`` it predicts for a new image at that row's
    pose (the model's error, each pose's own and the corner noise: pincal.identify.accuracy)."""
    fo = run_fit(kin, obs.subset(keep), FitOptions(params="placements"))
    _, S, G, extra = fo.model.state(fo.fine.x)
    intr = obs.camera.intrinsics
    if extra is not None:
        from pincal.model.camera import Intrinsics

        intr = Intrinsics.from_vector(extra, obs.camera.image_size)
    if expect_at is None:
        return S, G, intr
    from pincal.identify.accuracy import PointSpec
    from pincal.outputs.report.accuracy import accuracy_at

    q = obs.joint_values(kin)[[int(expect_at)]]
    acc = accuracy_at(fo, q, PointSpec("target"), detection=obs.detection_var([int(expect_at)]))
    return S, G, intr, (float(acc.expected_px[0]), float(acc.expected_p95_px[0]))


def closed_fit(kin, obs, keep, method):
    rows = [int(i) for i in keep]
    A = np.array([obs.images[i].camera_T_board for i in rows])
    F = kin.forward(obs.joint_values(kin)[rows])
    B = np.linalg.inv(F) if obs.mount == "eye-in-hand" else F
    sol = solve(A, B, method)
    return None if sol is None else (*sol, obs.camera.intrinsics)


def evaluate(folder: Path, truth: dict | None = None) -> dict:
    cap = read_capture(folder)
    urdf = folder.parent / f"{folder.name}-robot.urdf"
    urdf.write_text(pose_robot_urdf(cap.tool_frame))
    kin = KinematicModel.from_urdf(urdf, cap.tool_frame)
    obs = observe(cap)
    used = [i for i, r in enumerate(obs.images) if r.found]
    methods = ["pincal"] + list(METHODS)
    loo = {m: [] for m in methods}
    expected, p95 = [], []
    for k in range(len(used)):
        keep = [used[j] for j in range(len(used)) if j != k]
        *fit_k, (exp_k, p95_k) = pincal_fit(kin, obs, keep, expect_at=used[k])
        expected.append(exp_k)
        p95.append(p95_k)
        fits = {"pincal": tuple(fit_k)}
        fits.update({m: closed_fit(kin, obs, keep, m) for m in METHODS})
        for m, f in fits.items():
            loo[m].append(np.nan if f is None else px_error(kin, obs, used, f[0], f[1], f[2], k))
    out = {"images": len(used), "loo_px": {m: float(np.sqrt(np.nanmean(np.square(v))))
                                           for m, v in loo.items()},
           "expected_px": float(np.sqrt(np.mean(np.square(expected)))),
           "within_p95": float(np.mean(np.array(loo["pincal"]) <= np.array(p95)))}
    if truth is not None:
        from scipy.spatial.transform import Rotation

        key = "camera_T_base" if obs.mount == "eye-to-hand" else "tool_T_camera"
        Ct = np.array(truth[key])
        fits = {"pincal": pincal_fit(kin, obs, used)}
        fits.update({m: closed_fit(kin, obs, used, m) for m in METHODS})
        err = {}
        for m, f in fits.items():
            if f is None:
                err[m] = (np.nan, np.nan)
                continue
            C = f[0] if obs.mount == "eye-to-hand" else np.linalg.inv(f[0])
            err[m] = (float(np.linalg.norm(C[:3, 3] - Ct[:3, 3]) * 1e3),
                      float(np.degrees(Rotation.from_matrix(C[:3, :3] @ Ct[:3, :3].T)
                                       .magnitude())))
        out["truth"] = err
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ic", type=Path, help="the ic-charuco-handeye folder")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cache", type=Path)
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-handeye-"))
    work = Path(tempfile.mkdtemp(prefix="pincal-handeye-work-"))
    methods = ["pincal"] + list(METHODS)
    print("leave-one-out reprojection RMS [px] of the left-out image; simulated rigs: also "
          "the camera's placement against the truth [mm / deg] (all images)")
    print(f"{'set':24} {'n':>3} " + " ".join(f"{m:>10}" for m in methods) + "  best")
    met = []
    sets = []
    if args.ic:
        sets.append(("IC real ChArUco", ic_capture(args.ic, work / "ic"), None))
    for mount in ("eye-to-hand", "eye-in-hand"):
        for seed in range(1, args.seeds + 1):
            folder, truth = sim_capture(root, seed, mount, work)
            sets.append((f"offset7 {mount} {seed}", folder, truth))
    for name, folder, truth in sets:
        r = evaluate(folder, truth)
        px = r["loo_px"]
        best = min(px, key=lambda m: px[m] if np.isfinite(px[m]) else np.inf)
        met.append(best == "pincal")
        print(f"{name:24} {r['images']:3d} " + " ".join(f"{px[m]:10.4f}" for m in methods)
              + f"  {best}" + ("   (held out; IC's acceptance is on the fit's own images: "
                               "below)" if truth is None else ""), flush=True)
        ratio = px["pincal"] / r["expected_px"]
        print(f"{'  honest':24}     pincal's expected_px {r['expected_px']:.4f} px RMS, "
              f"observed / expected {ratio:.2f}: "
              f"{'met' if 0.8 <= ratio <= 1.25 else 'MISSED'} (goal 0.8-1.25); within "
              f"expected_p95_px {r['within_p95']:.0%}: "
              f"{'met' if 0.90 <= r['within_p95'] <= 0.98 else 'MISSED'} (goal 90-98%)",
              flush=True)
        if truth is not None:
            t = r["truth"]
            print(f"{'  vs truth mm/deg':24}     " + " ".join(
                f"{t[m][0]:5.2f}/{t[m][1]:4.2f}" for m in methods), flush=True)
    print(f"\npincal best on {sum(met)} of {len(met)} sets: "
          f"{'met' if all(met) else 'MISSED'}")
    if args.ic:  # their acceptance is on the fit's own images, fit --hand-eye as a user runs it
        from pincal.cli import main as pincal

        for extra in ([], ["--refine-intrinsics"]):
            out = work / ("ic-fit" + "".join(extra))
            code = pincal(["fit", "--hand-eye", str(work / "ic"), "-o", str(out), *extra])
            rep = json.loads((out / "report.json").read_text())
            rms = rep["residuals_px"]["rms_after"]
            used = sum(i["used"] for i in rep["images"])
            he = rep["hand_eye"]
            files = [f for f in ("handeye.yaml", "suspect.handeye.yaml") if (out / f).is_file()]
            print(f"IC in-sample, fit --hand-eye {' '.join(extra) or '(their intrinsics held)'}: "
                  f"RMS {rms:.3f} px on {used} boards, exit {code}, wrote "
                  f"{', '.join(files) or 'no hand-eye file'}; IC's acceptance "
                  f"{IC_ACCEPT_PX} px: {'met' if rms < IC_ACCEPT_PX else 'MISSED'}")
            print(f"  the residual: detection {he['detection_px']:.3f} px, lens "
                  f"{he['lens_px']:.3f} px, robot {he['robot_px']:.3f} px "
                  f"({he['robot_mm']:.2f} mm at the board); goal exit 0 with handeye.yaml: "
                  f"{'met' if code == 0 and files == ['handeye.yaml'] else 'MISSED'}")


if __name__ == "__main__":
    main()
