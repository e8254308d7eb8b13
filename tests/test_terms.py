"""Non-geometric terms (--model, model/terms.py): recovered from simulated tracker points and
images with known compliance and harmonics, chosen by cross-validation, handed to the robot
(compensation.yaml, pincal correct, pincal.compensate), and the refusals."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import pincal
from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel, log6
from pincal.model.geometry import invert
from pincal.model.terms import TermSet, term_set
from pincal.simulate.rig import SimulationOptions, simulate

COMPLIANCE = 4e-4
"""[rad/(N m)] the truth's compliance: 1-4 mrad of deflection on offset7's shoulder."""


def _sim(out: Path, name="offset7", **kw) -> Path:
    spec = robot(name)
    base = dict(seed=3, tool_frame=spec.tool_frame, sweep_count=0, n_random=60, n_heldout=20,
                observations="points")
    simulate(spec.urdf, out, SimulationOptions(**{**base, **kw}))
    return out


def _fit(sim: Path, out: Path, model: str, name="offset7", *extra) -> dict:
    code = main(["fit", name, str(sim / "captures"), "--validate", str(sim / "heldout"),
                 "--model", model, "-o", str(out), *extra])
    assert code == 0
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def compliant(tmp_path_factory):
    """offset7 with the truth's compliance on its first three joints, 60 tracked poses (0.1 mm
    noise), fitted geometric and with --model compliance."""
    root = tmp_path_factory.mktemp("terms")
    sim = _sim(root / "sim", compliance=COMPLIANCE)
    return root, sim, _fit(sim, root / "geo", "geometric"), _fit(sim, root / "c", "compliance")


def test_compliance_is_recovered_within_its_std(compliant):
    root, sim, geo, comp = compliant
    truth = {t["name"]: t["value"] for t in json.loads(
        (sim / "truth" / "truth.json").read_text())["model"]["terms"]}
    terms = comp["model"]["terms"]
    assert {t["name"] for t in terms} == set(truth) and len(terms) >= 2
    for t in terms:
        assert t["identifiable"] and abs(t["value"] - truth[t["name"]]) < 3 * t["std"], t
        assert t["unit"] == "rad/(N m)"
    assert min(t["std"] for t in terms) < 0.2 * COMPLIANCE  # the shoulder's, well seen
    # model.joint_effects: what the terms change of each joint over the fit's rows: one term
    # a joint here, the truth's deflection at the same readings (the captures' rows, none
    # rejected) scaled by the estimate over the truth
    truth_model = json.loads((sim / "truth" / "truth.json").read_text())["model"]
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    with (sim / "captures" / "points.csv").open() as fh:
        by_id = {r["id"]: [float(r[j]) for j in kin.joint_names] for r in csv.DictReader(fh)}
    Q = np.array(list(by_id.values()))
    d = TermSet.from_dict(truth_model, kin).deltas(kin, Q, [t["value"] for t in
                                                             truth_model["terms"]])
    eff = {e["joint"]: e for e in comp["model"]["joint_effects"]}
    assert set(eff) == {t["joint"] for t in terms}
    est = {t["joint"]: t["value"] / truth[t["name"]] for t in terms}
    for name, e in eff.items():
        v = d[:, kin.joint_names.index(name)] * est[name]
        assert e["unit"] == "rad" and e["peak_to_peak"] == pytest.approx(np.ptp(v), rel=1e-9)
        assert e["mean"] == pytest.approx(v.mean(), rel=1e-9)
        assert e["std"] == pytest.approx(v.std(), rel=1e-9)
    # held out: the compliance model at the noise (0.1 mm per coordinate: 0.17 mm in 3-D),
    # the geometric one not
    v_geo, v = geo["accuracy"]["validation"], comp["accuracy"]["validation"]
    assert v["rms_mm"] < 0.2 < 1.5 * v["rms_mm"] < v_geo["rms_mm"], (v, v_geo)
    # calibrated.urdf is the geometric fit of the same rows (what a planner without the terms
    # is best served by), the full model's geometric part is not
    assert comp["model"]["geometric"]["residuals"]["position_mm"]["rms"] == pytest.approx(
        geo["errors"]["after"]["position_mm"]["rms"], rel=1e-6)
    assert v["geometric_rms_mm"] == pytest.approx(v_geo["rms_mm"], rel=1e-6)


def test_compensation_yaml_and_the_commands_reach_the_targets(compliant, tmp_path, capsys):
    root, sim, _, comp = compliant
    c = yaml.safe_load((root / "c" / "compensation.yaml").read_text())
    assert c["model"] == "compliance" and "q_actual = q_command" in c["formula"]
    assert [t["value"] for t in c["terms"]] == [t["value"] for t in comp["model"]["terms"]]
    spec = robot("offset7")
    nominal = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(4)
    Q = nominal.random_joint_values(rng, 5, span=0.6)
    for urdf in (spec.urdf, root / "c" / "calibrated.urdf"):
        cmd, residual = pincal.compensate(root / "c" / "report.json", Q, urdf=urdf)
        assert residual < 1e-9 and cmd.shape == Q.shape
        # through the full model, independently: nominal + the fit's corrections, the joints
        # at the command plus the terms
        corr = np.zeros((nominal.n, 6))
        for p in comp["parameters"]:
            if p["kind"] == "joint":
                corr[nominal.joint_names.index(p["joint"]),
                     ["tx", "ty", "tz", "rx", "ry", "rz"].index(p["component"])] = p["estimate"]
        full = nominal.with_corrections(corr)
        terms = TermSet.from_dict(comp["model"], nominal)
        theta = np.array([t["value"] for t in comp["model"]["terms"]])
        reached = full.forward(cmd + terms.deltas(nominal, cmd, theta))
        wanted = KinematicModel.from_urdf(urdf, spec.tool_frame).forward(Q)
        for a, b in zip(reached, wanted, strict=True):
            assert np.linalg.norm(log6(invert(a) @ b)) < 1e-9
    # the command line: the same commands, other columns kept
    targets = tmp_path / "targets.csv"
    with targets.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", *nominal.joint_names])
        for k, q in enumerate(Q):
            w.writerow([f"t{k}", *map(repr, q.tolist())])
    code = main(["correct", "offset7", str(targets), "--calibration",
                 str(root / "c" / "report.json"), "-o", str(tmp_path / "cmd.csv")])
    text = capsys.readouterr().out
    assert code == 0 and "offset7.urdf puts it to" in text
    rows = list(csv.reader((tmp_path / "cmd.csv").open()))
    assert rows[0][0] == "id" and rows[1][0] == "t0"
    cmd, _ = pincal.compensate(root / "c" / "report.json", Q)
    np.testing.assert_allclose(np.array([[float(v) for v in r[1:]] for r in rows[1:]]), cmd,
                               atol=1e-15)


def test_harmonics_and_auto(tmp_path):
    """Harmonics (0.5 mrad) and compliance in the truth: --model full reaches the noise held
    out; auto, by 5-fold cross-validation on the fit's rows, picks a model with terms on it and
    the geometric one on a rig without them."""
    sim = _sim(tmp_path / "sim", compliance=COMPLIANCE, harmonic=5e-4)
    geo, full = (_fit(sim, tmp_path / m, m) for m in ("geometric", "full"))
    v, v_geo = full["accuracy"]["validation"], geo["accuracy"]["validation"]
    assert v["rms_mm"] < 0.2 < 1.5 * v["rms_mm"] < v_geo["rms_mm"], (v, v_geo)
    kinds = {t["kind"] for t in full["model"]["terms"] if t["identifiable"]}
    assert {"compliance", "sin1", "sin2", "cos2"} <= kinds
    auto = _fit(sim, tmp_path / "auto", "auto")
    a = auto["model"]["auto"]
    assert auto["model"]["kind"] in ("harmonic", "full") and a["folds"] == 5
    assert a["region_folds"] >= 4 and set(a["candidates"]) >= {"lateral", "compliance"}
    # the regions judged for the models the rule compared there: the geometric one and the
    # chosen; every model without them lost the random rows to the model kept at its turn
    assert "region_rms" in a["candidates"]["geometric"]
    assert "region_rms" in a["candidates"][auto["model"]["kind"]]
    from pincal.identify.auto import _wins_random

    judged = [m for m, c in a["candidates"].items() if "region_rms" in c]
    assert all(any(not _wins_random(c, a["candidates"][kept], kept) for kept in judged
                   if kept in c["z"])
               for c in a["candidates"].values() if "region_rms" not in c)
    assert a["candidates"]["geometric"]["rms"] > 1.3 * a["candidates"][auto["model"]["kind"]][
        "rms"]
    # each comparison the rule made, in report.json and in the summary's words: the chosen
    # model is the last one taken; lateral, 2.6% ahead of compliance on the random rows at 0.9
    # standard errors of them, is refused by the rows' test
    from pincal.outputs.report.summary import model_lines

    steps = a["steps"]
    assert [st["candidate"] for st in steps] == list(a["candidates"])[1:]
    assert [st["candidate"] for st in steps if st["taken"]][-1] == a["chosen"]
    lat = next(st for st in steps if st["candidate"] == "lateral")
    assert (lat["kept"], lat["taken"]) == ("compliance", False) and 0 < lat["z"] < 2
    assert "standard errors of the rows, more than 2 needed" in lat["failed"]
    text = "\n".join(model_lines(auto))
    assert "compliance over geometric: +" in text and "lateral not over compliance" in text
    # a model whose own fit fails a gate is not taken: with --max-std-mm just below the
    # chosen one's expected error, the next models the rule keeps are fitted in turn, and
    # model.auto names each refused and why. Here every model's expected error is above the
    # limit (the geometric one's most): none passes, and the first choice stands (exit 3)
    chosen = auto["model"]["kind"]
    limit = 0.999 * auto["accuracy"]["captured"]["expected_rms_mm"]
    code = main(["fit", "offset7", str(sim / "captures"), "--model", "auto", "-o",
                 str(tmp_path / "gated"), "--max-std-mm", f"{limit:.6g}"])
    gated = json.loads((tmp_path / "gated" / "report.json").read_text())
    failed = gated["model"]["auto"]["failed_gates"]
    assert list(failed)[0] == chosen and "--max-std-mm" in failed[chosen][0], failed
    # (each model the rule could keep is tried: those judged on the regions; one that lost
    # the random rows to the model kept at its turn, as lateral to compliance here, is not)
    assert set(failed) == set(judged) and code == 3 and "failed_gates" not in a
    assert gated["model"]["kind"] == gated["model"]["auto"]["chosen"] == chosen
    said = "\n".join(model_lines(gated))
    assert f"the gates refused {', '.join(failed)} (--max-std-mm)" in said
    assert f"none passed, the first choice {chosen} stands" in said
    plain = _sim(tmp_path / "plain")
    assert _fit(plain, tmp_path / "plain_auto", "auto")["model"]["kind"] == "geometric"


def test_a_harmonic_is_held_beyond_the_range_the_captures_covered():
    """A fit's harmonic is judged over its rows' range of the joint: phi at a reading beyond
    it is phi at the nearer end (inside, the plain sin and cos); the range goes to report.json
    and back (to_dict / from_dict); a simulated truth's harmonic is unbounded."""
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(1)
    Q = kin.random_joint_values(rng, 40, span=0.8)
    ts = term_set(kin, Q, "harmonic")
    k = next(i for i, t in enumerate(ts.terms) if t.kind == "sin1")
    j = ts.terms[k].joint
    lo, hi = ts.terms[k].range
    assert (lo, hi) == (Q[:, j].min(), Q[:, j].max())
    probe = np.repeat(Q[:1], 3, axis=0)
    probe[:, j] = [hi + 1.0, lo - 2.0, 0.5 * (lo + hi)]
    phi = ts.basis(kin, probe)[:, k]
    np.testing.assert_allclose(phi, np.sin([hi, lo, 0.5 * (lo + hi)]), atol=1e-15)
    back = TermSet.from_dict(ts.to_dict(), kin)
    assert back.terms == ts.terms
    free = term_set(kin, Q, "harmonic", bounded=False)
    assert free.terms[k].range is None
    assert free.basis(kin, probe)[0, k] == pytest.approx(np.sin(hi + 1.0))


def test_a_terms_tolerance_is_taken_by_its_name(tmp_path):
    """capture.yaml tolerances.parameters may name a non-geometric term (its unit the term's
    own): the fit with terms takes it as that term's prior (the geometric fit it runs first,
    which has no such parameter, does not refuse it); a name that is no parameter of either is
    still refused."""
    sim = _sim(tmp_path / "sim", n_random=20, n_heldout=2)
    yaml_path = sim / "captures" / "capture.yaml"
    yaml_path.write_text(yaml_path.read_text() + "tolerances:\n  parameters:\n"
                         "    harmonic.joint2.sin1: 0.0005\n")
    rep = _fit(sim, tmp_path / "h", "harmonic")
    prior = {p["name"]: p.get("prior_std") for p in rep["parameters"]}
    assert prior["harmonic.joint2.sin1"] == pytest.approx(5e-4)
    assert prior["harmonic.joint2.cos1"] == pytest.approx(1e-2, rel=0.01)  # 10 mrad / max phi
    yaml_path.write_text(yaml_path.read_text().replace("harmonic.joint2.sin1",
                                                       "harmonic.joint2.sin3"))
    code = main(["fit", "offset7", str(sim / "captures"), "--model", "harmonic", "-o",
                 str(tmp_path / "bad")])
    assert code == 2


def test_auto_folds_in_processes_give_the_numbers_of_one(tmp_path, monkeypatch):
    """--model auto's folds forked one per core score exactly as in one process."""
    from pincal.identify import auto

    sim = _sim(tmp_path / "sim", n_random=24, n_heldout=2)
    monkeypatch.setattr(auto, "_cores", lambda: 2)  # whatever the run's PINCAL_PROCESSES
    forked = _fit(sim, tmp_path / "forked", "auto")["model"]["auto"]
    monkeypatch.setattr(auto, "_cores", lambda: 1)
    alone = _fit(sim, tmp_path / "alone", "auto")["model"]["auto"]
    assert forked == alone and forked["region_folds"] >= 4


def test_region_folds_hold_out_each_end_of_each_moving_joint():
    from pincal.identify.auto import REGION_SHARE, region_folds

    rng = np.random.default_rng(0)
    Q = np.c_[rng.uniform(-1, 1, 200), np.full(200, 0.3), rng.uniform(0, 2, 200)]
    folds = region_folds(Q, 10)
    assert len(folds) == 4  # two moving joints, each end
    for (train, test), (j, side) in zip(folds, [(0, 1), (0, -1), (2, 1), (2, -1)], strict=True):
        assert len(test) == pytest.approx(REGION_SHARE * 200, abs=2)
        assert np.intersect1d(train, test).size == 0 and len(train) + len(test) == 200
        if side > 0:  # the top quarter of the joint's readings, then the bottom one
            assert Q[test, j].min() > Q[train, j].max()
        else:
            assert Q[test, j].max() < Q[train, j].min()


def test_images_see_the_deflection_too(tmp_path):
    """The Panda (inertias in its URDF) with compliance, 40 rendered images, eye-to-hand: the
    image fit recovers the compliance, and predicts held-out images better than geometry."""
    sim = _sim(tmp_path / "sim", "panda", observations="images", n_random=40, n_heldout=10,
               compliance=2e-4)
    truth = {t["name"]: t["value"] for t in json.loads(
        (sim / "truth" / "truth.json").read_text())["model"]["terms"]}
    geo = _fit(sim, tmp_path / "geo", "geometric", "panda")
    comp = _fit(sim, tmp_path / "c", "compliance", "panda")
    for t in comp["model"]["terms"]:
        if t["identifiable"]:
            assert abs(t["value"] - truth[t["name"]]) < 3 * t["std"], t
    assert sum(t["identifiable"] for t in comp["model"]["terms"]) >= 2
    assert (comp["accuracy"]["validation"]["rms_px"]
            < 0.7 * geo["accuracy"]["validation"]["rms_px"])


def test_term_choice_and_refusals(tmp_path, capsys):
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(0)
    Q = kin.random_joint_values(rng, 30, span=0.8)
    ts = term_set(kin, Q, "full")
    assert {t.joint_name for t in ts.terms} == {"joint1", "joint2", "joint3"}
    assert [t.block for t in ts.terms] == sorted(t.block for t in ts.terms)  # compliance first
    # the first joint is vertical: its gravity torque does not vary, it takes no compliance
    assert "compliance.joint1" not in {t.name for t in ts.terms}
    Q[:, 0] = 0.3  # a joint that does not move takes no terms by default
    assert "joint1" not in {t.joint_name for t in term_set(kin, Q, "harmonic").terms}
    # a payload at the tool frame adds its torque to the inertias'
    plain, loaded = (term_set(kin, Q, "compliance", payload=m) for m in (0.0, 2.0))
    unit = kin.weight_torques(Q, [kin.tool_frame], (0.0, 0.0, -1.0))[:, :, 0]
    np.testing.assert_allclose(loaded.basis(kin, Q) - plain.basis(kin, Q),
                               2.0 * 9.81 * unit[:, plain.joints], atol=1e-9)
    assert TermSet.from_dict(loaded.to_dict(), kin).payload == 2.0
    weights = term_set(kin, Q, "compliance", weights=("joint4", "flange"))
    assert {t.weight for t in weights.terms} == {"joint4", "flange"}
    sim = _sim(tmp_path / "sim", n_random=20, n_heldout=2)
    for extra, words in ((["--model", "full", "--model-joints", "elbow"], "'elbow'"),
                         (["--model", "compliance", "--weights", "wrist"], "--weights wrist"),
                         (["--model", "full", "--params", "placements"], "--params placements")):
        code = main(["fit", "offset7", str(sim / "captures"), "-o", str(tmp_path / "x"),
                     *extra])
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, err


def test_no_default_compliance_where_gravity_turns_nothing():
    """A humanoid's torso and arm (TALOS: a vertical torso_1_joint first): by default its
    compliance goes to the joints gravity turns, the vertical one named as left out (report.json
    model.near_zero_torque) with its torque (zero to rounding); its lateral bend and harmonics
    stay; `--model-joints` naming it keeps the old rule (a torque that does not vary drops)."""
    from pincal.inputs.robots import example_robot_data_dir

    urdf = example_robot_data_dir() / "talos_data" / "robots" / "talos_reduced.urdf"
    kin = KinematicModel.from_urdf(urdf, "gripper_left_base_link")
    Q = kin.random_joint_values(np.random.default_rng(0), 40)
    ts = term_set(kin, Q, "full")
    comp = [t.joint_name for t in ts.terms if t.kind == "compliance"]
    assert comp == ["torso_2_joint", "arm_left_1_joint"], comp
    assert [j for j, _ in ts.near_zero] == ["torso_1_joint"]
    assert abs(ts.near_zero[0][1]) < 1e-9
    assert "harmonic.torso_1_joint.sin1" in {t.name for t in ts.terms}
    lat = term_set(kin, Q, "lateral")
    assert {"torso_1_joint.lat1", "torso_1_joint.lat2"} <= {t.label for t in lat.terms}
    named = term_set(kin, Q, "compliance", joints=[0, 1])
    assert [t.joint_name for t in named.terms] == ["torso_2_joint"] and not named.near_zero
