"""The real two-axis positioner (industrial_calibration's data, robots/ic_positioner_poses/):
mean position error of the predicted target pose against the measured one, in-sample and
cross-validated, beside the nominal model with its best camera and target placement.

Cross-validation: rows split into two interleaved halves (even and odd rows); each half fitted
alone (nominal placements and calibration both), then tested on the other half. Reference (issue
8): a plain least squares reached about 0.37 mm in-sample and 0.39 mm cross-validated, from
0.42 mm for the nominal model; the fit must not be worse than nominal on the held-out half.

Run: python benchmarks/positioner.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pincal.captures import read_capture
from pincal.options import FitOptions
from pincal.measured import pose_errors, run_measured_fit, subset_capture

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "robots" / "ic_positioner.urdf"
FOLDER = ROOT / "robots" / "ic_positioner_poses"


def figures(opts: FitOptions | None = None) -> dict:
    """In-sample and cross-validated mean errors [m, rad] of the nominal and calibrated models."""
    opts = opts or FitOptions()
    cap = read_capture(FOLDER)
    t0 = time.perf_counter()
    mo = run_measured_fit(URDF, cap, opts)
    secs = time.perf_counter() - t0
    out = {"n": len(cap.images), "seconds": secs, "n_free": len(mo.fine.free),
           "rejected": len(mo.fine.rejected_images)}
    for key, model, x in (("nominal_in", mo.classic_model, mo.classic.x),
                          ("calibrated_in", mo.model, mo.fine.x)):
        p, o = pose_errors(model, x, mo.obs)
        out[key] = (float(p.mean()), float(o.mean()))
    n = len(cap.images)
    halves = (np.arange(0, n, 2), np.arange(1, n, 2))
    cv = []
    for train, test in (halves, halves[::-1]):
        fit = run_measured_fit(URDF, subset_capture(cap, train), opts)
        from pincal.measured import observations

        held = observations(subset_capture(cap, test), fit.kin)
        pn, on = pose_errors(fit.classic_model, fit.classic.x, held)
        pc, oc = pose_errors(fit.model, fit.fine.x, held)
        cv.append({"nominal": (float(pn.mean()), float(on.mean())),
                   "calibrated": (float(pc.mean()), float(oc.mean()))})
    out["cv"] = cv
    return out


def main():
    f = figures()
    print(f"real two-axis positioner, {f['n']} measured poses ({URDF.name}); fit "
          f"{f['seconds']:.2f} s, {f['n_free']} identifiable parameters, {f['rejected']} rows "
          "rejected")
    print(f"{'':28s} {'nominal [mm]':>12s} {'calibrated [mm]':>15s} {'nominal [deg]':>13s} "
          f"{'calibrated [deg]':>16s}")

    def row(label, nom, cal):
        print(f"{label:28s} {nom[0] * 1e3:12.4f} {cal[0] * 1e3:15.4f} "
              f"{np.degrees(nom[1]):13.4f} {np.degrees(cal[1]):16.4f}")

    row("in-sample (all 205)", f["nominal_in"], f["calibrated_in"])
    for k, c in enumerate(f["cv"]):
        row(f"held-out half {k + 1} ({'odd' if k == 0 else 'even'} rows)", c["nominal"],
            c["calibrated"])
    nom = np.mean([c["nominal"][0] for c in f["cv"]])
    cal = np.mean([c["calibrated"][0] for c in f["cv"]])
    print(f"cross-validated mean: nominal {nom * 1e3:.4f} mm, calibrated {cal * 1e3:.4f} mm "
          f"({100 * (1 - cal / nom):.1f}% lower); reference: 0.42 -> 0.37 in-sample, 0.39 "
          "cross-validated")


if __name__ == "__main__":
    main()
