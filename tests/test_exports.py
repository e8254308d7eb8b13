"""The files beside calibrated.urdf that a robot stack reads (camera_info.yaml,
joint_origins.yaml, ur_kinematics.yaml), reloaded; and calibrated.urdf as a minimal edit of the
input, with its provenance comment."""

import datetime
import re

import numpy as np
import pytest
import yaml
from lxml import etree

from pincal.commands.fit import fit
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel
from pincal.outputs.exports import UR_JOINTS, ur_prefix
from pincal.outputs.fit_files import provenance
from pincal.outputs.urdf import write_corrected_urdf
from pincal.simulate.rig import SimulationOptions, simulate


def _with_origins(urdf, origins: dict, path):
    """The URDF with the given joint origins {joint: (xyz, rpy)} set (the way a xacro or a
    vendor file would take them)."""
    tree = etree.parse(str(urdf))
    for j in tree.getroot().findall("joint"):
        if j.get("name") in origins:
            xyz, rpy = origins[j.get("name")]
            o = j.find("origin")
            if o is None:
                o = etree.SubElement(j, "origin")
            o.set("xyz", " ".join(repr(float(v)) for v in xyz))
            o.set("rpy", " ".join(repr(float(v)) for v in rpy))
    tree.write(str(path))
    return path


def _fk_gap(a: KinematicModel, b: KinematicModel, seed=0) -> float:
    Q = a.random_joint_values(np.random.default_rng(seed), 25)
    return float(np.abs(a.forward(Q) - b.forward(Q)).max())


@pytest.fixture(scope="module", params=["ur5", "panda"])
def fitted(request, tmp_path_factory):
    """A fit of the UR5 on rendered images (the paper's protocol: each joint alone) and of the
    Panda on simulated pose observations (no rendering)."""
    spec = robot(request.param)
    sim = tmp_path_factory.mktemp(f"sim_{request.param}")
    kind = {"observations": "images", "n_heldout": 0} if request.param == "ur5" else \
        {"observations": "poses", "n_random": 25}
    simulate(spec.urdf, sim, SimulationOptions(seed=5, tool_frame=spec.tool_frame, **kind))
    out = tmp_path_factory.mktemp(f"fit_{request.param}")
    rep = fit(spec.urdf, sim / "captures", out)
    return request.param, spec, rep, out


def test_exports_reproduce_the_calibrated_kinematics(fitted, tmp_path):
    name, spec, rep, out = fitted
    assert rep["verdict"]["ok"]
    cal = KinematicModel.from_urdf(out / "calibrated.urdf", spec.tool_frame)
    nominal = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    assert _fk_gap(cal, nominal) > 1e-4  # the calibration changed something
    origins = yaml.safe_load((out / "joint_origins.yaml").read_text())["joints"]
    assert set(origins) == set(cal.joint_names)
    back = _with_origins(spec.urdf, {k: (v["xyz"], v["rpy"]) for k, v in origins.items()},
                         tmp_path / "from_joint_origins.urdf")
    assert _fk_gap(KinematicModel.from_urdf(back, spec.tool_frame), cal) < 1e-9
    assert "joint_origins.yaml" in rep["exports"]
    ur = out / "ur_kinematics.yaml"
    assert ur.exists() == (name == "ur5")
    # images: the camera too (the Panda's poses have no camera model)
    assert (out / "camera_info.yaml").exists() == (name == "ur5")
    assert sorted(rep["exports"]) == sorted(p.name for p in out.glob("*.yaml"))
    if name == "ur5":
        kin = yaml.safe_load(ur.read_text())["kinematics"]
        assert re.fullmatch(r"calib_\d+", kin["hash"])
        six = {joint: ([kin[e]["x"], kin[e]["y"], kin[e]["z"]],
                       [kin[e]["roll"], kin[e]["pitch"], kin[e]["yaw"]]) for e, joint in UR_JOINTS}
        back = _with_origins(spec.urdf, six, tmp_path / "from_ur_kinematics.urdf")
        assert _fk_gap(KinematicModel.from_urdf(back, spec.tool_frame), cal) < 1e-9


def test_camera_info_is_the_fits_camera(fit_offset7):
    _, rep, out = fit_offset7
    ci = yaml.safe_load((out / "camera_info.yaml").read_text())
    K = np.array(rep["intrinsics"]["K"])
    assert (ci["image_width"], ci["image_height"]) == tuple(rep["intrinsics"]["image_size"])
    assert ci["distortion_model"] == "plumb_bob"
    np.testing.assert_array_equal(np.reshape(ci["camera_matrix"]["data"], (3, 3)), K)
    np.testing.assert_array_equal(ci["distortion_coefficients"]["data"],
                                  rep["intrinsics"]["dist"][:5])
    np.testing.assert_array_equal(np.reshape(ci["rectification_matrix"]["data"], (3, 3)),
                                  np.eye(3))
    P = np.reshape(ci["projection_matrix"]["data"], (3, 4))
    np.testing.assert_array_equal(P[:, :3], K)
    assert not P[:, 3].any()
    assert not (out / "ur_kinematics.yaml").exists()


def test_ur_prefix():
    six = [j for _, j in UR_JOINTS]
    assert ur_prefix(six) == ""
    assert ur_prefix(["left_" + j for j in six]) == "left_"
    assert ur_prefix(six[:5]) is None
    assert ur_prefix(["panda_joint1", "panda_joint2"]) is None


URDF = """<?xml version='1.0'?>
<!-- a hand-written arm -->
<robot name='two'>
  <link name='base'></link>
  <link name="l1"/>  <link name="l2" />
  <joint type='revolute' name='j1'>
    <parent link='base'/>
    <child link='l1'/>
    <origin rpy='0 0 0'   xyz='0 0 0.1'/>
    <axis xyz='0 0 1'/><limit lower='-3' upper='3' effort='1' velocity='1'/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.2 0 0"/></joint>
  <link name="tool"/>
</robot>
"""


def test_calibrated_urdf_is_a_minimal_edit(tmp_path):
    src = tmp_path / "two.urdf"
    src.write_text(URDF)
    corrections = {"j1": np.r_[1e-3, 0, 0, 0, 2e-3, 0], "j2": np.r_[0, 0, 1e-3, 0, 0, 0]}
    out = write_corrected_urdf(src, tmp_path / "out.urdf", corrections,
                               note="calibrated by test")
    a, b = URDF.splitlines(), out.read_text().splitlines()
    assert b[0] == a[0] and b[1] == "<!-- calibrated by test -->"
    b = b[:1] + b[2:]
    changed = [k for k, (x, y) in enumerate(zip(a, b, strict=False)) if x != y]
    # j1's origin line (its values only, quotes and order kept) and j2's new origin line
    assert changed and a[changed[0]].strip().startswith("<origin rpy='")
    assert b[changed[0]].strip().startswith("<origin rpy='") and "xyz='" in b[changed[0]]
    assert len(b) == len(a) + 1
    new = [line for line in b if line not in a]
    assert len(new) == 2 and new[1].strip().startswith('<origin xyz="0 0 0.001"')
    # everything else byte for byte, as the input had it
    rest = [line for line in b if line not in new]
    assert rest == [line for line in a if line != a[changed[0]]]
    kin = KinematicModel.from_urdf(out, "tool")
    assert kin.joint_names == ("j1", "j2")


def test_provenance_names_pincal_the_capture_and_the_date(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1796256000")
    day = datetime.datetime.fromtimestamp(1796256000, datetime.timezone.utc).strftime("%Y-%m-%d")
    note = provenance("captures/run1")
    assert note.startswith("calibrated by pincal ") and "captures/run1" in note and day in note
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    today = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    assert today in provenance("x")


def test_fit_writes_the_comment_and_its_exports(fit_offset7):
    _, rep, out = fit_offset7
    text = (out / "calibrated.urdf").read_text()
    assert "<!-- calibrated by pincal" in text and rep["verdict"]["ok"]
    assert sorted(rep["exports"]) == ["camera_info.yaml", "joint_origins.yaml"]
