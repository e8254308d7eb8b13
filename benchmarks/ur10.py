"""A real UR10 with a Leica laser tracker and T-Mac (6-D poses), two series on two days.

The data set ipa-ur10-tmac (read by path, never copied; MIT, see its README): series C (2,773
random poses) and series B (1,495 joint configurations), the tracker set up anew between them
and the two covering different joint ranges. Each series is written as a pincal capture folder
(``observations: poses``; the T-Mac frame in the tracker frame, m and unit quaternion; the
joint readings as they are) in a temporary folder, and then, on the path a user runs
(``python -m pincal``):

* ``--scale``: ``fit ur10_robot.urdf C/`` on the first 1k rows, then all of C (2,773), and on
  12,000 rows like C's (no real series of that size is here: C's calibrated UR10 at joint
  readings drawn about C's, with C's residual as noise, :func:`drawn`): wall time and peak
  memory of the process tree against the row count. Goals: 2,773 poses <= 10 s, 12,000 <= 30 s
  and <= 2 GB.
* ``--transfer``: fit C, evaluate B with ``--reregister`` (the tracker was moved), per model
  (nominal, geometric, ``--model compliance``, ``full``, ``auto``), and B -> C the same. Goals:
  the geometric fit better than nominal, every model no worse than the geometric fit, and the
  observed error over predict's ``expected_mm`` there within 0.5-2 for every model.

    python benchmarks/ur10.py --data DATA/ipa-ur10-tmac --scale
    python benchmarks/ur10.py --data DATA/ipa-ur10-tmac --transfer [--row-std]

``--row-std`` writes the tracker's own per-reading std of x, y, z as poses.csv's std columns,
which the fit weighs each row by beside each pose's own error (pincal.identify.row_noise).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _product import run  # noqa: E402

JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint"]
SERIES = {"C": "Series_C/measurements_random_poses.csv",
          "B": "Series_B/measurements_joint_configurations.csv"}


def urdf() -> Path:
    import cmeel

    return (Path(cmeel.__file__).parent.parent / "cmeel.prefix/share/example-robot-data/robots"
            / "ur_description/urdf/ur10_robot.urdf")


def read_series(path: Path) -> dict[str, np.ndarray]:
    """The series' columns as floats (``;``-separated, decimal commas)."""
    lines = path.read_text().splitlines()
    head = lines[0].split(";")
    rows = [[float(v.replace(",", ".")) for v in line.split(";")] for line in lines[1:]
            if line.strip()]
    a = np.array(rows)
    return {name: a[:, k] for k, name in enumerate(head)}


def write_capture(cols: dict[str, np.ndarray], dst: Path, rows=None,
                  row_std: bool = False) -> Path:
    """A pincal poses capture from the series' columns (rows: which, default all);
    ``row_std``: with the tracker's own per-reading std of x, y, z (poses.csv std_x, std_y,
    std_z [m]), which the fit weighs each row by beside each pose's own error."""
    n = len(cols["measurement_x"])
    rows = np.arange(n) if rows is None else np.asarray(rows)
    p = np.stack([cols[f"measurement_{a}"] for a in "xyz"], 1) / 1000.0
    r = Rotation.from_euler("XYZ", np.stack([cols[f"measurement_r{a}"] for a in "xyz"], 1),
                            degrees=True)
    q = r.as_quat()  # x y z w
    q = np.concatenate([q[:, 3:], q[:, :3]], 1)
    dst.mkdir(parents=True, exist_ok=True)
    std = (np.stack([cols[f"measurement_std_{a}"] for a in "xyz"], 1) / 1000.0 if row_std
           else None)
    out = ["id,x,y,z,qw,qx,qy,qz," + ("std_x,std_y,std_z," if row_std else "")
           + ",".join(JOINTS)]
    for k, i in enumerate(rows):
        vals = [*p[i], *q[i], *(std[i] if row_std else ()), *(cols[j][i] for j in JOINTS)]
        out.append(f"p{k:05d}," + ",".join(f"{v:.9g}" for v in vals))
    (dst / "poses.csv").write_text("\n".join(out) + "\n")
    (dst / "capture.yaml").write_text(
        "# ipa-ur10-tmac, converted by benchmarks/ur10.py: the T-Mac in the tracker frame\n"
        "observations: poses\ntool_frame: tool0\nmount: eye-to-hand\n"
        "position_std: 0.00005\norientation_std: 0.0001\n")
    return dst


def drawn(cols: dict[str, np.ndarray], fitted: Path, n: int, seed: int) -> dict[str, np.ndarray]:
    """n rows of a robot like the series' own: joint readings drawn about the series' (each a
    row's plus N(0, 0.1 rad) per joint), the T-Mac placed by the series' calibrated UR10
    (``fitted``: OUT of ``pincal fit`` on it, calibrated.urdf and its placements), plus the
    series' own residual as noise (0.28 mm, 0.5 mrad per axis: its in-sample RMS). Seeded."""
    import pinocchio as pin

    rep = json.loads((fitted / "report.json").read_text())
    X, Z = np.array(rep["camera_T_base"]), np.array(rep["tool_T_board"])
    model = pin.buildModelFromUrdf(str(fitted / "calibrated.urdf"))
    data = model.createData()
    frame = model.getFrameId("tool0")
    rng = np.random.default_rng(seed)
    Q0 = np.stack([cols[j] for j in JOINTS], 1)
    Q = Q0[rng.integers(0, len(Q0), n)] + rng.normal(0, 0.1, (n, len(JOINTS)))
    idx = [model.joints[model.getJointId(j)].idx_q for j in JOINTS]
    Q = np.clip(Q, model.lowerPositionLimit[idx] + 1e-3, model.upperPositionLimit[idx] - 1e-3)
    T = np.empty((n, 4, 4))
    for i, q in enumerate(Q):
        v = pin.neutral(model)
        v[idx] = q
        pin.framesForwardKinematics(model, data, v)
        T[i] = X @ data.oMf[frame].homogeneous @ Z
    T[:, :3, 3] += rng.normal(0, 0.28e-3, (n, 3))
    dR = Rotation.from_rotvec(rng.normal(0, 0.5e-3, (n, 3)))
    R = Rotation.from_matrix(T[:, :3, :3]) * dR
    out = {j: Q[:, k] for k, j in enumerate(JOINTS)}
    for k, a in enumerate("xyz"):
        out[f"measurement_{a}"] = T[:, k, 3] * 1000.0
    for k, a in enumerate(R.as_euler("XYZ", degrees=True).T):
        out[f"measurement_r{'xyz'[k]}"] = a
    return out


def main_scale(data: Path, work: Path) -> None:
    c = read_series(data / SERIES["C"])
    sets = [("C first 1,000", write_capture(c, work / "c1k", np.arange(1000))),
            ("C (2,773)", write_capture(c, work / "c"))]
    first = work / "out-c"
    r = run(["fit", str(urdf()), str(sets[1][1]), "-o", str(first), "--overwrite"])
    big = drawn(c, first, 12000, 0)
    sets.append(("12,000 like C", write_capture(big, work / "c12k")))
    print(f"{'rows':22s} {'wall s':>8s} {'peak MB':>8s}  in-sample")
    auto = work / "out-c-auto"
    r = run(["fit", str(urdf()), str(sets[1][1]), "-o", str(auto), "--overwrite", "--model",
             "auto"])
    print(f"{'C --model auto':22s} {r['wall']:8.1f} {r['peak_mb']:8.0f}  chose "
          f"{json.loads((auto / 'report.json').read_text())['model']['kind']} (goal <= 60 s)")
    for name, cap in sets:
        out = work / ("out-" + cap.name)
        r = run(["fit", str(urdf()), str(cap), "-o", str(out), "--overwrite"])
        if r["rc"] not in (0, 3):
            raise RuntimeError(r["stderr"][-800:])
        rep = json.loads((out / "report.json").read_text())
        rms = rep["errors"]["after"]["position_mm"]["rms"]
        print(f"{name:22s} {r['wall']:8.1f} {r['peak_mb']:8.0f}  {rms:.3f} mm RMS", flush=True)
    print("goals: 2,773 rows <= 10 s; 12,000 <= 30 s and <= 2,048 MB")


MODELS = ["geometric", "compliance", "lateral", "harmonic", "full", "auto"]
HONEST = (0.5, 2.0)
"""The held-out error over predict's expected_mm at the other series' poses, every model."""


def task_file(capture: Path, dst: Path) -> Path:
    """A task file (``id,<joint>...``) of a capture's joint readings, for ``predict``."""
    rows = (capture / "poses.csv").read_text().splitlines()
    first = len(rows[0].split(",")) - len(JOINTS)  # the joints are the last columns
    lines = ["id," + ",".join(JOINTS)] + [",".join([r.split(",")[0], *r.split(",")[first:]])
                                         for r in rows[1:]]
    dst.write_text("\n".join(lines) + "\n")
    return dst


def main_transfer(data: Path, work: Path, models: list[str], row_std: bool = False) -> None:
    import csv

    caps = {k: write_capture(read_series(data / v), work / k.lower(), row_std=row_std)
            for k, v in SERIES.items()}
    if row_std:
        print("the tracker's own per-reading std of x, y, z in poses.csv (std_x, std_y, std_z)")
    print("fit on one series, scored on the other (evaluate --reregister: the tracker was set "
          "up anew); predicted: predict's expected_mm RMS at the other series' poses")
    print(f"{'fit -> scored':14s} {'model':11s} {'fit s':>6s} {'nominal':>8s} {'held-out':>9s} "
          f"{'predicted':>9s} {'obs/pred':>8s}  chosen / exit")
    verdicts = []
    for train, test in (("C", "B"), ("B", "C")):
        got = {}
        for m in models:
            out = work / f"{train}-{m}"
            r = run(["fit", str(urdf()), str(caps[train]), "-o", str(out), "--overwrite",
                     "--model", m])
            if r["rc"] not in (0, 3):
                raise RuntimeError(r["stderr"][-800:])
            ev = out / "eval.json"
            e = run(["evaluate", str(urdf()), str(caps[test]), "--calibration",
                     str(out / "report.json"), "--reregister", "-o", str(ev)])
            res = json.loads(ev.read_text())
            pr = run(["predict", str(urdf()), str(task_file(caps[test], work / "task.csv")),
                      "--calibration", str(out / "report.json"), "--point", "target", "-o",
                      str(out / "predicted.csv")])
            if pr["rc"] != 0:
                raise RuntimeError(pr["stderr"][-800:])
            with (out / "predicted.csv").open() as fh:
                exp = np.array([float(row["expected_mm"]) for row in csv.DictReader(fh)])
            pred = float(np.sqrt(np.mean(exp ** 2)))
            after = res["after"]["position_mm"]["rms"]
            before = res["before"]["position_mm"]["rms"]
            chosen = json.loads((out / "report.json").read_text())["model"]["kind"]
            got[m] = after
            verdicts.append((f"{train} -> {test}: {m} observed / predicted within {HONEST} "
                             f"({after / pred:.2f})", HONEST[0] <= after / pred <= HONEST[1]))
            print(f"{train + ' -> ' + test:14s} {m:11s} {r['wall']:6.1f} {before:8.3f} "
                  f"{after:9.3f} {pred:9.3f} {after / pred:8.2f}  {chosen} / {e['rc']}",
                  flush=True)
        geo = got.get("geometric")
        if geo is not None:
            verdicts.append((f"{train} -> {test}: geometric better than nominal", geo < before))
            for m, v in got.items():
                if m != "geometric":
                    verdicts.append((f"{train} -> {test}: {m} no worse than geometric "
                                     f"({v:.3f} vs {geo:.3f} mm)", v <= geo * 1.005))
        if "auto" in got and len(got) > 1:
            best = min(v for k, v in got.items() if k != "auto")
            verdicts.append((f"{train} -> {test}: auto no worse than the best single model "
                             f"({got['auto']:.3f} vs {best:.3f} mm)", got["auto"] <= best * 1.02))
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True, help="the ipa-ur10-tmac folder")
    ap.add_argument("--scale", action="store_true")
    ap.add_argument("--transfer", action="store_true")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--models", default=",".join(MODELS), help="for --transfer: which --model")
    ap.add_argument("--row-std", action="store_true",
                    help="for --transfer: poses.csv with the tracker's per-reading std columns")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="pincal-ur10-"))
    if args.scale:
        main_scale(args.data, work)
    if args.transfer:
        main_transfer(args.data, work, args.models.split(","), args.row_std)


if __name__ == "__main__":
    main()
