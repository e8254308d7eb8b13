"""Several sessions in one fit, against one folder of the same images and against one session.

The issue's capture, simulated: three sessions of the same 12 random joint configurations (no
sweeps), the camera and the board moved between sessions (``pincal simulate --sessions 3``:
20 mm and 2 degrees, 10 mm and 2 degrees), each session with 8 held-out poses of its own rig.
On the path a user runs (``python -m pincal``), per arm, mount and seed:

* ``sessions``: ``fit ROBOT s1/ s2/ s3/``;
* ``one folder``: the 36 images as one capture folder (what a user without sessions does);
* ``s3 alone``: the last session by itself (12 images);

each scored on the last session's held-out poses: the pixel RMS with the calibration's own
placements (``evaluate``: the report's are the last session's, or the one folder's), and the
robot-frame 3-D error of the board (eye-in-hand: of a board-sized grid on the camera) against
the truth, after the one rigid alignment a camera cannot see.

Goals: the sessions' fit at the noise (held-out RMS under 0.05 px, the renderer's floor), and a
3-D error below that of the last session alone (three sessions pin the kinematics better than
one); the one folder's figures show what a moved rig costs when it is not said.

    python benchmarks/sessions.py [--cache DIR] [--seeds 5] [--arms offset7,panda]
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
from start import three_d_mm  # noqa: E402

from benchmarking import joined  # noqa: E402

NOISE_PX = 0.05
"""The sessions' held-out RMS goal [px]."""


def _fit(arm: str, folders: list[Path], out: Path) -> dict:
    r = run(["fit", arm, *map(str, folders), "-o", str(out), "--overwrite"])
    if r["rc"] not in (0, 3):
        raise RuntimeError(f"fit {arm} {folders}: {r['stderr'][-800:]}")
    rep = json.loads((out / "report.json").read_text())
    return {"rep": rep, "wall": r["wall"]}


def _heldout_px(arm: str, heldout: Path, out: Path) -> float:
    ev = out / "heldout.json"
    r = run(["evaluate", arm, str(heldout), "--calibration", str(out / "report.json"),
             "-o", str(ev)])
    if r["rc"] != 0:
        raise RuntimeError(f"evaluate {heldout}: {r['stderr'][-800:]}")
    return float(json.loads(ev.read_text())["after"]["px"]["rms"])


def one(root: Path, work: Path, arm: str, mount: str, seed: int) -> dict:
    sim = root / f"{arm}-{mount}-{seed}"
    if not (sim / "s3" / "truth" / "truth.json").exists():
        r = run(["simulate", arm, str(sim), "--sessions", "3", "--no-sweeps", "--random", "12",
                 "--heldout", "8", "--mount", mount, "--seed", str(seed)])
        if r["rc"] != 0:
            raise RuntimeError(f"simulate {arm}: {r['stderr'][-800:]}")
    folders = [sim / f"s{k}" / "captures" for k in (1, 2, 3)]
    last = sim / "s3"
    one_folder = work / f"{arm}-{mount}-{seed}-joined"
    if not one_folder.exists():
        joined(folders, one_folder)
    res = {"arm": arm, "mount": mount, "seed": seed}
    for label, given in (("sessions", folders), ("one folder", [one_folder]),
                         ("s3 alone", folders[2:])):
        out = work / f"{arm}-{mount}-{seed}-{label.replace(' ', '_')}"
        f = _fit(arm, given, out)
        res[label] = {"rms_px": f["rep"]["residuals_px"]["rms_after_all"],
                      "heldout_px": _heldout_px(arm, last / "heldout", out),
                      "mm": three_d_mm(last, out), "ok": f["rep"]["verdict"]["ok"],
                      "diagnosis": len(f["rep"]["diagnosis"]), "wall": f["wall"]}
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", type=Path, help="keep the simulated sets here")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--arms", default="offset7:eye-to-hand,panda:eye-in-hand")
    args = ap.parse_args()
    root = args.cache or Path(tempfile.mkdtemp(prefix="pincal-sessions-"))
    work = Path(tempfile.mkdtemp(prefix="pincal-sessions-fits-"))
    labels = ("sessions", "one folder", "s3 alone")
    print(f"{'arm':8} {'mount':12} {'seed':>4}  " + "  ".join(
        f"{lab + ': fit/held-out px, 3-D mm':>36}" for lab in labels))
    results = []
    for item in args.arms.split(","):
        arm, mount = item.split(":")
        for seed in range(1, args.seeds + 1):
            r = one(root, work, arm, mount, seed)
            results.append(r)
            cells = [f"{r[lab]['rms_px']:8.3f} {r[lab]['heldout_px']:8.3f} {r[lab]['mm']:9.4f}"
                     f"{'' if r[lab]['ok'] else ' S'}{' D' if r[lab]['diagnosis'] else ''}"
                     for lab in labels]
            print(f"{arm:8} {mount:12} {seed:4d}  " + "  ".join(f"{c:>36}" for c in cells),
                  flush=True)
    print("(S: suspect, the fit failed a gate; D: the report has a diagnosis)")
    for lab in labels:
        h = np.array([r[lab]["heldout_px"] for r in results])
        mm = np.array([r[lab]["mm"] for r in results])
        print(f"{lab:11}: held-out RMS median {np.median(h):.3f} px (worst {h.max():.3f}), "
              f"3-D median {np.median(mm):.4f} mm (worst {mm.max():.4f}), "
              f"wall median {np.median([r[lab]['wall'] for r in results]):.1f} s")
    noise = all(r["sessions"]["heldout_px"] < NOISE_PX for r in results)
    better = sum(r["sessions"]["mm"] < r["s3 alone"]["mm"] for r in results)
    print(f"goal: the sessions' held-out RMS under {NOISE_PX} px in every run: "
          f"{'met' if noise else 'MISSED'}")
    print(f"goal: the sessions' 3-D error below the last session alone's: {better} of "
          f"{len(results)} runs ({'met' if better == len(results) else 'MISSED'})")


if __name__ == "__main__":
    main()
