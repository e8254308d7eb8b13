"""Every knob of fit and plan, with its default, unit and command-line flag.

Each field's ``metadata`` carries its ``help`` (with the unit) and its ``flag``; a field with
``flag=None`` has no command-line flag and says why in ``why_no_flag`` (docs/commands.md lists
them all). :func:`pincal.cli` builds the flags of ``fit`` and ``plan`` from these fields, so the
mapping is one to one by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields


def _opt(default, help: str, flag: str | None = "", why_no_flag: str = "", choices=None,
         kind=None):
    """A documented option; ``flag=''`` derives --the-field-name; ``kind``: the value's type
    when the default (None) does not say it."""
    return field(default=default, metadata={"help": help, "flag": flag,
                                            "why_no_flag": why_no_flag, "choices": choices,
                                            "kind": kind or type(default)})


@dataclass(frozen=True)
class FitOptions:
    """Settings of the fit: which parameters, the robust solve, the rejections, the solver."""

    # ---------------------------------------------------------------- what is fitted
    params: str = _opt("full", "parameter set: full (every joint placement + the sensor and "
                       "target placements, reduced to the identifiable set), paper (the "
                       "paper's 36: 28 D-H + 6 base + 2 board; eye-to-hand images only), "
                       "offsets (each joint's zero offset + the placements: what a robot "
                       "controller accepts; also written as joint_offsets.yaml) or placements "
                       "(hand-eye only: the URDF's kinematics held)",
                       choices=("full", "paper", "offsets", "placements"))
    fix: tuple = _opt((), "hold these parameters at their start: report.json's parameter names "
                      "(joint3.tz, camera_T_base.rx, intrinsics.k3, ...) or whole blocks "
                      "(joint3, tool_T_board; intrinsics = --hold-intrinsics)", kind=str)
    free: tuple = _opt((), "fit these parameters too (names as for --fix), beyond the --params "
                       "set; the identifiability analysis still fixes what the data cannot "
                       "see", kind=str)
    model: str = _opt("geometric", "non-geometric terms identified with the geometry: "
                      "geometric (none: the joint origins alone), compliance (a deflection "
                      "of each chosen joint proportional to the gravity torque about its "
                      "axis), lateral (compliance, and the joint bending across its axis by "
                      "the gravity moment about each direction there), harmonic (sin q, cos q, "
                      "sin 2q, cos 2q of each chosen joint's angle), full (compliance and "
                      "harmonic; on a tree lateral too) or auto (the one of these that "
                      "predicts best in a k-fold cross-validation on the fit's own rows); "
                      "written to "
                      "compensation.yaml, calibrated.urdf holding the geometric fit",
                      choices=("geometric", "compliance", "lateral", "harmonic", "full", "auto"))
    model_joints: tuple = _opt((), "the chain joints that take the --model terms (default: the "
                               "first three revolute ones that move, an arm's shoulder and "
                               "elbow, on a tree every one; compliance not on one whose "
                               "gravity torque stays below 0.5 percent of the largest joint's, a "
                               "vertical axis: report.json model.near_zero_torque)",
                               kind=str)
    weights: tuple = _opt((), "compliance from unit weights at these frames' origins instead of "
                          "the URDF's inertias (default for a URDF without inertias: the "
                          "third and fifth moving joints' origins, an arm's elbow and wrist "
                          "centre)",
                          kind=str)
    payload: float = _opt(0.0, "[kg] compliance from the URDF's inertias: a mass at the tool "
                          "frame's origin beside them (the board, its bracket)")
    per_session: tuple = _opt((), "several sessions: these joints take a placement of their "
                              "own in each session (JOINT: all six components; JOINT.rz: that "
                              "one; auto: the joints the sessions' per-joint F tests name, one "
                              "a round, while they name one); the last session's is "
                              "calibrated.urdf's, the earlier ones' are written as JOINT@LABEL "
                              "parameters (what changed: a repair, a re-mastering)", kind=str)
    folds: int = _opt(5, "--model auto: folds of the cross-validation [rows]")
    session_noise: bool = _opt(True, "several sessions: each weighed by its own noise "
                               "(variance components estimated from its residuals, iterated "
                               "with the robust weights; report.json sessions[k].noise); "
                               "--no-session-noise: one noise level for all",
                               flag="--no-session-noise")
    tolerance_prior: bool = _opt(True, "estimate every kinematic parameter with a Gaussian "
                                 "prior about its URDF value, its width the robot's tolerance "
                                 "(capture.yaml tolerances:, --tolerance-mm, --tolerance-mrad; "
                                 "defaults in docs/method.md): the maximum a posteriori fit, "
                                 "what the data cannot see bounded by its tolerance; "
                                 "--no-tolerance-prior: what the data see too weakly "
                                 "(--max-param-std-*) is held at its start instead",
                                 flag="--no-tolerance-prior")
    prior: str = _opt(None, "an earlier calibration's report.json: its estimate and posterior "
                      "covariance of the kinematics as the prior (a recalibration from a few "
                      "new images after a repair); a parameter the new data put more than "
                      "4 sigma from it is released to its tolerance and named (report.json "
                      "prior.released)", kind=str)
    tolerance_mm: float = _opt(None, "[mm] the prior's width of a joint origin's translation "
                               "(over capture.yaml's; default 2.0)", kind=float)
    tolerance_mrad: float = _opt(None, "[mrad] the prior's width of a joint origin's rotation "
                                 "(over capture.yaml's; default 3.0, a joint's zero 10.0, or "
                                 "this when larger)", kind=float)
    refine_intrinsics: bool = _opt(False, "refine K and dist jointly with the kinematics "
                                   "(images only) even when capture.yaml or camera_info gives "
                                   "them; when they were calibrated from the images (a "
                                   "covariance known), they are refined by default, held near "
                                   "calibrateCamera's estimate by its covariance (a prior)")
    hold_intrinsics: bool = _opt(False, "hold K and dist at calibrateCamera's estimate (or "
                                 "the given ones) instead; their uncertainty is then added to "
                                 "the covariance to first order")
    intrinsics_prior: bool = _opt(True, "when the intrinsics are refined and were calibrated "
                                  "from the images: hold them near calibrateCamera's estimate "
                                  "by its covariance (a Gaussian prior); off, they are held "
                                  "unless --refine-intrinsics asks, which then fixes the weakly "
                                  "seen ones", flag="--no-intrinsics-prior")
    intrinsics_robot_images: bool = _opt(True, "let the robot images join the intrinsics/ "
                                         "images in cv2.calibrateCamera when capture.yaml "
                                         "gives no K", flag="--intrinsics-from",
                                         choices=("all", "intrinsics"))
    intrinsics_max_views: int = _opt(100, "most board views cv2.calibrateCamera is given "
                                     "(all intrinsics/ images first, then robot images evenly "
                                     "spread): its time grows faster than the number of "
                                     "views (0.12 s at 94; calibrateCameraExtended, used "
                                     "before, took 0.3 s at 94 and over 10 s at 300) while "
                                     "the intrinsics gain little past a hundred")
    recover_boards: bool = _opt(True, "images whose board the search missed (a cable or a "
                                "link across it, a glare) are searched again where the fit "
                                "puts the board, the corners the image and the fit agree on "
                                "kept, and the fit run again with them (images only, not from "
                                "--observations)", flag="--no-recover")
    row_std: bool = _opt(True, "measured poses with their own standard deviation per row "
                         "(poses.csv std_x, std_y, std_z): weigh each row by its noise beside "
                         "each pose's own error (report.json noise.rows); off, every row alike",
                         flag="--no-row-std")
    reidentify: bool = _opt(True, "measured poses: rows whose target was measured as the same "
                            "body turned 20 degrees or more (a marker body re-identified, its "
                            "axes permuted), 3 or more agreeing on the turn, are taken back to "
                            "the body's first identification and the fit run again "
                            "(report.json reidentified)", flag="--no-reidentify")
    detection_weights: bool = _opt(False, "weigh each image's corners by its detection "
                                   "quality (s0 / max(s_i, s0))^2, s_i its solvePnP RMS [px], "
                                   "s0 their median")
    # ---------------------------------------------------------------- rough stage
    sweep_tol: float = _opt(2e-3, "[rad or m] how far a joint reading may be from home and "
                            "still count as home when sweeps are found (encoder noise)")
    rough_prior_m: float = _opt(0.01, "[m] std of the rough stage's weak prior on each joint "
                                "placement's translation (what the axes cannot see)")
    rough_prior_deg: float = _opt(3.0, "[deg] std of the rough stage's weak prior on each "
                                  "joint placement's rotation")
    min_sweep_images: int = _opt(3, "fewest sweep images (board found) that measure an axis")
    min_images: int = _opt(6, "fewest robot images with a board (or robot poses) a fit "
                           "accepts, and keeps after rejections")
    # ---------------------------------------------------------------- robust solve
    robust: bool = _opt(True, "Huber loss, then rejection of bad images and corners (off: "
                        "plain least squares)", flag="--no-robust")
    irls_passes: int = _opt(1, "Levenberg-Marquardt solves with Huber's weights before the "
                            "rejections (each warm-started; a round that rejects an image "
                            "solves again)")
    robust_units_per_image: int = _opt(16, "the robust passes use at most this many corners "
                                       "(units) of each image, spread over the board (0: "
                                       "all); rejections and the final solve use them all")
    coarse_tol: float = _opt(1e-3, "ftol and xtol of the solves whose result is not the "
                             "calibration: the robust passes (they set the weights and find the "
                             "outliers) and the classic model (the 'before', its cost to 0.1%); "
                             "the final solve runs to ftol and xtol")
    intrinsics_units_per_image: int = _opt(16, "what the intrinsics' uncertainty adds to the "
                                           "covariance is computed on at most this many inlier "
                                           "corners of each image, spread over the board (0: "
                                           "all)")
    classic_units_per_image: int = _opt(8, "the classic model (the 'before') is fitted to at "
                                        "most this many corners of each image, spread over "
                                        "the board (0: all)")
    huber_k: float = _opt(1.345, "Huber's threshold in robust sigmas (1.345: 95% efficiency "
                          "on Gaussian noise)")
    scale_floor_px: float = _opt(0.02, "[px] floor of the robust sigma for corners "
                                 "(detection is no better than this on a real camera; "
                                 "clean rendered corners come to 0.006-0.009 px)")
    scale_floor_noise: float = _opt(0.05, "floor of the robust sigma for poses and points, in "
                                    "units of the stated noise")
    reject_rounds: int = _opt(5, "most rounds of rejection and re-solve (they stop when none "
                              "changes)")
    image_k: float = _opt(8.0, "image rejection: median residual above median + image_k x "
                          "1.4826 MAD over the images ...")
    image_floor: float = _opt(4.0, "... and above image_floor x their median ...")
    image_floor_px: float = _opt(0.2, "[px] ... and, for corners, above this: with corners found "
                                 "to 0.02 px, 4x the median had rejected good oblique views at "
                                 "0.1 px, while a wrong joint reading moves its corners by "
                                 "pixels")
    corner_k: float = _opt(6.0, "corner (unit) rejection: residual above corner_k x the robust "
                           "sigma x sqrt(components)")
    corner_sigma_floor: float = _opt(0.03, "floor of the sigma in corner rejection, in "
                                     "residual units (px for images): a corner within "
                                     "corner_k x 0.03 x sqrt(2) = 0.25 px of the model is "
                                     "never rejected (Huber's weights temper it; with corners "
                                     "found to 0.01-0.03 px a 0.1 px one would be '6 sigma' "
                                     "and cost a re-solve)")
    # ---------------------------------------------------------------- quality gates
    max_rejected: float = _opt(0.2, "gate: most fraction of the used rows the fit may reject "
                               "as outliers (rows without a board are reported, not counted)")
    max_rms_px: float = _opt(2.0, "gate [px]: most final RMS corner residual (images)")
    max_robot_error_mm: float = _opt(20.0, "hand-eye gate [mm] (--hand-eye, --params "
                                     "placements; replaces --max-rms-px there): most median "
                                     "distance of the target from where the tool poses put it; "
                                     "beyond any robot's own error the result is wrong (the "
                                     "wrong mount, poses that are not the images'); at least "
                                     "3x the error the robot's tolerances predict at the rows")
    max_robot_error_deg: float = _opt(2.0, "hand-eye gate [deg]: the same for the target's "
                                      "orientation (images: each board's own PnP pose)")
    max_std_mm: float = _opt(5.0, "gate [mm]: most predicted tool position std over the captured "
                             "range, and most expected error at the captured poses (RMS: the "
                             "model's and each pose's own) (a guard against absurd models, "
                             "not a grade)")
    # ---------------------------------------------------------------- the solver
    max_nfev: int = _opt(200, "most residual evaluations per Levenberg-Marquardt solve")
    step_tol: float = _opt(0.02, "[standard deviations] the final solve also stops at a "
                           "point whose Gauss-Newton step left would move the estimate by less "
                           "than this many of its standard deviations, in any combination of "
                           "the parameters (the coarse solves: at a point whose cost could "
                           "fall by less than coarse_tol, relatively); 0: off")
    chord_steps: int = _opt(2, "at a trial point, before its Jacobian, the settling test is "
                            "made with the last Jacobian (the residuals alone are evaluated); "
                            "when the step left is within 100 x the test's, up to this many "
                            "steps with that Jacobian are taken and tested the same way before "
                            "a new Jacobian is evaluated; 0: the test alone")
    ftol: float = _opt(1e-10, "stop when the cost changes by less than this, relatively")
    xtol: float = _opt(1e-10, "stop when x changes by less than this, relatively")
    gtol: float = _opt(1e-10, "stop when the scaled gradient is below this")
    max_param_std_mm: float = _opt(1.0, "identifiability [mm]: a length direction the data would "
                                   "estimate with a larger predicted std is named as seen too "
                                   "weakly (estimated within its tolerance; held at its start "
                                   "with --no-tolerance-prior)")
    max_param_std_mrad: float = _opt(1.0, "identifiability [mrad]: the same for angles")
    identify_noise_px: float = _opt(0.1, "identifiability [px]: the corner noise assumed when "
                                    "predicting those stds (poses and points: their stated "
                                    "noise)")
    still_joint: float = _opt(2e-3, "[rad or m] a chain joint whose readings span less than "
                              "this barely moves in the data (a turntable held still): its "
                              "placement stays nominal, the next joint's carries the "
                              "difference")
    rank_tol: float = _opt(1e-9, "identifiability: singular value of the unit-column Jacobian "
                           "below rank_tol x the largest counts as an unseen direction")
    fix_thresholds: tuple = _opt((0.3, 0.1, 1e-2, 1e-3, 1e-5), "identifiability: smallest "
                                 "singular value a fixed set's null-space rows must keep, tried "
                                 "in turn until every unseen direction is fixed", flag=None,
                                 why_no_flag="how the fixed set is chosen, not what is "
                                 "identifiable (rank_tol decides that)")
    covariance_rcond: float = _opt(1e-12, "relative cut-off of the pseudo-inverse of the "
                                   "scaled normal matrix in the covariance", flag=None,
                                   why_no_flag="a numerical guard: the identifiable set is "
                                   "already well conditioned")


@dataclass(frozen=True)
class PlanOptions:
    """Settings of ``plan``."""

    n: int = _opt(20, "poses to plan", flag="-n")
    candidates: int = _opt(2000, "visible candidate poses to choose from")
    seed: int = _opt(0, "seed of the candidates")
    strategy: str = _opt("auto", "auto: task with --task, else d-optimal; d-optimal: greedy "
                         "det of the information matrix of the identifiable parameters; "
                         "workspace: greedy on the mean predicted tool position error over the "
                         "captured range; task: greedy on the predicted error at the task "
                         "poses (I-optimal), as many poses as --target-mm needs (-n the most); "
                         "random: a baseline",
                         choices=("auto", "d-optimal", "workspace", "task", "random"))
    target_mm: float = _opt(0.0, "[mm] plan --task: the task's predicted RMS tool_mm to reach "
                            "(the strategy task stops there; 0: plan -n poses)")
    max_tilt_deg: float = _opt(50.0, "[deg] board normal to line of sight, at most",
                               flag="--max-tilt")
    margin_px: float = _opt(40.0, "[px] the whole board this far inside the image",
                            flag="--margin")
    region: str = _opt("captured", "where the workspace criterion counts the tool error: "
                       "captured (the joint range of the captured poses) or candidates",
                       choices=("captured", "candidates"))
    min_square_px: float = _opt(18.0, "[px] the board's smallest square in the image, at "
                                "least (the detector finds 9x6 boards down to 13-16 px a "
                                "square, tests/test_plan_safety.py)")
    clearance: float | None = _opt(None, "[m] kept between the robot (and the board) and the "
                                   "work cell (default: capture.yaml's clearance, else 0.02)",
                                   kind=float)


def flag_of(f) -> str | None:
    """The command-line flag of an options field (None: no flag)."""
    flag = f.metadata.get("flag", "")
    if flag is None:
        return None
    return flag or "--" + f.name.replace("_", "-")


def documented_fields(cls) -> list:
    """(name, default, flag, help, why no flag) of every field of an options dataclass."""
    return [(f.name, f.default, flag_of(f), f.metadata["help"], f.metadata["why_no_flag"])
            for f in fields(cls)]
