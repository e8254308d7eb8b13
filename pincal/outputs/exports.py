"""The files a robot stack reads beside calibrated.urdf (docs/spec.md section 2, "fit writes").

* ``camera_info.yaml`` (images): the intrinsics in ROS's camera_info format, the fields
  camera_calibration_parsers reads and writes; a monocular camera: no rectification (identity R)
  and P = [K | 0].
* ``joint_origins.yaml``: ``{joints: {NAME: {xyz: [x, y, z], rpy: [r, p, y]}}}`` for every chain
  joint: its corrected URDF ``<origin>`` (parent link to joint frame, m and rad), the numbers of
  calibrated.urdf (:func:`pincal.outputs.urdf.corrected_origins`), for a xacro or a vendor
  description to include.
* ``ur_kinematics.yaml`` (a Universal Robots chain: shoulder_pan_joint ... wrist_3_joint, any
  prefix): ur_description's kinematics parameters, ``kinematics: {shoulder, upper_arm, forearm,
  wrist_1, wrist_2, wrist_3: {x, y, z, roll, pitch, yaw}, hash: calib_...}``, each entry the
  corrected origin of the joint that carries it (the driver's ``kinematics_params_file:=``).
* ``handeye.yaml`` (``fit --params placements`` and ``fit --hand-eye``): the camera's placement
  as a ROS static transform, ``parent``, ``child``, ``translation: [x, y, z]`` [m], ``rotation:
  [x, y, z, w]`` (the child frame in the parent's: what ``static_transform_publisher`` takes),
  and as a 4x4 ``matrix``; ``target:`` the board's the same way. Eye-to-hand the camera hangs
  off the robot's root frame and the board off the tool; eye-in-hand the other way round.
* ``joint_offsets.yaml`` (``fit --params offsets``): ``{joints: {NAME: offset}}``, each chain
  joint's zero offset [rad; m for a prismatic joint]: the joint's actual position is its
  reading plus the offset, so a controller commands target - offset (report.json's
  ``joint_offsets``; docs/captures.md says how to apply it on a UR, a Franka and in a URDF).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import yaml

from .urdf import corrected_origins

UR_JOINTS = (("shoulder", "shoulder_pan_joint"), ("upper_arm", "shoulder_lift_joint"),
             ("forearm", "elbow_joint"), ("wrist_1", "wrist_1_joint"),
             ("wrist_2", "wrist_2_joint"), ("wrist_3", "wrist_3_joint"))
"""ur_description's kinematics entries and the joints that carry them."""


def dump_yaml(data: dict, path: Path, header: str) -> Path:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    path.write_text("".join(f"# {line}\n" for line in header.splitlines()) + text,
                    encoding="utf-8")
    return path


def ur_prefix(joint_names) -> str | None:
    """The prefix of a Universal Robots chain ('' or e.g. 'left_'), or None for another arm:
    the six UR joints, each with the same prefix, all on the chain."""
    names = list(joint_names)
    for n in names:
        if n.endswith("shoulder_pan_joint"):
            prefix = n[: -len("shoulder_pan_joint")]
            if all(prefix + j in names for _, j in UR_JOINTS):
                return prefix
    return None


def camera_info(intrinsics: dict, path: Path, camera_name: str = "camera") -> Path:
    """camera_info.yaml of report.json's ``intrinsics`` ({K, dist, image_size})."""
    K = np.asarray(intrinsics["K"], float)
    dist = [float(v) for v in np.asarray(intrinsics["dist"], float).ravel()[:5]]
    w, h = (int(v) for v in intrinsics["image_size"])
    P = np.hstack([K, np.zeros((3, 1))])
    data = {"image_width": w, "image_height": h, "camera_name": camera_name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": [float(v) for v in K.ravel()]},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": 5, "data": dist},
            "rectification_matrix": {"rows": 3, "cols": 3,
                                     "data": [float(v) for v in np.eye(3).ravel()]},
            "projection_matrix": {"rows": 3, "cols": 4, "data": [float(v) for v in P.ravel()]}}
    return dump_yaml(data, path, "camera intrinsics from pincal (ROS camera_info format; a "
                             "monocular camera: R = I, P = [K | 0])")


def joint_origins(urdf: str | Path, corrections: dict, path: Path) -> Path:
    """joint_origins.yaml: every chain joint's corrected origin ({joint: twist (6,)} as in
    :func:`pincal.outputs.urdf.write_corrected_urdf`)."""
    origins = corrected_origins(urdf, corrections)
    data = {"joints": {name: {"xyz": [float(v) for v in xyz], "rpy": [float(v) for v in rpy]}
                       for name, (xyz, rpy) in origins.items()}}
    return dump_yaml(data, path, "calibrated joint origins from pincal: each chain joint's URDF "
                             "<origin>, parent link to joint frame [m, rad]")


def ur_kinematics(urdf: str | Path, corrections: dict, prefix: str, path: Path) -> Path:
    """ur_kinematics.yaml of a UR chain with joint-name ``prefix``."""
    origins = corrected_origins(urdf, {prefix + j: corrections.get(prefix + j, np.zeros(6))
                                       for _, j in UR_JOINTS})
    kin = {}
    for entry, joint in UR_JOINTS:
        xyz, rpy = origins[prefix + joint]
        kin[entry] = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"),
                              [float(v) for v in (*xyz, *rpy)], strict=True))
    digest = hashlib.sha1(repr(sorted(kin.items())).encode()).hexdigest()
    kin["hash"] = f"calib_{int(digest[:16], 16)}"
    return dump_yaml({"kinematics": kin}, path,
                 "calibrated kinematics from pincal, in ur_description's format: pass it to the "
                 "driver as kinematics_params_file:=<this file>")


def write_exports(urdf: str | Path, corrections: dict, joint_names, report: dict,
                  out: Path) -> dict:
    """Every export that applies, under ``out``; returns {name: path}."""
    out = Path(out)
    files = {}
    if report.get("observations", "images") == "images" and report.get("intrinsics"):
        files["camera_info"] = camera_info(report["intrinsics"], out / "camera_info.yaml")
    chain = {n: corrections.get(n, np.zeros(6)) for n in joint_names}
    files["joint_origins"] = joint_origins(urdf, chain, out / "joint_origins.yaml")
    prefix = ur_prefix(joint_names)
    if prefix is not None:
        files["ur_kinematics"] = ur_kinematics(urdf, chain, prefix, out / "ur_kinematics.yaml")
    if report.get("joint_offsets") is not None:
        path = out / "joint_offsets.yaml"
        held = report.get("joint_offsets_held") or []
        path.write_text("# pincal fit --params offsets: actual joint position = reading + offset "
                        "[rad; m for prismatic joints]\n"
                        + (f"# held at 0 (the images cannot see them): {', '.join(held)}\n"
                           if held else "")
                        + yaml.safe_dump({"joints": report["joint_offsets"]}, sort_keys=False))
        files["joint_offsets"] = path
    if report.get("mount") == "tree":
        files["tree_frames"] = tree_frames(report, out / "tree_frames.yaml")
    return files


def tree_frames(report: dict, path: Path) -> Path:
    """tree_frames.yaml of a tree's fit: the camera as a ROS static transform (in the frame that
    carries it, or in the root frame), and each target's board in its frame: what a humanoid's
    or a cell's software publishes beside calibrated.urdf."""

    Path(path).write_text("# pincal: a tree's camera and boards (ROS static transforms: the "
                          "child frame in the parent's, m and an x y z w quaternion)\n"
                          + yaml.safe_dump(_tree_statics(report), sort_keys=False))
    return Path(path)


def _tree_statics(report: dict) -> dict:
    """{camera, targets}: a tree's camera in the frame that carries it (or the root) and each
    target's board in its frame, as static transforms."""
    from ..model.calibration import tree_of

    tree = tree_of(report)
    root = report.get("root_frame", "base")
    if tree.carried:
        cam = _static(tree.sensor_frame, "camera", report["sensor_T_camera"])
    else:
        cam = _static(root, "camera", np.linalg.inv(np.asarray(report["camera_T_base"], float)))
    return {"camera": cam, "targets": [_static(t["frame"], f"{t['name']}_board",
                                               t["frame_T_board"]) for t in report["targets"]]}


def _static(parent: str, child: str, T) -> dict:
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, float)
    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w
    return {"parent": parent, "child": child, "translation": [float(v) for v in T[:3, 3]],
            "rotation": [float(v) for v in q], "matrix": [[float(v) for v in r] for r in T]}


def handeye(report: dict, root_frame: str, path: Path) -> Path:
    """handeye.yaml (module docstring) from report.json's placements."""
    if report.get("mount") == "tree":  # the camera where it rides, each target's board
        statics = _tree_statics(report)
        Path(path).write_text("# pincal: a tree's camera placement (a ROS static transform: "
                              "the child frame in the parent's, m and an x y z w quaternion) "
                              "and its targets' boards\n"
                              + yaml.safe_dump({**statics["camera"],
                                                "targets": statics["targets"]},
                                               sort_keys=False))
        return Path(path)
    tool = report["tool_frame"]
    if report.get("mount", "eye-to-hand") == "eye-in-hand":
        cam = _static(tool, "camera", report["tool_T_camera"])
        board = _static(root_frame, "board", report["base_T_board"])
    else:
        base_T_camera = np.linalg.inv(np.asarray(report["camera_T_base"], float))
        cam = _static(root_frame, "camera", base_T_camera)
        board = _static(tool, "board", report["tool_T_board"])
    Path(path).write_text("# pincal: the camera's placement (a ROS static transform: the child "
                          "frame in the parent's, m and an x y z w quaternion)\n"
                          + yaml.safe_dump({**cam, "target": board}, sort_keys=False))
    return Path(path)
