"""``simulate`` on the command line: its flags, their reading into
:class:`pincal.simulate.rig.SimulationOptions`, and the command (one chain's rig, several sessions,
or a tree's: :mod:`pincal.commands.simulate_tree`), printing what it wrote."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..inputs.robots import tree_preset


def _parse_floats(text: str | None, what: str):
    if text is None:
        return None
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{what}: '{text}' is not a comma-separated list of numbers",
                         culprit=what) from None


def simulation_options(args):
    from ..board import BoardSpec
    from ..simulate.rig import SimulationOptions
    from ..vision.render import Look

    if args.board == "charuco":
        board = BoardSpec("charuco", 9, 6, 0.03, 0.022, "DICT_5X5_100")
    else:
        board = BoardSpec("chessboard", 9, 6, 0.03)
    for name in ("corrupt_joints",):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            raise InputError(f"--corrupt-joints must be a fraction in [0, 1], not {v}",
                             culprit="--corrupt-joints")
    no_sweeps = getattr(args, "no_sweeps", False)
    return SimulationOptions(
        seed=args.seed, tool_frame=args.tool_frame, board=board,
        n_random=args.random or (NO_SWEEPS_RANDOM if no_sweeps else 0),
        sweep_count=0 if no_sweeps else SimulationOptions.sweep_count,
        n_heldout=args.heldout, corrupt_fraction=args.corrupt_joints,
        corrupt_deg=args.corrupt_deg, n_occluded=args.occlude,
        home=_parse_floats(args.home, "--home"),
        camera_distance=1.3 if args.camera_distance is None else args.camera_distance,
        look=Look(noise_sigma=args.noise), mount=args.mount, observations=args.observations,
        extra_poses=args.poses, bag=args.bag or "", compressed=args.compressed,
        realism=_realism(args.realism), draw_links=getattr(args, "draw_links", False),
        compliance=getattr(args, "compliance", 0.0), harmonic=getattr(args, "harmonic", 0.0),
        image_scale=_image_scale(args))


def _image_scale(args) -> float:
    """--image-scale: a fraction in (0, 1]."""
    s = getattr(args, "image_scale", 1.0)
    if not (np.isfinite(s) and 0.0 < s <= 1.0):
        raise InputError(f"--image-scale must be in (0, 1], not {s}", culprit="--image-scale")
    return float(s)


def _realism(spec: str | None):
    """--realism's KEY=VALUE list as a Realism (None without the flag)."""
    if spec is None:
        return None
    from dataclasses import fields as dc_fields
    from dataclasses import replace

    from ..vision.render import Realism

    real = Realism()
    kinds = {f.name: type(f.default) for f in dc_fields(Realism)}
    for item in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in kinds:
            raise InputError(f"--realism '{item}': expected KEY=VALUE with KEY one of "
                             + ", ".join(kinds), culprit="--realism")
        try:
            v = kinds[key](float(value))
        except ValueError:
            raise InputError(f"--realism {key}: '{value}' is not a number",
                             culprit="--realism") from None
        if v < 0:
            raise InputError(f"--realism {key}: must be at least 0", culprit="--realism")
        real = replace(real, **{key: v})
    return real


def cmd_simulate(args, progress=None) -> int:
    """``simulate``: one chain's rig, several sessions of it, or a tree's."""
    from ..simulate.rig import simulate

    if args.targets or (tree_preset(args.urdf) is not None and not args.tool_frame):
        return _simulate_tree(args)
    if getattr(args, "lateral", 0.0):
        raise InputError("--lateral puts lateral compliance into a tree's truth (g1, baxter, "
                         "cell8 or --targets); one chain's simulator has joint compliance "
                         "(--compliance)", culprit="--lateral")
    opts = simulation_options(args)
    if args.sessions > 1:
        return _simulate_sessions(args, opts, progress)
    s = simulate(args.urdf, args.out, opts, progress)
    print(f"simulated {args.urdf} (tool frame '{s['tool_frame']}', seed {opts.seed}) into "
          f"{s['out']}:")
    what = "robot images" if opts.observations == "images" else f"{opts.observations} rows"
    print(f"  captures/  {s['captures']} {what} ({s['sweeps']} sweep, {s['random']} random, "
          f"{s['extra']} from --poses; {s['skipped']} poses skipped: board out of view or "
          f"turned away), {s['intrinsics']} intrinsics images")
    if opts.bag:
        print(f"  captures/{s.get('recording', 'robot')}: the recording ({opts.bag}"
              f"{', compressed frames' if opts.compressed else ''}), capture.yaml's recording "
              "block names its topics")
    print(f"  heldout/   {s['heldout']} " + ("images (K and dist given)" if opts.observations
                                                == "images" else f"{opts.observations} rows"))
    print("  truth/     truth.urdf, truth.json"
          + (f"  ({s['corrupted']} corrupted joint readings, {s['occluded']} occluded boards)"
             if s["corrupted"] or s["occluded"] else ""))
    return 0


def _simulate_tree(args) -> int:
    """``simulate`` of a tree (:mod:`pincal.commands.simulate_tree`)."""
    from ..commands.simulate_tree import simulate_tree_command

    for line in simulate_tree_command(
            args.urdf, args.out, targets=args.targets, sensor_frame=args.sensor_frame,
            home=args.home, seed=args.seed, random=args.random, heldout=args.heldout,
            camera_distance=args.camera_distance, noise=args.noise,
            compliance=args.compliance, lateral=args.lateral, poses=args.poses,
            observations=args.observations, markers=args.markers,
            image_scale=_image_scale(args), sessions=args.sessions, bag=args.bag,
            harmonic=args.harmonic):
        print(line)
    return 0


def _simulate_sessions(args, opts, progress=None) -> int:
    from ..simulate.sessions import simulate_sessions

    out = Path(args.out)
    done = simulate_sessions(args.urdf, out, opts, args.sessions, progress,
                             _parse_floats(getattr(args, "session_noise", None),
                                           "--session-noise"))
    print(f"simulated {args.urdf} (tool frame '{done[0]['tool_frame']}', seed {opts.seed}) "
          f"into {out}: {len(done)} sessions of the same robot and poses, the camera and the "
          "board moved between them")
    for k, s in enumerate(done):
        move = s["moved"]
        moved = ("as drawn" if not move else
                 f"camera moved {np.linalg.norm(move['camera_moved'][:3]) * 1e3:.0f} mm and "
                 f"{np.degrees(np.linalg.norm(move['camera_moved'][3:])):.1f} deg, board "
                 f"{np.linalg.norm(move['board_moved'][:3]) * 1e3:.0f} mm and "
                 f"{np.degrees(np.linalg.norm(move['board_moved'][3:])):.1f} deg")
        print(f"  s{k + 1}/  captures/ {s['captures']}, heldout/ {s['heldout']}, truth/ "
              f"({moved})")
    folders = " ".join(str(out / f"s{k + 1}" / "captures") for k in range(len(done)))
    print(f"fit them together: python -m pincal fit {args.urdf} {folders} -o OUT/")
    return 0


NO_SWEEPS_RANDOM = 30
"""Random poses of ``simulate --no-sweeps`` when ``--random`` is not given."""


def add_simulation_flags(sp, default_heldout: int = 20):
    sp.add_argument("--seed", type=int, default=0, help="seed of every random choice")
    sp.add_argument("--tool-frame", help="frame the board is bolted to (default: a guess)")
    sp.add_argument("--random", type=int, default=0, metavar="N",
                    help="extra random poses in captures/ (default 0: the paper's protocol; "
                         f"{NO_SWEEPS_RANDOM} with --no-sweeps)")
    sp.add_argument("--compliance", type=float, default=0.0, metavar="C",
                    help="the truth's joint compliance [rad/(N m)] on the first three moving "
                         "revolute joints (gravity torques from the URDF's inertias): what "
                         "--model compliance identifies")
    sp.add_argument("--lateral", type=float, default=0.0, metavar="C",
                    help="a tree: the truth's lateral compliance [rad/(N m)] of every "
                         "revolute joint about both directions across its axis (gravity "
                         "moments from the URDF's inertias): what --model lateral identifies")
    sp.add_argument("--harmonic", type=float, default=0.0, metavar="A",
                    help="std [rad] of the truth's harmonics (sin q, cos q, sin 2q, cos 2q) "
                         "of the same joints' angles: what --model harmonic identifies")
    sp.add_argument("--sessions", type=int, default=1, metavar="K",
                    help="K capture sessions of the same robot and poses (OUT/s1 .. OUT/sK), "
                         "the camera and the board moved between them")
    sp.add_argument("--session-noise", metavar="F1,F2,...",
                    help="with --sessions: a factor on each session's noise (grey levels for "
                         "images, the tracker's or pose sensor's noise): sessions of unequal "
                         "noise")
    sp.add_argument("--no-sweeps", action="store_true",
                    help="random poses only, no single-joint sweeps (a usual hand-eye "
                         "capture): the fit then starts from a closed-form hand-eye solution")
    sp.add_argument("--heldout", type=int, default=default_heldout, metavar="N",
                    help=f"poses in heldout/ (default {default_heldout})")
    sp.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard",
                    help="9x6 inner corners of 30 mm (default chessboard)")
    sp.add_argument("--corrupt-joints", type=float, default=0.0, metavar="FRACTION",
                    help="fraction of captures/ images with a corrupted joint reading")
    sp.add_argument("--corrupt-deg", type=float, default=3.0, metavar="DEG",
                    help="size of a corruption [deg] (default 3)")
    sp.add_argument("--occlude", type=int, default=0, metavar="N",
                    help="captures/ images whose board is partly hidden")
    sp.add_argument("--home", metavar="Q1,Q2,...", help="home joint values [rad] (a tree: "
                    "JOINT=VALUE,... the others 0)")
    sp.add_argument("--camera-distance", type=float, default=None, metavar="M",
                    help="camera to board at home [m] (default 1.3; a tree's fixed camera 0.9, "
                         "the G1's 0.6)")
    sp.add_argument("--targets", metavar="NAME=FRAME,...",
                    help="a tree (docs/spec.md 1f): a ChArUco board on each of these frames, "
                         "each with its own marker ids (default for g1, baxter, cell8: their "
                         "rig)")
    sp.add_argument("--sensor-frame", metavar="FRAME",
                    help="a tree: the frame that carries the camera ('world': fixed in front "
                         "of the robot)")
    sp.add_argument("--noise", type=float, default=2.0, metavar="LEVELS",
                    help="sensor noise std [grey levels] (default 2)")
    sp.add_argument("--mount", choices=("eye-to-hand", "eye-in-hand"), default="eye-to-hand",
                    help="eye-in-hand: the camera on the tool, the board fixed in the world "
                         "(default eye-to-hand, the paper's rig)")
    sp.add_argument("--poses", metavar="joints.csv",
                    help="also render these poses in captures/ (e.g. written by plan)")
    sp.add_argument("--observations", choices=("images", "poses", "points"), default="images",
                    help="poses: poses.csv of a pose sensor; points: points.csv of a tracker "
                         "following 4 markers on the tool (default images, rendered)")
    sp.add_argument("--markers", type=int, default=1, metavar="N",
                    help="a tree with --observations points: the tracker's markers on each "
                         "target (1 to 4, default 1)")
    sp.add_argument("--image-scale", type=float, default=1.0, metavar="S",
                    help="render the images S times as wide and high, the focal length with "
                         "them (0.5: a quarter of the pixels, about four times as fast; the "
                         "corners half as finely placed); default 1")
    sp.add_argument("--realism", nargs="?", const="", default=None, metavar="KEY=VALUE,...",
                    help="images as a real camera takes them: defocus with distance, motion "
                         "smear, a light gradient and glare, signal-dependent noise, JPEG, a "
                         "cable across the board now and then; strengths as KEY=VALUE (keys: "
                         "defocus_px, focus_m, motion_px, light_gradient, glare, glare_p, "
                         "glare_radius_px, shot_noise, jpeg_quality, cable_p, cable_px)")
    sp.add_argument("--draw-links", action="store_true",
                    help="draw the robot's links from its collision meshes where they are in "
                         "view: they hide the board where they pass in front of it, as on a "
                         "real rig")
    sp.add_argument("--bag", nargs="?", const="ros2-mcap", default=None,
                    choices=("ros2-mcap", "ros2-sqlite3", "ros1"),
                    help="write captures/ as a ROS bag as a robot would record it (still at "
                         "each pose, moving between them, joint_states at 50 Hz, camera_info); "
                         "default format ros2-mcap")
    sp.add_argument("--compressed", action="store_true",
                    help="with --bag: the frames as PNG CompressedImage messages")
