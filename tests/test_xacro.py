"""A .xacro robot description, expanded in-process (no ROS): robots/offset7.urdf.xacro
(properties, an argument and two macros) calibrates to the same kinematics as the URDF."""

from pathlib import Path

import numpy as np

from conftest import run_cli
from pincal.inputs.description import robot_description
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel

XACRO = Path(__file__).resolve().parent.parent / "robots" / "offset7.urdf.xacro"


run = run_cli


def test_the_xacro_expands_to_the_urdfs_kinematics():
    xacro = KinematicModel.from_urdf(robot_description(XACRO), "flange")
    urdf = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    Q = urdf.random_joint_values(np.random.default_rng(0), 20)
    assert np.abs(xacro.forward(Q) - urdf.forward(Q)).max() < 1e-12
    longer = KinematicModel.from_urdf(robot_description(XACRO, ["flange_length:=0.05"]), "flange")
    T, T0 = longer.forward(np.zeros((1, 7)))[0], urdf.forward(np.zeros((1, 7)))[0]
    assert abs(np.linalg.norm(T[:3, 3] - T0[:3, 3]) - 0.008) < 1e-12


def test_a_xacro_fit_is_the_urdf_fit(fit_offset7, tmp_path, capsys):
    _, rep, out = fit_offset7
    code, _, err = run(capsys, "fit", XACRO, "--observations", out / "observations.json",
                       "-o", tmp_path / "x")
    assert code == 0, err
    a = KinematicModel.from_urdf(tmp_path / "x" / "calibrated.urdf", "flange")
    b = KinematicModel.from_urdf(out / "calibrated.urdf", "flange")
    Q = a.random_joint_values(np.random.default_rng(1), 20)
    assert np.abs(a.forward(Q) - b.forward(Q)).max() < 1e-9


def test_xacro_errors_are_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.urdf.xacro"
    bad.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
                   '  <link name="base"/>\n  <link name="${nope}"/>\n</robot>\n')
    code, _, err = run(capsys, "info", bad)
    assert code == 2 and str(bad) in err and "line 3" in err and "nope" in err
    broken = tmp_path / "broken.urdf.xacro"
    broken.write_text("<robot>\n  <link name='a'>\n</robot>\n")
    code, _, err = run(capsys, "info", broken)
    assert code == 2 and str(broken) in err and "line 3" in err
    code, _, err = run(capsys, "info", XACRO, "--xacro-arg", "flange_length")
    assert code == 2 and "name:=value" in err
    code, _, err = run(capsys, "info", robot("offset7").urdf, "--xacro-arg", "a:=1")
    assert code == 2 and "--xacro-arg" in err
