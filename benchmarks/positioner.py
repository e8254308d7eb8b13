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

from pincal.inputs.captures import read_capture
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.observe.record import observe
from pincal.options import FitOptions
from pincal.outputs.report.build import errors_by_row
from pincal.pipeline import run_fit

ROOT = Path(__file__).resolve().parent.parent
URDF = robot("ic_positioner").urdf
FOLDER = ROOT / "robots" / "ic_positioner_poses"
REFERENCE_MM = {"in-sample": 0.37, "cross-validated": 0.39}
"""A plain least squares on the same data (industrial_calibration's example)."""


def _errors(fo, record, classic=False) -> tuple[float, float]:
    """Mean position [m] and orientation [rad] error on a record's rows."""
    data = record.chain_data(record.joint_values(fo.kin))
    model, x = (fo.classic_model, fo.classic.x) if classic else (fo.model, fo.fine.x)
    e = errors_by_row(model, x, data)[0]
    return e["position_mm"]["mean"] * 1e-3, np.radians(e["orientation_deg"]["mean"])


def figures(opts: FitOptions | None = None) -> dict:
    """In-sample and cross-validated mean errors [m, rad] of the nominal and calibrated models,
    on the path ``pincal fit`` takes (observe -> run_fit)."""
    opts = opts or FitOptions()
    record = observe(read_capture(FOLDER))
    kin = KinematicModel.from_urdf(URDF, record.tool_frame)
    t0 = time.perf_counter()
    fo = run_fit(kin, record, opts)
    secs = time.perf_counter() - t0
    out = {"n": record.n_rows, "seconds": secs, "n_free": len(fo.fine.free),
           "rejected": len(fo.fine.rejected_images),
           "nominal_in": _errors(fo, record, classic=True), "calibrated_in": _errors(fo, record)}
    halves = (np.arange(0, record.n_rows, 2), np.arange(1, record.n_rows, 2))
    cv = []
    for train, test in (halves, halves[::-1]):
        fit = run_fit(kin, record.subset(train), opts)
        held = record.subset(test)
        cv.append({"nominal": _errors(fit, held, classic=True),
                   "calibrated": _errors(fit, held)})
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

    row(f"in-sample (all {f['n']})", f["nominal_in"], f["calibrated_in"])
    for k, c in enumerate(f["cv"]):
        row(f"held-out half {k + 1} ({'odd' if k == 0 else 'even'} rows)", c["nominal"],
            c["calibrated"])
    nom = np.mean([c["nominal"][0] for c in f["cv"]]) * 1e3
    cal = np.mean([c["calibrated"][0] for c in f["cv"]]) * 1e3
    ins = f["calibrated_in"][0] * 1e3
    print(f"cross-validated mean: nominal {nom:.4f} mm, calibrated {cal:.4f} mm "
          f"({100 * (1 - cal / nom):.1f}% lower)")
    for label, ours in (("in-sample", ins), ("cross-validated", cal)):
        ref = REFERENCE_MM[label]
        verdict = "at or below" if ours <= ref + 5e-5 else "above"
        print(f"  {label}: {ours:.4f} mm, {verdict} the reference least squares' {ref:.2f} mm")
    better = all(c["calibrated"][0] < c["nominal"][0] for c in f["cv"])
    print("  goal (calibrated below nominal on each held-out half): "
          + ("met" if better else "MISSED"))


if __name__ == "__main__":
    main()
