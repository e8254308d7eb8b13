"""A simulated calibration rig that renders real images with known truth (docs/spec.md section 2).

The "actual" robot is the nominal URDF with a random placement error on every chain joint
(default: 3 mm and 0.6 degree standard deviation per axis, millimetres and tenths of a degree
as in the paper; its classic model was 7.9 px off, ours comes out at 1-12 px). A fixed camera
like the paper's Kinect V2 colour camera looks at a board bolted to the tool frame by a bracket
(the board's normal across the flange axis, with a random 6-D mount error), and the operator
runs the paper's protocol:

* each joint alone through 10 angles evenly spread over +-45 degrees about the home pose;
* 12 free-hand board images for the intrinsics (board near the camera, tilted, all over the view);
* ``--random N`` extra poses (every joint within +-40 degrees of home) and a held-out set.

Poses where the board leaves the view or turns more than ``max_tilt_deg`` from the camera are
skipped, as an operator would, and listed in the truth. Faults can be injected: joint readings
corrupted by a few degrees on a fraction of the images, and boards partly occluded.

The camera is set "a few degrees off the ideal alignment with the base" (the paper's Table 6):
its axes are the root frame's axes (the one nearest the line of sight as the optical axis, image
down along -z of the root) turned by about 3 degrees, at ``camera_distance`` from the board's home
position. Every random draw comes from one seeded generator, so a seed gives the same bytes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..board import BoardSpec
from ..errors import InputError
from ..inputs.captures import write_capture
from ..model.camera import Intrinsics
from ..model.chain import KinematicModel, exp6, invert
from ..model.geometry import look_at
from ..model.placement import Mount
from ..outputs.folder import check_writable
from ..outputs.urdf import write_corrected_urdf
from ..plan.visibility import visible
from ..vision import render as _render
from .images import render_captures
from .recording import Timing, moving_poses, write_recording

KINECT_K = np.array([[1060.0, 0.0, 961.5], [0.0, 1058.0, 539.0], [0.0, 0.0, 1.0]])
KINECT_DIST = np.array([0.06, -0.12, 0.0008, -0.0012, 0.03])

PLAN_COLUMNS = ("predicted_mm",)
"""Columns of plan's joints.csv that are not joints (``plan --task`` adds them): ``--poses``
reads past them."""


@dataclass(frozen=True)
class SimulationOptions:
    """Everything that shapes a simulated capture; defaults follow the paper's rig."""

    seed: int = 0
    """Seed of every random choice."""
    tool_frame: str | None = None
    """Frame the board is bolted to (default: the URDF's flange, guessed)."""
    joint_error_m: float = 3e-3
    """Std of each joint placement's translation error per axis [m]."""
    joint_error_rad: float = float(np.radians(0.6))
    """Std of each joint placement's rotation error per axis [rad]."""
    joint_error_ends: bool = True
    """The first and the last joint's placements get an error too; False: only the joints
    between them (the base and the tool frame as the URDF puts them about their axes, so that
    a hand-eye fit on the nominal kinematics has one true placement)."""
    board: BoardSpec = BoardSpec("chessboard", 9, 6, 0.03)
    """The board (9 x 6 inner corners of 30 mm by default)."""
    image_size: tuple[int, int] = (1920, 1080)
    """(width, height) [px]."""
    image_scale: float = 1.0
    """The images rendered this many times as wide and high, K with them
    (:meth:`pincal.model.camera.Intrinsics.scaled`): 0.5 renders a quarter of the pixels, four
    times as fast, the board's corners then half as finely placed."""
    K: tuple = tuple(map(tuple, KINECT_K))
    """Camera matrix [px]."""
    dist: tuple = tuple(KINECT_DIST)
    """OpenCV distortion (k1, k2, p1, p2, k3)."""
    camera_distance: float = 1.3
    """Camera to board at the home pose [m]."""
    camera_misalignment_deg: float = 3.0
    """Typical angle between the camera's axes and the root frame's [deg]."""
    home: tuple | None = None
    """Home joint values [rad]; None: zero when at least 90% of its sweep images are visible,
    else the seeded candidate with the most."""
    sweep_count: int = 10
    """Angles per joint sweep."""
    sweep_range_deg: float = 45.0
    """Each sweep spans +- this about home [deg]."""
    n_random: int = 0
    """Extra random poses in captures/."""
    n_heldout: int = 20
    """Poses in heldout/."""
    random_range_deg: float = 40.0
    """Random and held-out poses: every joint within +- this of home [deg]."""
    n_intrinsics: int = 12
    """Free-hand intrinsics images (the paper took 12)."""
    max_tilt_deg: float = 55.0
    """Skip poses whose board turns further than this from the camera [deg]."""
    corrupt_fraction: float = 0.0
    """Fraction of captures/ images whose joint reading is corrupted."""
    corrupt_deg: float = 3.0
    """Size of a corruption, added to one joint with a random sign [deg]."""
    n_occluded: int = 0
    """captures/ images whose board is partly occluded."""
    look: _render.Look = field(default_factory=_render.Look)
    """Optics and sensor."""
    workers: int = 0
    """Rendering processes (0: one per CPU core)."""
    mount: str = "eye-to-hand"
    """'eye-to-hand' (board on the tool, camera fixed) or 'eye-in-hand' (camera on the tool,
    looking along the tool's +x from a bracket, at a board fixed in the world)."""
    hand_camera_distance: float = 0.6
    """Eye-in-hand: camera to board at the home pose [m]."""
    observations: str = "images"
    """'images' (rendered), 'poses' (poses.csv: the board frame's pose in the camera frame,
    with noise) or 'points' (points.csv: markers on the tool seen by a tracker at the camera's
    place, with noise)."""
    position_std: float = 1e-4
    """Poses and points: noise of each measured coordinate [m]."""
    noise_seed: int | None = None
    """The measurement noise (rendered images, measured poses and points) drawn from this seed
    beside ``seed``: the same rig and poses, the noise drawn anew (the sessions of one rig);
    None: from ``seed`` itself."""
    drawn_noise: float = 1.0
    """Poses and points: the noise drawn is this times the one stated in capture.yaml (a
    sensor noisier, or more precise, than its data sheet)."""
    orientation_std: float = 5e-4
    """Poses: noise of each measured rotation-vector component [rad]."""
    n_markers: int = 4
    """Points: markers on the tool."""
    camera_moved: tuple = ()
    """A twist (tx, ty, tz [m], rx, ry, rz [rad]) by which the camera is moved in its own frame
    after the rig is drawn (the same seed without it draws the same rig and poses): a camera
    knocked after a calibration."""
    board_moved: tuple = ()
    """The same for the board (in its own frame): a board re-bolted."""
    joint_moved: tuple = ()
    """(joint index, tx, ty, tz [m], rx, ry, rz [rad]): one joint placement of the actual robot
    changed by this twist (added to its correction) after the rig is drawn: a robot repaired
    or crashed."""
    extra_poses: str | None = None
    """A joints.csv (image, <joint>, ...) of poses to render in captures/ after the sweeps and
    random poses (e.g. from ``plan``); poses whose board is not seen are skipped and listed."""
    realism: _render.Realism | None = None
    """captures/ and heldout/ images as a real camera takes them (defocus with distance, motion
    smear, a light gradient and glare, signal-dependent noise, JPEG, the odd cable across the
    board; :class:`pincal.vision.render.Realism`); intrinsics/ images too."""
    draw_links: bool = False
    """Images: the robot's links drawn from its collision meshes where they are in view, in
    front of the board where they pass between it and the camera (partial views and
    occlusions as on a real rig); intrinsics/ images (the board held by hand) have none.
    Eye-to-hand, the board is then a plate on the flange (its face along the tool's +z,
    moved out until the wrist is behind it) instead of the side bracket, which ignores the
    robot's body (on a UR wrist it passes through the board)."""
    bag: str = ""
    """Images: write captures/ as a recording of this format ('ros2-mcap', 'ros2-sqlite3' or
    'ros1') instead of images/ and joints.csv: the arm standing still ``hold_s`` at each pose
    (one frame in the middle), moving ``move_s`` between poses (a frame in the middle of every
    ``moving_every``-th move, which the fit must leave out), joint_states at ``joint_rate_hz``,
    camera_info (the true K and dist) with every frame."""
    compliance: float = 0.0
    """[rad/(N m)] The truth's compliance of each compliant joint (--model compliance's terms:
    the first three moving revolute joints, gravity torques from the URDF's inertias, or unit
    weights where it has none): each actual joint value is its reading plus compliance times
    the gravity torque about its axis."""
    harmonic: float = 0.0
    """[rad] Std of the truth's harmonic coefficients (sin q, cos q, sin 2q, cos 2q of the same
    joints' readings), drawn from the seed."""
    compressed: bool = False
    """The recording's frames as PNG sensor_msgs/CompressedImage (else mono8 Image)."""
    hold_s: float = Timing.hold_s
    move_s: float = Timing.move_s
    moving_every: int = Timing.moving_every
    joint_rate_hz: float = Timing.joint_rate_hz
    """A recording's timing (:class:`pincal.simulate.recording.Timing`)."""


@dataclass(frozen=True)
class Rig:
    """The geometry of one simulated rig (the truth)."""

    actual: KinematicModel
    sensor: np.ndarray
    """The sensor block: camera_T_base, or camera_T_tool eye-in-hand [m]."""
    target: np.ndarray
    """The target block: tool_T_board, or base_T_board eye-in-hand [m]."""
    intrinsics: Intrinsics
    home: np.ndarray
    mount: str = "eye-to-hand"
    terms: object = None
    """The truth's non-geometric terms (:class:`pincal.model.terms.TermSet`), or None."""
    term_values: np.ndarray | None = None
    nominal: KinematicModel | None = None
    """The nominal chain the terms' torques are computed on (as the fit computes them)."""

    def joints(self, joint_values: np.ndarray) -> np.ndarray:
        """The actual joint values (N, n) at readings (N, n): plus the terms."""
        Q = np.atleast_2d(np.asarray(joint_values, float))
        if self.terms is None:
            return Q
        return Q + self.terms.deltas(self.nominal, Q, self.term_values)

    def camera_T_board(self, joint_values: np.ndarray) -> np.ndarray:
        """camera_T_board (N, 4, 4) [m] at joint readings (N, n) of the actual robot."""
        return Mount(self.mount).compose(self.sensor,
                                         self.actual.forward(self.joints(joint_values)),
                                         self.target)

    def truth_frames(self) -> dict:
        """The placements under the report's names."""
        return Mount(self.mount).to_report(self.sensor, self.target)


# ------------------------------------------------------------------------------ geometry
def _bracket_mount(board: BoardSpec, rng: np.random.Generator) -> np.ndarray:
    """tool_T_board: the printed face looks along the tool's +x, 60 mm out from the flange axis
    and 40 mm beyond the flange, plus a random mount error (a few mm, a few degrees)."""
    R = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])  # x_b, y_b, z_b
    return _mount(board, R, np.array([0.06, 0.0, 0.04]), rng)


def _mount(board: BoardSpec, R: np.ndarray, centre_tool: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    """tool_T_board with the board's axes ``R`` (columns x_b, y_b, z_b in the tool frame) and
    its centre at ``centre_tool`` [m], times a random mount error (4 mm, 3 degrees per axis)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = centre_tool - R @ board.centre()
    err = np.concatenate([rng.normal(0, 0.004, 3), rng.normal(0, np.radians(3.0), 3)])
    return T @ exp6(err)


def _flange_mount(board: BoardSpec, rng: np.random.Generator) -> np.ndarray:
    """tool_T_board of a plate bolted to the flange: the printed face looks along the tool's
    +z, 40 mm beyond the flange, its centre 30 mm off the flange axis (so the last joint moves
    it on a circle), plus a random mount error (a few mm, a few degrees). Nothing of the robot
    is in front of it but what folds round to the front."""
    R = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # x_b, y_b, z_b
    return _mount(board, R, np.array([0.03, 0.0, 0.04]), rng)


BOARD_CLEARANCE_M = 0.01
"""[m] Drawing the robot: the least gap between the board's face and the wrist in front of it."""


def _clear_of_wrist(actual: KinematicModel, tool_T_board: np.ndarray,
                    board: BoardSpec) -> np.ndarray:
    """tool_T_board moved out along the board's normal (a longer bracket) until no part of the
    wrist is in front of the board's face: the links moved by the last two chain joints, with
    the last joint turned through a full circle (what turns about the tool is swept), are at
    least ``BOARD_CLEARANCE_M`` behind the face wherever they lie over the board (2 cm margin
    round it)."""
    from ..body.collision import LinkGeometry

    geo = LinkGeometry(actual.source, actual.joint_names)
    names = actual.joint_names
    near = [a or b for a, b in zip(geo.moving_with(names[-1]),
                                   geo.moving_with(names[-2] if len(names) > 1 else names[-1]),
                                   strict=True)]
    x0, y0, x1, y1 = board.extent()
    m = board.square_size + 0.02
    worst = 0.0
    q = np.zeros(actual.n)
    for ang in np.linspace(-np.pi, np.pi, 16, endpoint=False):
        q[-1] = ang
        board_T_root = invert(actual.forward(q[None])[0] @ tool_T_board)
        for keep, (_, V, _) in zip(near, geo.at(q, actual.corrections), strict=True):
            if not keep:
                continue
            P = V @ board_T_root[:3, :3].T + board_T_root[:3, 3]
            over = ((P[:, 0] > x0 - m) & (P[:, 0] < x1 + m) & (P[:, 1] > y0 - m)
                    & (P[:, 1] < y1 + m))
            if over.any():  # the face looks along -z: a point with z < 0 is in front
                worst = max(worst, float(-P[over, 2].min()))
    if worst <= -BOARD_CLEARANCE_M:
        return tool_T_board
    shift = np.eye(4)
    shift[2, 3] = -(worst + BOARD_CLEARANCE_M)
    return tool_T_board @ shift


def _camera_for(root_T_board: np.ndarray, board: BoardSpec, distance: float,
                misalignment: np.ndarray) -> np.ndarray:
    """camera_T_base looking at the board's centre along its z, snapped to the root axes."""
    centre = root_T_board[:3, :3] @ board.centre() + root_T_board[:3, 3]
    view = root_T_board[:3, 2]  # the camera looks along +z of the board
    axes = np.vstack([np.eye(3), -np.eye(3)])
    snap = axes[np.argmax(axes @ view)]
    if np.degrees(np.arccos(np.clip(snap @ view, -1, 1))) < 30.0:
        view = snap
    up = np.array([0.0, 0.0, 1.0]) if abs(view[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    root_T_cam = look_at(centre - distance * view, centre, up)
    # turn the camera about its own axes by the misalignment, keeping the board in the middle
    tilt = np.eye(4)
    tilt[:3, :3] = exp6(np.concatenate([np.zeros(3), misalignment]))[:3, :3]
    root_T_cam_tilted = root_T_cam @ tilt
    root_T_cam_tilted[:3, 3] = centre - distance * root_T_cam_tilted[:3, 2]
    return invert(root_T_cam_tilted)


PRISMATIC_SPAN_M = 0.05
"""[m] A prismatic joint's sweep and random range about home (a revolute one's is in degrees)."""


def joint_spans(kin: KinematicModel, span_rad: float) -> np.ndarray:
    """Per chain joint, the half-range about home: ``span_rad`` for a revolute joint,
    :data:`PRISMATIC_SPAN_M` for a prismatic one (n,)."""
    return np.array([PRISMATIC_SPAN_M if c.kind == "prismatic" else span_rad
                     for c in kin.chain], float)


def sweep_poses(home: np.ndarray, count: int, span, lower=None,
                upper=None) -> list[tuple[str, np.ndarray]]:
    """The paper's protocol: each joint alone through ``count`` values over +-span about home
    (``span`` per joint or one for all), kept within the joint's limits ``lower`` .. ``upper``
    (the sweep cut where it would pass one)."""
    out = []
    n = len(home)
    span = np.broadcast_to(np.asarray(span, float), (n,))
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, float)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, float)
    for j in range(n):
        a, b = max(home[j] - span[j], lo[j]), min(home[j] + span[j], hi[j])
        for k, v in enumerate(np.linspace(a, b, count)):
            q = home.copy()
            q[j] = v
            out.append((f"j{j + 1}_{k:02d}.png", q))
    return out


def _count_visible(rig: Rig, poses, board, intr, size, tilt):
    if not poses:
        return 0
    T = rig.camera_T_board(np.array([q for _, q in poses]))
    return sum(visible(Ti, board, intr, size, tilt) for Ti in T)


def _hand_camera(board: BoardSpec, rng: np.random.Generator) -> np.ndarray:
    """camera_T_tool of a camera on a bracket: looking along the tool's +x, 60 mm out from the
    flange axis and 40 mm beyond the flange, plus a random mount error."""
    R = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # x_c, y_c, z_c
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.06, 0.0, 0.04]
    err = np.concatenate([rng.normal(0, 0.004, 3), rng.normal(0, np.radians(3.0), 3)])
    return invert(T @ exp6(err))


def _world_board(root_T_camera: np.ndarray, board: BoardSpec, distance: float,
                 misalignment: np.ndarray) -> np.ndarray:
    """base_T_board: the board facing the camera at ``distance`` on its optical axis, turned
    by the misalignment about its centre."""
    cam_T_board = np.eye(4)
    cam_T_board[:3, :3] = exp6(np.concatenate([np.zeros(3), misalignment]))[:3, :3]
    cam_T_board[:3, 3] = [0.0, 0.0, distance]
    cam_T_board[:3, 3] -= cam_T_board[:3, :3] @ board.centre()
    return root_T_camera @ cam_T_board


def build_rig(nominal: KinematicModel, opts: SimulationOptions,
              rng: np.random.Generator) -> Rig:
    """Draw the actual robot, the board mount, the home pose and the camera."""
    n = nominal.n
    errors = np.column_stack([rng.normal(0, opts.joint_error_m, (n, 3)),
                              rng.normal(0, opts.joint_error_rad, (n, 3))])
    if not opts.joint_error_ends:
        errors[[0, -1]] = 0.0
    actual = nominal.with_corrections(errors)
    hand = opts.mount == "eye-in-hand"
    if hand:
        tool_T_board = _hand_camera(opts.board, rng)
    elif opts.draw_links:  # the robot in view: a plate on the flange, clear of the wrist
        tool_T_board = _clear_of_wrist(actual, _flange_mount(opts.board, rng), opts.board)
    else:
        tool_T_board = _bracket_mount(opts.board, rng)
    mis = rng.normal(0, 1, 3)
    mis = np.radians(opts.camera_misalignment_deg) * mis / np.linalg.norm(mis)
    intr = Intrinsics(np.array(opts.K, float), np.array(opts.dist, float),
                      opts.image_size).scaled(opts.image_scale)
    iv = intr.vector()
    span = joint_spans(nominal, np.radians(sweep_range_deg(opts)))
    lo, hi = nominal.limits()
    if opts.home is not None:
        home = np.array(opts.home, float)
        if home.shape != (n,):
            raise InputError(f"--home needs {n} joint values ({', '.join(nominal.joint_names)})",
                             culprit="--home")
        candidates = [home]
    else:
        cand_rng = np.random.default_rng([opts.seed, 7])
        candidates = [np.zeros(n)] + list(
            cand_rng.uniform(np.maximum(lo, -np.pi) * 0.6, np.minimum(hi, np.pi) * 0.6,
                             (150, n)))
    best, best_score = None, -1
    for home in candidates:
        home = np.where(hi - lo > 2 * span, np.clip(home, lo + span, hi - span),
                        np.clip(home, lo, hi))
        if hand:  # tool_T_board holds camera_T_tool here
            root_T_cam = actual.forward(home[None])[0] @ invert(tool_T_board)
            rig = Rig(actual, tool_T_board, _world_board(root_T_cam, opts.board,
                                                         opts.hand_camera_distance, mis),
                      intr, home, "eye-in-hand")
        else:
            root_T_board = actual.forward(home[None])[0] @ tool_T_board
            cam = _camera_for(root_T_board, opts.board, opts.camera_distance, mis)
            rig = Rig(actual, cam, tool_T_board, intr, home)
        score = _count_visible(rig, sweep_poses(home, opts.sweep_count, span, lo, hi),
                               opts.board, iv,
                               intr.image_size, opts.max_tilt_deg)
        if score > best_score:
            best, best_score = rig, score
        # the paper's zero home is kept when an operator would lose at most a tenth of it
        if score >= 0.9 * n * opts.sweep_count:
            break
    return _with_terms(_moved(best, opts), nominal, opts)


def _with_terms(rig: Rig, nominal: KinematicModel, opts: SimulationOptions) -> Rig:
    """The rig with the truth's non-geometric terms (``compliance``, ``harmonic``): the terms
    of --model's defaults on joint values spread as the random poses are, drawn from their own
    seeded stream (the rig and the poses stay those of the same seed without them)."""
    if not (opts.compliance or opts.harmonic):
        return rig
    from ..model.terms import term_set

    rng = np.random.default_rng([opts.seed, 4])
    span = joint_spans(nominal, np.radians(random_range_deg(opts)))
    Q = rig.home + rng.uniform(-span, span, (200, nominal.n))
    kind = ("full" if opts.compliance and opts.harmonic else
            "compliance" if opts.compliance else "harmonic")
    terms = term_set(nominal, Q, kind, bounded=False)
    values = np.array([opts.compliance if t.kind == "compliance" else
                       rng.normal(0.0, opts.harmonic) for t in terms.terms])
    return replace(rig, terms=terms, term_values=values, nominal=nominal)


def _moved(rig: Rig, opts: SimulationOptions) -> Rig:
    """The rig after ``camera_moved``, ``board_moved`` and ``joint_moved`` (no random draw)."""
    sensor, target, actual = rig.sensor, rig.target, rig.actual
    if len(opts.camera_moved):  # the camera's pose in its carrier's frame, moved in its own
        sensor = exp6(-np.asarray(opts.camera_moved, float)) @ sensor
    if len(opts.board_moved):
        target = target @ exp6(np.asarray(opts.board_moved, float))
    if len(opts.joint_moved):
        j, twist = int(opts.joint_moved[0]), np.asarray(opts.joint_moved[1:], float)
        extra = np.zeros((actual.n, 6))
        extra[j] = twist
        actual = actual.with_corrections(actual.corrections + extra)
    return replace(rig, sensor=sensor, target=target, actual=actual)


def extra_poses(path, kin: KinematicModel) -> list[tuple[str, np.ndarray]]:
    """``--poses``: [(image name, chain joint values)] of a joints.csv (a plan's output: the
    next.csv of ``plan --task`` carries each pose's predicted accuracy after the joints, which
    is passed over)."""
    from ..inputs.captures import read_joints_csv

    header, names, table = read_joints_csv(Path(path), None)
    keep = [k for k, h in enumerate(header) if h not in PLAN_COLUMNS]
    header, table = [header[k] for k in keep], table[:, keep]
    Q = table[:, kin.column_indices(list(header), f"{path} header")]
    return list(zip(names, Q, strict=True))


def sweep_range_deg(opts: SimulationOptions) -> float:
    """The sweeps' half range [deg]: ``sweep_range_deg``, or 15 eye-in-hand when left at the
    default 45 (a hand camera turned by 45 degrees loses the board)."""
    if opts.mount == "eye-in-hand" and opts.sweep_range_deg == 45.0:
        return 15.0
    return opts.sweep_range_deg


def random_range_deg(opts: SimulationOptions) -> float:
    """Random poses' half range [deg]: ``random_range_deg``, or 15 eye-in-hand at the default."""
    if opts.mount == "eye-in-hand" and opts.random_range_deg == 40.0:
        return 15.0
    return opts.random_range_deg


def random_visible_poses(rig: Rig, board: BoardSpec, count: int, range_rad,
                         rng: np.random.Generator, max_tilt_deg: float, prefix: str,
                         max_tries: int = 200) -> list[tuple[str, np.ndarray]]:
    """``count`` random poses near home whose board is seen (each drawn until visible), each
    joint within +-``range_rad`` of home (one for all, or per joint) and within its limits."""
    lo, hi = rig.actual.limits()
    out = []
    iv = rig.intrinsics.vector()
    for k in range(count):
        for _ in range(max_tries):
            q = np.clip(rig.home + rng.uniform(-range_rad, range_rad, rig.home.size), lo, hi)
            T = rig.camera_T_board(q)[0]
            if visible(T, board, iv, rig.intrinsics.image_size, max_tilt_deg):
                out.append((f"{prefix}{k:03d}.png", q))
                break
    return out


def freehand_poses(board: BoardSpec, intrinsics: Intrinsics, count: int,
                   rng: np.random.Generator, max_tries: int = 500) -> list[np.ndarray]:
    """camera_T_board of boards held near the camera, tilted, spread over the image."""
    iv = intrinsics.vector()
    w, h = intrinsics.image_size
    out = []
    K = intrinsics.K
    while len(out) < count:
        for _ in range(max_tries):
            u, v = rng.uniform(0.2 * w, 0.8 * w), rng.uniform(0.2 * h, 0.8 * h)
            depth = rng.uniform(0.45, 0.85)
            centre = depth * np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0])
            axis = rng.normal(0, 1, 3)
            axis[2] = 0.0
            axis /= np.linalg.norm(axis)
            tilt = rng.uniform(np.radians(10), np.radians(40))
            R = exp6(np.concatenate([np.zeros(3), axis * tilt]))[:3, :3]
            R = R @ exp6(np.array([0, 0, 0, 0, 0, rng.uniform(-0.4, 0.4)]))[:3, :3]
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = centre - R @ board.centre()
            if visible(T, board, iv, intrinsics.image_size, 60.0):
                out.append(T)
                break
        else:
            raise RuntimeError("could not place a free-hand board in view")
    return out


# ------------------------------------------------------------------------------ rendering


# ------------------------------------------------------------------------------ simulate
def simulate(urdf: str | Path, out: str | Path, opts: SimulationOptions,
             progress_factory=None) -> dict:
    """Write OUT/captures, OUT/heldout and OUT/truth; returns a summary dict."""
    urdf, out = Path(urdf), Path(out)
    tool = opts.tool_frame or KinematicModel.default_tool_frame(urdf)
    nominal = KinematicModel.from_urdf(urdf, tool)
    if out.resolve() == urdf.resolve().parent or out.resolve() in urdf.resolve().parents:
        raise InputError(f"{out}: the output folder holds the input URDF; choose another",
                         culprit=str(out))
    check_writable(out)
    if opts.observations == "points" and opts.mount != "eye-to-hand":
        raise InputError("points are measured by a fixed tracker: --observations points needs "
                         "--mount eye-to-hand", culprit="--mount")
    rng = np.random.default_rng(opts.seed)
    rig = build_rig(nominal, opts, rng)
    board, intr = opts.board, rig.intrinsics
    iv = intr.vector()
    span = joint_spans(nominal, np.radians(sweep_range_deg(opts)))
    rr = joint_spans(nominal, np.radians(random_range_deg(opts)))

    def camera_T_board(q):
        return rig.camera_T_board(q)[0]

    sweeps = [(nm, q) for nm, q in sweep_poses(rig.home, opts.sweep_count, span,
                                               *nominal.limits())
              if nominal.chain[int(nm[1:nm.index("_")]) - 1].follows is None]  # no mimic's
    kept, skipped = [], []
    for name, q in sweeps:
        (kept if visible(camera_T_board(q), board, iv, intr.image_size, opts.max_tilt_deg)
         else skipped).append((name, q))
    randoms = random_visible_poses(rig, board, opts.n_random, rr, rng, opts.max_tilt_deg, "r")
    heldout = random_visible_poses(rig, board, opts.n_heldout, rr, rng, opts.max_tilt_deg, "h")
    freehand = freehand_poses(board, intr, opts.n_intrinsics, rng)
    extras = []
    if opts.extra_poses:
        for name, q in extra_poses(opts.extra_poses, nominal):
            (extras if visible(camera_T_board(q), board, iv, intr.image_size, opts.max_tilt_deg)
             else skipped).append((name, q))
    captures = kept + randoms + extras

    # faults on captures/ (never on heldout/)
    readings = {name: q.copy() for name, q in captures}
    corrupted = []
    n_bad = int(round(opts.corrupt_fraction * len(captures)))
    for i in sorted(rng.choice(len(captures), size=n_bad, replace=False).tolist()):
        name = captures[i][0]
        j = int(rng.integers(nominal.n))
        off = float(np.radians(opts.corrupt_deg) * rng.choice([-1.0, 1.0]))
        readings[name][j] += off
        corrupted.append({"image": name, "joint": nominal.joint_names[j], "offset_rad": off})
    occluded = sorted(rng.choice(len(captures), size=min(opts.n_occluded, len(captures)),
                                 replace=False).tolist())
    occluded_names = [captures[i][0] for i in occluded]

    cap_dir, held_dir, truth_dir = out / "captures", out / "heldout", out / "truth"
    extra: dict = {}
    if opts.observations == "images":
        for d in (cap_dir / "images", cap_dir / "intrinsics", held_dir / "images", truth_dir):
            d.mkdir(parents=True, exist_ok=True)
        write_capture(cap_dir, board, intr.image_size, tool, nominal.reading_names,
                      [(nm, nominal.readings(readings[nm])) for nm, _ in captures],
                      mount=opts.mount, tolerances=drawn_tolerances(opts))
        write_capture(held_dir, board, intr.image_size, tool, nominal.reading_names,
                      [(nm, nominal.readings(q)) for nm, q in heldout],
                      K=intr.K, dist=intr.dist, mount=opts.mount)
        moving = (moving_poses([q for _, q in captures], opts.moving_every) if opts.bag
                  else [])
        render_captures(opts, rig, captures, heldout, freehand, occluded_names, cap_dir,
                         held_dir, progress_factory, moving)
        if opts.bag:
            extra["recording"] = write_recording(opts, nominal, captures, readings, moving,
                                                  cap_dir, intr)
    elif opts.observations in ("poses", "points"):
        truth_dir.mkdir(parents=True, exist_ok=True)
        noise = np.random.default_rng([opts.seed, 2])
        extra = _write_measured(opts, rig, nominal, tool, captures, readings, heldout, cap_dir,
                                held_dir, noise)
        freehand = []
    else:
        raise InputError(f"--observations must be images, poses or points, not "
                         f"'{opts.observations}'", culprit="--observations")

    write_corrected_urdf(urdf, truth_dir / "truth.urdf",
                         dict(zip(nominal.joint_names, rig.actual.corrections, strict=True)))
    truth = {
        "robot": str(urdf), "tool_frame": tool, "seed": opts.seed, "mount": opts.mount,
        "observations": opts.observations, **rig.truth_frames(), **extra,
        "K": intr.K.tolist(), "dist": intr.dist.tolist(), "image_size": list(intr.image_size),
        "home": rig.home.tolist(),
        "joint_corrections": {nm: c.tolist() for nm, c in
                              zip(nominal.joint_names, rig.actual.corrections, strict=True)},
        "joint_corrections_convention": "parent_M_j = parent_M_j(nominal) . exp(x_j), "
                                        "x_j = (v [m], w [rad]) in the joint frame",
        "images": {name: q.tolist() for name, q in captures},
        "heldout": {name: q.tolist() for name, q in heldout},
        "intrinsics_images": {f"i{k:02d}.png": T.tolist() for k, T in enumerate(freehand)},
        "skipped": [{"image": nm, "joints": q.tolist(),
                     "reason": "board out of view or turned away"} for nm, q in skipped],
        "corrupted": corrupted, "occluded": occluded_names,
        "options": _options_dict(opts),
    }
    if rig.terms is not None:  # report.json's model entry, as a fit writes it
        truth["model"] = {**rig.terms.to_dict(), "terms": [
            {**t, "value": float(v)} for t, v in zip(rig.terms.to_dict()["terms"],
                                                     rig.term_values, strict=True)]}
    (truth_dir / "truth.json").write_text(json.dumps(truth, indent=1))
    return {"captures": len(captures), "sweeps": len(kept), "skipped": len(skipped),
            "random": len(randoms), "extra": len(extras), "heldout": len(heldout),
            "intrinsics": len(freehand),
            "corrupted": len(corrupted), "occluded": len(occluded_names), "out": str(out),
            "tool_frame": tool,
            **({"recording": extra["recording"]["path"]} if "recording" in extra else {})}


def _write_measured(opts, rig: Rig, nominal, tool, captures, readings, heldout, cap_dir,
                    held_dir, rng) -> dict:
    """poses.csv or points.csv (with capture.yaml) for captures/ and heldout/; returns what the
    truth adds (the tool points)."""
    import yaml

    from ..inputs.measurements import write_points_csv, write_poses_csv

    doc = {"observations": opts.observations, "tool_frame": tool, "mount": opts.mount,
           "position_std": opts.position_std,
           **({"tolerances": drawn_tolerances(opts)} if drawn_tolerances(opts) else {})}
    if opts.observations == "poses":
        doc["orientation_std"] = opts.orientation_std
    if opts.noise_seed is not None:  # the rig and poses of the seed, the noise drawn anew
        rng = np.random.default_rng([opts.seed, 11, opts.noise_seed])
    markers = [f"m{k}" for k in range(opts.n_markers)]
    # markers on the tool: spread over a 0.1 m cube off the flange (a tracker's nest plate)
    mk_rng = np.random.default_rng([opts.seed, 3])
    table = np.array([0.05, 0.0, 0.05]) + mk_rng.uniform(-0.06, 0.06, (opts.n_markers, 3))
    for folder, rows, measured in ((cap_dir, captures, readings),
                                   (held_dir, heldout, {nm: q for nm, q in heldout})):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "capture.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
        ids = [nm.rsplit(".", 1)[0] for nm, _ in rows]
        Q_true = np.array([q for _, q in rows]).reshape(-1, nominal.n)
        Q_read = np.array([measured[nm] for nm, _ in rows]).reshape(-1, nominal.n)
        T = rig.camera_T_board(Q_true)
        if opts.observations == "poses":
            noisy = []
            for Ti in T:
                e = np.concatenate([rng.normal(0, opts.position_std * opts.drawn_noise, 3),
                                    rng.normal(0, opts.orientation_std * opts.drawn_noise,
                                               3)])
                Tn = exp6(np.concatenate([np.zeros(3), e[3:]])) @ Ti
                Tn[:3, 3] = Ti[:3, 3] + e[:3]
                noisy.append(Tn)
            write_poses_csv(folder / "poses.csv", ids, np.array(noisy), nominal.reading_names,
                            nominal.readings(Q_read))
        else:
            # points are on the tool: the sensor sees camera_T_base . root_T_tool . p
            F = rig.sensor @ rig.actual.forward(rig.joints(Q_true))
            pi = np.repeat(np.arange(len(rows)), opts.n_markers)
            mi = np.tile(np.arange(opts.n_markers), len(rows))
            P = np.einsum("nij,kj->nki", F[:, :3, :3], table) + F[:, None, :3, 3]
            P = P.reshape(-1, 3) + rng.normal(0, opts.position_std * opts.drawn_noise,
                                              (len(pi), 3))
            write_points_csv(folder / "points.csv", ids, markers, pi, mi, P,
                             nominal.reading_names, nominal.readings(Q_read))
    if opts.observations == "points":
        return {"tool_points": {m: p.tolist() for m, p in zip(markers, table, strict=True)}}
    return {}


def _options_dict(opts: SimulationOptions) -> dict:
    d = asdict(opts)
    d.pop("workers")  # how fast, not what: the same bytes with any number of processes
    d["board"] = opts.board.to_dict()
    d["K"] = [list(r) for r in opts.K]
    d["dist"] = list(opts.dist)
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist")
                                 else str(o)))


def drawn_tolerances(opts) -> dict | None:
    """capture.yaml's ``tolerances`` of a simulated rig: the spread its joint errors were drawn
    from (every origin component and zero, ``joint_error_m`` and ``joint_error_rad``), so that
    the fit's prior is the simulator's own; None (the defaults) when no error was drawn (a
    truth URDF given instead)."""
    if not (opts.joint_error_m > 0 and opts.joint_error_rad > 0):
        return None
    mrad = round(float(opts.joint_error_rad) * 1e3, 6)
    return {"translation_mm": round(float(opts.joint_error_m) * 1e3, 6), "rotation_mrad": mrad,
            "offset_mrad": mrad}
