"""The start from any poses: random poses, no sweeps, a few wrong board poses, against the same
fit started at the truth.

For each arm (offset7, Panda, UR5), mount and seed: ``pincal simulate --no-sweeps`` (30
random poses, 10 held out), ``pincal fit`` on it, then, in the fit's observations.json,
``--wrong`` of the found boards get a wrong PnP (the board's pose turned by 180 degrees about
its normal through its centre: a flipped board; its corners are left as detected). That file is
fitted twice with ``pincal fit --observations``: from the automatic start (no sweeps, no
initial_guess: the nominal kinematics and a closed-form hand-eye solution, chosen by
consensus) and started at the truth (the true placements as initial_guess, the nominal
kinematics). Both are scored on the held-out poses by the robot-frame 3-D error of the board
(eye-in-hand: of a board-sized grid on the camera) against the truth, after the one rigid
alignment a camera cannot see.

Goal: every run reaches the same optimum as the truth's start: 3-D error within 1.02x.

    python benchmarks/start.py [--cache DIR] [--seeds 10] [--arms offset7,panda,ur5]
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
from _sets import simulated  # noqa: E402

from pincal.inputs.captures import GUESS_KEYS, read_capture  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402
from pincal.simulate.evaluation import robot_frame_corner_error  # noqa: E402

GOAL_RATIO = 1.02
"""3-D error from the automatic start over the one started at the truth."""


def flipped(T: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """camera_T_board turned by 180 degrees about the board's normal through its centre."""
    F = np.eye(4)
    F[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    F[:3, 3] = 2 * np.asarray(centre, float) * [1, 1, 0]
    return np.asarray(T, float) @ F


def three_d_mm(sim: Path, out: Path) -> float:
    """Held-out robot-frame 3-D error [mm] of the calibration in OUT (calibrated.urdf or
    suspect.urdf, report.json's placements)."""
    rep = json.loads((out / "report.json").read_text())
    t = json.loads((sim / "truth" / "truth.json").read_text())
    actual = KinematicModel.from_urdf(sim / "truth" / "truth.urdf", t["tool_frame"])
    cal = KinematicModel.from_urdf(out / rep["model_file"], rep["tool_frame"])
    held = read_capture(sim / "heldout")
    Q = held.joint_table[:, cal.column_indices(list(held.joint_header), "heldout")]
    board = held.board
    if rep["mount"] == "eye-in-hand":
        grid = board.object_points() - board.centre()
        e = robot_frame_corner_error(cal, np.array(rep["tool_T_camera"]), actual,
                                     np.array(t["tool_T_camera"]), Q, grid)
    else:
        e = robot_frame_corner_error(cal, np.array(rep["tool_T_board"]), actual,
                                     np.array(t["tool_T_board"]), Q, board.object_points())
    return float(e.mean() * 1e3)


def one(root: Path, work: Path, arm: str, mount: str, seed: int, wrong: int) -> dict:
    sim = simulated(root, arm, seed, sweep_count=0, n_random=30, n_heldout=10, mount=mount)
    first = work / f"{arm}-{mount}-{seed}-first"
    r = run(["fit", arm, str(sim / "captures"), "-o", str(first), "--overwrite"])
    if r["rc"] not in (0, 3):
        raise RuntimeError(f"{arm} {mount} {seed}: fit failed: {r['stderr'][-800:]}")
    d = json.loads((first / "observations.json").read_text())
    found = [k for k, row in enumerate(d["rows"]) if row["found"]]
    rng = np.random.default_rng([seed, 99])
    bad = sorted(int(k) for k in rng.choice(found, size=min(wrong, len(found)), replace=False))
    cols, rows = d["board"]["inner_corners"]
    size = d["board"]["square_size"]
    centre = np.array([(cols - 1) * size / 2, (rows - 1) * size / 2, 0.0])
    for k in bad:
        d["rows"][k]["camera_T_board"] = flipped(d["rows"][k]["camera_T_board"], centre).tolist()
    d["initial_guess"] = None
    auto_obs = work / f"{arm}-{mount}-{seed}-auto.json"
    auto_obs.write_text(json.dumps(d))
    t = json.loads((sim / "truth" / "truth.json").read_text())
    d["initial_guess"] = {k: t[k] for k in GUESS_KEYS[mount]}
    truth_obs = work / f"{arm}-{mount}-{seed}-truth.json"
    truth_obs.write_text(json.dumps(d))
    res = {"arm": arm, "mount": mount, "seed": seed,
           "wrong": [d["rows"][k]["name"] for k in bad]}
    for label, obs in (("auto", auto_obs), ("truth", truth_obs)):
        out = work / f"{arm}-{mount}-{seed}-{label}"
        r = run(["fit", arm, "--observations", str(obs),
                 "-o", str(out), "--overwrite"])
        if r["rc"] not in (0, 3):
            raise RuntimeError(f"{arm} {mount} {seed} {label}: {r['stderr'][-800:]}")
        rep = json.loads((out / "report.json").read_text())
        res[label] = {"mm": three_d_mm(sim, out), "verdict": rep["verdict"]["ok"],
                      "rms_px": rep["residuals_px"]["rms_after"], "start": rep["start"]}
    res["ratio"] = res["auto"]["mm"] / res["truth"]["mm"]
    st = res["auto"]["start"]
    res["caught"] = sorted(set(res["wrong"]) & set(st.get("rows_left_out", ())))
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, help="keep the simulated sets here")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--arms", default="offset7,panda,ur5")
    ap.add_argument("--mounts", default="eye-to-hand,eye-in-hand")
    ap.add_argument("--wrong", type=int, default=3, help="boards given a wrong PnP (of 30)")
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-start-"))
    work = Path(tempfile.mkdtemp(prefix="pincal-start-fits-"))
    print(f"{'arm':8} {'mount':12} {'seed':>4}  {'start':20} {'left out':>8} {'caught':>6}  "
          f"{'auto mm':>9} {'truth mm':>9} {'ratio':>6}  goal <= {GOAL_RATIO}")
    results = []
    for arm in args.arms.split(","):
        for mount in args.mounts.split(","):
            for seed in range(1, args.seeds + 1):
                r = one(root, work, arm, mount, seed, args.wrong)
                results.append(r)
                st = r["auto"]["start"]
                print(f"{arm:8} {mount:12} {seed:4d}  {st['used'] + ':' + st.get('method', ''):20}"
                      f" {len(st.get('rows_left_out', ())):8d} {len(r['caught']):4d}/{args.wrong}"
                      f"  {r['auto']['mm']:9.5f} {r['truth']['mm']:9.5f} {r['ratio']:6.3f}"
                      f"  {'met' if r['ratio'] <= GOAL_RATIO else 'MISSED'}", flush=True)
    ratios = np.array([r["ratio"] for r in results])
    met = int((ratios <= GOAL_RATIO).sum())
    print(f"\n{met} of {len(results)} runs within {GOAL_RATIO}x of the truth's start "
          f"(ratio median {np.median(ratios):.4f}, worst {ratios.max():.4f}); "
          f"wrong boards left out of the start: "
          f"{sum(len(r['caught']) for r in results)} of {args.wrong * len(results)}")
    print(f"goal: every run within {GOAL_RATIO}x: {'met' if met == len(results) else 'MISSED'}")


if __name__ == "__main__":
    main()
