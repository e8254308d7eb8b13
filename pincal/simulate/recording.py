"""A simulated capture recorded as a robot would record it (``simulate --bag``): the arm still
at each pose, moving between them with a frame mid-move every few moves, joint_states at 50 Hz
and camera_info beside the frames, in a ROS 1 or ROS 2 bag (:mod:`pincal.inputs.recording`
reads it back); and any capture folder turned into such a recording.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Timing:
    """How a simulated robot records (the defaults of
    :class:`pincal.simulate.rig.SimulationOptions`, which carries the same fields): the arm
    still ``hold_s`` at each pose with one frame in the middle, moving ``move_s`` between poses
    with a frame in the middle of every ``moving_every``-th move, joint_states at
    ``joint_rate_hz``."""

    hold_s: float = 1.0
    move_s: float = 1.5
    moving_every: int = 4
    joint_rate_hz: float = 50.0



def moving_poses(poses: list, every: int) -> list[tuple[int, np.ndarray]]:
    """(k, joint values) of the frames a recording takes while moving: in the middle of the move
    from pose k to pose k + 1, for every ``every``-th move."""
    if every < 1:
        return []
    return [(k, 0.5 * (poses[k] + poses[k + 1])) for k in range(every - 1, len(poses) - 1,
                                                                every)]


def recording_timeline(poses: list, moving: list, opts,
                       t0_ns: int = 1_700_000_000 * 10 ** 9):
    """The motion of a recording: joint states (times (M,) [ns], positions (M, n), velocities
    (M, n)) at ``joint_rate_hz``, each pose held ``hold_s`` and a cosine move of ``move_s``
    to the next; the times [ns] of the still frames (mid-hold) and of the moving ones (mid-move,
    as ``moving`` lists them)."""
    n_hold = max(int(round(opts.hold_s * opts.joint_rate_hz)), 2)
    n_move = max(int(round(opts.move_s * opts.joint_rate_hz)), 2)
    dt_ns = int(round(1e9 / opts.joint_rate_hz))
    dt = dt_ns * 1e-9
    T, Q, V, still_t, move_t = [], [], [], [], {}
    i = 0
    for k, q in enumerate(poses):
        start = i
        for _ in range(n_hold):
            T.append(t0_ns + i * dt_ns)
            Q.append(q)
            V.append(np.zeros_like(q))
            i += 1
        still_t.append(t0_ns + start * dt_ns + (n_hold - 1) * dt_ns // 2)
        if k + 1 < len(poses):
            a, b = q, poses[k + 1]
            move_start = i
            for j in range(n_move):
                s = (j + 1) / (n_move + 1)
                T.append(t0_ns + i * dt_ns)
                Q.append(a + (b - a) * 0.5 * (1 - np.cos(np.pi * s)))
                V.append((b - a) * 0.5 * np.pi * np.sin(np.pi * s) / ((n_move + 1) * dt))
                i += 1
            move_t[k] = t0_ns + move_start * dt_ns + (n_move - 1) * dt_ns // 2
    return (np.array(T, dtype=np.int64), np.array(Q), np.array(V), still_t,
            [move_t[k] for k, _ in moving])


def frame_name(t_ns: int, topic: str = "/camera/image_raw") -> str:
    """A recording's frame name, ``topic@sec.nanosec``, as :mod:`pincal.inputs.recording`
    names it."""
    return f"{topic}@{t_ns // 10 ** 9}.{t_ns % 10 ** 9:09d}"


def _record(bag: Path, fmt: str, joint_names, poses: list, images: list, moving: list,
            moving_image, opts, camera, compressed: bool,
            velocities: bool = True, drop_joint: str | None = None) -> tuple[list, list]:
    """Write the recording of ``poses`` (timed as :func:`recording_timeline`; the still frame
    of pose k is the image file ``images[k]``, the moving frame after pose k the file
    ``moving_image(k)``); returns (still frame names, moving frame names)."""
    from ..inputs.recording import write_bag
    from ..vision.detect import read_gray

    T, Q, V, still_t, move_t = recording_timeline(poses, moving, opts)
    frames = sorted([(t, p) for t, p in zip(still_t, images, strict=True)]
                    + [(t, moving_image(k)) for t, (k, _) in zip(move_t, moving, strict=True)])
    joints = list(joint_names)
    if drop_joint:
        keep = [i for i, n in enumerate(joints) if n != drop_joint]
        joints, Q, V = [joints[i] for i in keep], Q[:, keep], V[:, keep]
    write_bag(bag, fmt, joints, T, Q, V if velocities else None,
              ((t, read_gray(p)) for t, p in frames), camera=camera,
              image_topic="/camera/image_raw", compressed=compressed)
    return [frame_name(t) for t in still_t], [frame_name(t) for t in move_t]


def _recording_block(bag: Path, image_topic: str, camera_info: bool,
                     still: dict | None = None) -> dict:
    """capture.yaml's ``recording`` block of a recording written by :func:`_record`."""
    block = {"path": bag.name, "image_topic": image_topic, "joint_topic": "/joint_states"}
    if camera_info:
        block["camera_info_topic"] = "/camera/camera_info"
    if still:
        block["still"] = still
    return block


def recording_of_capture(captures: Path, out: Path, fmt: str = "ros2-mcap",
                         compressed: bool = False, camera: tuple | None = None,
                         camera_info_in_yaml: bool = False, drop_joint: str | None = None,
                         image_topic: str = "/camera/image_raw",
                         opts=None) -> tuple[Path, list[str]]:
    """A capture folder ``out`` whose robot images are a recording of the folder
    ``captures``' images and joints.csv (timed as :func:`recording_timeline`; every moving
    frame shows the next pose's image: what it shows does not matter, the fit must leave it
    out; ROS 1 joint states without velocities), its intrinsics/ copied. ``camera`` =
    (K, dist, (w, h)) writes camera_info messages; ``drop_joint`` leaves a joint out of the
    joint states; ``opts`` the :class:`Timing` (or the simulation options carrying it).
    Returns (``out``, the moving frames' names). For tests and benchmarks of the recording
    path."""
    import shutil

    import yaml

    from ..inputs.captures import read_joints_csv

    opts = opts or Timing()
    header, names, table = read_joints_csv(captures / "joints.csv", captures / "images")
    poses = list(table)
    moving = moving_poses(poses, opts.moving_every)
    out.mkdir(parents=True)
    bag = out / ("robot.bag" if fmt == "ros1" else "robot")
    _, moved = _record(bag, fmt, header, poses, [captures / "images" / n for n in names],
                       moving, lambda k: captures / "images" / names[k + 1], opts, camera,
                       compressed, velocities=fmt != "ros1", drop_joint=drop_joint)
    doc = yaml.safe_load((captures / "capture.yaml").read_text())
    doc.pop("camera", None)
    doc["recording"] = _recording_block(bag, image_topic, camera_info_in_yaml)
    (out / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    if (captures / "intrinsics").is_dir():
        shutil.copytree(captures / "intrinsics", out / "intrinsics")
    return out, moved


def write_recording(opts, nominal, captures, readings, moving, cap_dir: Path, intr) -> dict:
    """captures/images and joints.csv turned into a recording beside capture.yaml (they are
    removed); returns truth.json's record of it."""
    import shutil

    import yaml

    names = [nm for nm, _ in captures]
    poses = [readings[nm] for nm in names]  # what the encoders say, corruptions included
    bag = cap_dir / ("robot.bag" if opts.bag == "ros1" else "robot")
    still, moved = _record(bag, opts.bag, nominal.joint_names, poses,
                           [cap_dir / "images" / nm for nm in names], moving,
                           lambda k: cap_dir / "moving" / f"m{k:03d}.png", opts,
                           (intr.K, intr.dist, intr.image_size), opts.compressed)
    shutil.rmtree(cap_dir / "images")
    shutil.rmtree(cap_dir / "moving", ignore_errors=True)
    (cap_dir / "joints.csv").unlink()
    ypath = cap_dir / "capture.yaml"
    doc = yaml.safe_load(ypath.read_text())
    doc["recording"] = _recording_block(bag, "/camera/image_raw", True,
                                        {"max_joint_speed": 0.002, "window": 0.2})
    ypath.write_text(yaml.safe_dump(doc, sort_keys=False))
    return {"path": bag.name, "format": opts.bag, "compressed": opts.compressed,
            "frames": dict(zip(still, names, strict=True)), "moving_frames": moved}
