"""Time of one full analytic corner Jacobian against central finite differences.

70 images x 54 corners (9x6 board) x every parameter (7 joints x 6 + camera_T_base 6 +
tool_T_board 6 + 9 intrinsics = 63) on offset7, then the Panda and the UR5.
Goal: <= 10 ms for the analytic one on a 2-core machine.

Run: python benchmarks/jacobian.py
"""

from __future__ import annotations

import time

import numpy as np

from benchmarking import synthetic_rig, time_corner_jacobian
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.model.observations import CornerObservations
from pincal.model.parameters import ParameterMap
from pincal.model.predict import CornerModel


def numeric(model, obs, x, h=1e-6):
    t0 = time.perf_counter()
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((model.predict(x + e, obs) - model.predict(x - e, obs)).ravel() / (2 * h))
    return np.column_stack(cols), time.perf_counter() - t0


GOAL_MS = 10.0
"""[ms] the analytic corner Jacobian of 70 images on a 2-core machine."""


def main():
    verdicts = []
    print(f"{'arm':8s} {'rows x params':>14s} {'analytic [ms]':>14s} {'central FD [ms]':>16s} "
          f"{'speed-up':>9s} {'max |diff| [px/unit]':>21s}")
    for name in ("offset7", "panda", "ur5"):
        spec = robot(name)
        kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
        t_an, shape = time_corner_jacobian(kin, n_images=70, repeats=20)
        camera_T_base, tool_T_board, intr, pts = synthetic_rig(kin)
        pm = ParameterMap(kin.joint_names, intrinsics=True)
        model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
        rng = np.random.default_rng(0)
        obs = CornerObservations.full_board(kin.random_joint_values(rng, 70), pts)
        x = rng.normal(0, 1e-3, pm.size)
        _, J = model.evaluate(x, obs)
        Jn, t_fd = numeric(model, obs, x)
        print(f"{name:8s} {shape[0]:>6d} x {shape[1]:<5d} {t_an * 1e3:14.2f} {t_fd * 1e3:16.1f} "
              f"{t_fd / t_an:8.0f}x {np.abs(J - Jn).max():21.2e}")
        verdicts.append((f"{name}: analytic <= {GOAL_MS:g} ms", t_an * 1e3 <= GOAL_MS))
        verdicts.append((f"{name}: agrees with central differences to 1e-5 px per unit",
                         np.abs(J - Jn).max() < 1e-5))
    for text, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {text}")


if __name__ == "__main__":
    main()
