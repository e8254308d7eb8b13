"""Shared pieces of the benchmarks and the tests: a synthetic rig and timers (the tests find
this folder through pytest's ``pythonpath``)."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from pincal.model.camera import Intrinsics
from pincal.model.chain import KinematicModel, exp6, invert
from pincal.model.geometry import board_points, look_at
from pincal.model.observations import CornerObservations
from pincal.model.parameters import ParameterMap
from pincal.model.predict import CornerModel

KINECT_INTRINSICS = np.array([1060.0, 1060.0, 960.0, 540.0, 0.05, -0.1, 0.001, -0.001, 0.02])
"""A Kinect V2 colour camera like the paper's: 1920x1080, f ~ 1060 px, mild distortion."""


def synthetic_rig(kin: KinematicModel, distance: float = 3.0):
    """camera_T_base, tool_T_board, intrinsics and a 9x6 board of 25 mm squares, for an arm
    seen from ``distance`` [m] (every pose in front of the camera)."""
    target = kin.frame_placement(kin.tool_frame)[:3, 3] * 0.5
    world_T_cam = look_at(target + np.array([distance, 0.4, 0.6]), target)
    tool_T_board = exp6(np.array([0.02, -0.05, 0.03, 0.3, -0.2, 0.4]))
    return (invert(world_T_cam), tool_T_board,
            Intrinsics.from_vector(KINECT_INTRINSICS, (1920, 1080)), board_points(9, 6, 0.025))


def time_corner_jacobian(kin: KinematicModel, n_images: int = 70, repeats: int = 20,
                         intrinsics: bool = True, seed: int = 0):
    """Best wall time [s] of one full analytic corner Jacobian, and its shape."""
    camera_T_base, tool_T_board, intr, pts = synthetic_rig(kin)
    pm = ParameterMap(kin.joint_names, intrinsics=intrinsics)
    model = CornerModel(kin, pm, camera_T_base, tool_T_board, intr)
    rng = np.random.default_rng(seed)
    obs = CornerObservations.full_board(kin.random_joint_values(rng, n_images), pts)
    x = rng.normal(0, 1e-3, pm.size)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        _, J = model.evaluate(x, obs)
        best = min(best, time.perf_counter() - t0)
    return best, J.shape


def write_tool_poses(captures: Path, truth: Path) -> Path:
    """A simulated capture folder turned into a hand-eye one: tool_poses.csv (the actual robot's
    tool poses at each joints.csv row, what its controller reports: image,x,y,z,qw,qx,qy,qz)
    in place of joints.csv. ``truth``: the simulation's truth/ folder."""
    import json

    from scipy.spatial.transform import Rotation

    t = json.loads((truth / "truth.json").read_text())
    actual = KinematicModel.from_urdf(truth / "truth.urdf", t["tool_frame"])
    lines = (captures / "joints.csv").read_text().splitlines()
    header = lines[0].split(",")[1:]
    names = [r.split(",")[0] for r in lines[1:]]
    Q = np.array([[float(v) for v in r.split(",")[1:]] for r in lines[1:]])
    T = actual.forward(Q[:, actual.column_indices(header, "joints.csv")])
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # x y z w
    rows = ["image,x,y,z,qw,qx,qy,qz"] + [
        ",".join([n] + [repr(float(v)) for v in (*p[:3, 3], qq[3], *qq[:3])])
        for n, p, qq in zip(names, T, q, strict=True)]
    (captures / "tool_poses.csv").write_text("\n".join(rows) + "\n")
    (captures / "joints.csv").unlink()
    return captures / "tool_poses.csv"


def joined(folders: list[Path], out: Path) -> Path:
    """Capture folders as one (the rows of each in turn, images renamed sK_NAME for the k-th;
    capture.yaml and intrinsics/ of the first): sessions fitted as if they were one capture."""
    shutil.copytree(folders[0], out, ignore=shutil.ignore_patterns("images", "joints.csv"))
    (out / "images").mkdir()
    lines = []
    for k, f in enumerate(folders, 1):
        rows = (f / "joints.csv").read_text().splitlines()
        lines = lines or rows[:1]
        for row in rows[1:]:
            name, rest = row.split(",", 1)
            shutil.copy(f / "images" / name, out / "images" / f"s{k}_{name}")
            lines.append(f"s{k}_{name},{rest}")
    (out / "joints.csv").write_text("\n".join(lines) + "\n")
    return out
