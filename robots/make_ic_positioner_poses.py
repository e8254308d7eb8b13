"""Write robots/ic_positioner_poses/ (capture.yaml + poses.csv) from the industrial_calibration
two-axis positioner data (Apache-2.0): python robots/make_ic_positioner_poses.py DATASET_DIR

DATASET_DIR holds their measurements.yaml (per entry: target_joints [rad], pose x, y, z [m] and
qw, qx, qy, qz of the target in the camera frame) and pose_initial_guesses.yaml. The URDF's root
is their camera-mount frame, so camera_T_base = (camera_mount_to_camera_guess)^-1, and the
target mount is URDF frame target_mount, so tool_T_board = target_mount_to_target_guess.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

from pincal.inputs.measurements import rotation_from_quaternion, write_poses_csv
from pincal.model.chain import invert

HERE = Path(__file__).resolve().parent


def _transform(p: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_quaternion(p["qw"], p["qx"], p["qy"], p["qz"])
    T[:3, 3] = [p["x"], p["y"], p["z"]]
    return T


def main(dataset: Path, out: Path = HERE / "ic_positioner_poses") -> None:
    meas = yaml.safe_load((dataset / "measurements.yaml").read_text())
    guess = yaml.safe_load((dataset / "pose_initial_guesses.yaml").read_text())
    ids = list(meas)
    poses = np.array([_transform(meas[k]["pose"]) for k in ids])
    Q = np.array([meas[k]["target_joints"] for k in ids], float)
    out.mkdir(parents=True, exist_ok=True)
    write_poses_csv(out / "poses.csv", ids, poses, ("j1", "j2"), Q)
    doc = {
        "observations": "poses",
        "tool_frame": "target_mount",
        "mount": "eye-to-hand",
        "position_std": 0.0002,
        "orientation_std": 0.002,
        "initial_guess": {
            "camera_T_base": invert(_transform(guess["camera_mount_to_camera_guess"])).tolist(),
            "tool_T_board": _transform(guess["target_mount_to_target_guess"]).tolist(),
        },
    }
    text = ("# Two-axis positioner seen by a fixed camera: 205 real target poses from\n"
            "# ros-industrial/industrial_calibration (Apache-2.0), written by\n"
            "# robots/make_ic_positioner_poses.py. Noise: 0.2 mm and 2 mrad per component.\n")
    (out / "capture.yaml").write_text(text + yaml.safe_dump(doc, sort_keys=False))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1
         else HERE.parent.parent / "shared" / "datasets" / "ic-two-axis-positioner")
