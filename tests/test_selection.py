"""What a fit may move (identify/selection.py): --params offsets recovers joint zero offsets on
a robot whose only error is there and writes joint_offsets.yaml; --params placements holds the
URDF's kinematics; --fix and --free by report.json's names, a wrong name naming the nearest."""

import json

import numpy as np
import pytest
import yaml

from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.outputs.urdf import write_corrected_urdf
from pincal.simulate.rig import SimulationOptions, simulate

OFFSETS_DEG = (0.4, -0.3, 0.25, -0.5, 0.35, -0.2, 0.45)


@pytest.fixture(scope="module")
def offsets_rig(tmp_path_factory):
    """offset7 whose only error is in the joints' zero offsets (the truth URDF: the nominal one
    with each joint's origin turned about its axis), 30 random poses, 10 held out."""
    root = tmp_path_factory.mktemp("offsets")
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    truth = {c.name: np.r_[0, 0, 0, 0, 0, np.radians(d)]
             for c, d in zip(kin.chain, OFFSETS_DEG, strict=True)}
    urdf = write_corrected_urdf(spec.urdf, root / "offsets_truth.urdf", truth)
    simulate(urdf, root / "sim", SimulationOptions(
        seed=6, tool_frame=spec.tool_frame, sweep_count=0, n_random=30, n_heldout=10,
        joint_error_m=0.0, joint_error_rad=0.0))
    return root, {n: float(t[5]) for n, t in truth.items()}


def _fit(capsys, root, name, *extra):
    out = root / name
    code = main(["fit", "offset7", str(root / "sim" / "captures"), "-o", str(out), "--validate",
                 str(root / "sim" / "heldout"), "--overwrite", *extra])
    capsys.readouterr()
    return code, json.loads((out / "report.json").read_text()), out


def test_offsets_are_recovered_within_two_std_and_written(offsets_rig, capsys):
    root, truth = offsets_rig
    code, rep, out = _fit(capsys, root, "offsets", "--params", "offsets")
    assert code == 0
    std = {p["joint"]: p["std"] for p in rep["parameters"]
           if p["kind"] == "joint" and p["component"] == "rz"}
    # the first joint's offset is a turn of the camera about the base, the last one's a turn
    # of the board on the flange: held, and said so; every other one within 2 std
    fixed = rep["identifiability"]["fixed"]
    assert "merges into camera_T_base" in fixed["joint1.rz"]
    assert "merges into tool_T_board" in fixed["joint7.rz"]
    for name, value in truth.items():
        if name in ("joint1", "joint7"):
            continue
        assert abs(rep["joint_offsets"][name] - value) < 2 * std[name], (
            name, rep["joint_offsets"][name], value, std[name])
    written = yaml.safe_load((out / "joint_offsets.yaml").read_text())["joints"]
    assert written == rep["joint_offsets"] and "joint_offsets.yaml" in rep["exports"]
    moved = [p for p in rep["parameters"] if p["kind"] == "joint" and p["component"] != "rz"]
    assert all(p["estimate"] == 0.0 for p in moved)  # nothing else of the chain moves
    # held out, no worse than the full set on such a rig
    _, full, _ = _fit(capsys, root, "full")
    assert (rep["accuracy"]["validation"]["mean_px"]
            <= 1.05 * full["accuracy"]["validation"]["mean_px"])


def test_placements_only_hold_the_urdf_and_name_wrong_flags(offsets_rig, capsys, tmp_path):
    root, _ = offsets_rig
    code, rep, out = _fit(capsys, root, "placements", "--params", "placements")
    assert all(p["estimate"] == 0.0 for p in rep["parameters"] if p["kind"] == "joint")
    nominal = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    fitted = KinematicModel.from_urdf(out / rep["model_file"], "flange")
    q = nominal.random_joint_values(np.random.default_rng(0), 5)
    assert np.abs(fitted.forward(q) - nominal.forward(q)).max() < 1e-9
    for argv, text in ((["--fix", "joint3.tzz"], "nearest: joint3.tz"),
                       (["--free", "camera_T_bse"], "nearest: camera_T_base"),
                       (["--params", "placements", "--free", "joint2.rz"], "holds the URDF")):
        code = main(["fit", "offset7", str(root / "sim" / "captures"), "-o",
                     str(tmp_path / "x"), *argv])
        err = capsys.readouterr().err
        assert code == 2 and text in err and "Traceback" not in err, err


def test_fix_and_free_move_the_named_parameters_only(offsets_rig, capsys):
    root, _ = offsets_rig
    _, rep, _ = _fit(capsys, root, "fixed", "--fix", "joint3", "tool_T_board.tz",
                     "intrinsics")
    p = {q["name"]: q for q in rep["parameters"]}
    assert all(p[f"joint3.{c}"]["estimate"] == 0.0 for c in ("tx", "ty", "tz", "rx", "ry", "rz"))
    assert p["tool_T_board.tz"]["estimate"] == 0.0 and p["tool_T_board.tx"]["estimate"] != 0.0
    assert "(refined in the fit)" not in rep["intrinsics"]["source"]
    _, rep, _ = _fit(capsys, root, "freed", "--params", "offsets", "--free", "joint2.tx")
    p = {q["name"]: q for q in rep["parameters"]}
    assert p["joint2.tx"]["estimate"] != 0.0 and p["joint3.tx"]["estimate"] == 0.0
