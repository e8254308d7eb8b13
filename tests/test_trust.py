"""A fit never hands a wrong model to a robot without saying so: quality gates (exit 3,
suspect.urdf), nothing lost (a full OUT/ refused, --overwrite replaces only pincal's files,
no half-written file), validation on other poses."""

import json

from pincal.cli import main
from pincal.inputs.robots import robot

URDF = robot("offset7").urdf


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def test_a_failed_gate_writes_suspect_urdf_and_exits_3(fit_offset7, tmp_path, capsys):
    _, rep, out = fit_offset7
    assert rep["verdict"] == {"ok": True, "reasons": []} and rep["model_file"] == "calibrated.urdf"
    code, printed, err = run(capsys, "fit", URDF, "--observations", out / "observations.json",
                             "-o", tmp_path / "o", "--max-rms-px", "0.002")
    assert code == 3, err
    rms = rep["residuals_px"]["rms_after"]
    assert "suspect.urdf" in err and f"{rms:.3f} px" in err and "0.002" in err
    assert (tmp_path / "o" / "suspect.urdf").is_file()
    assert not (tmp_path / "o" / "calibrated.urdf").exists()
    bad = json.loads((tmp_path / "o" / "report.json").read_text())
    assert bad["verdict"]["ok"] is False and bad["model_file"] == "suspect.urdf"
    # nothing a driver or a planner would read beside a suspect model
    assert bad["exports"] == []
    for name in ("camera_info.yaml", "joint_origins.yaml", "ur_kinematics.yaml"):
        assert not (tmp_path / "o" / name).exists()
    assert "SUSPECT" in printed
    # the predicted-std gate names its numbers too
    code, _, err = run(capsys, "fit", URDF, "--observations", out / "observations.json", "-o",
                       tmp_path / "o2", "--max-std-mm", "0.001")
    std = rep["accuracy"]["predicted_tool_std_mm"]["max"]
    assert code == 3 and f"{std:.3g} mm" in err and "--max-std-mm 0.001" in err


def test_rejected_rows_gate(fit_offset7, tmp_path, capsys):
    """More than --max-rejected of the rows rejected: exit 3 (here 3 rows made bad, gate 1%)."""
    _, _, out = fit_offset7
    obs = json.loads((out / "observations.json").read_text())
    for row in obs["rows"][5:8]:
        row["joints"][1] += 0.05  # a wrong joint reading moves every corner of the image
    (tmp_path / "bad.json").write_text(json.dumps(obs))
    code, _, err = run(capsys, "fit", URDF, "--observations", tmp_path / "bad.json", "-o",
                       tmp_path / "o", "--max-rejected", "0.01")
    assert code == 3, err
    assert "3 of" in err and "rows rejected" in err
    code, _, err = run(capsys, "fit", URDF, "--observations", tmp_path / "bad.json", "-o",
                       tmp_path / "o2")
    assert code == 0, err  # 3 of 69 is within the default 20%


def test_full_out_folder_is_refused_and_overwrite_keeps_other_files(fit_offset7, tmp_path,
                                                                     capsys):
    _, _, out = fit_offset7
    dest = tmp_path / "o"
    dest.mkdir()
    (dest / "report.html").write_text("my own notes")
    (dest / "notes.txt").write_text("keep me")
    argv = ("fit", URDF, "--observations", out / "observations.json", "-o", dest)
    code, _, err = run(capsys, *argv)
    assert code == 2 and "already holds files" in err and "--overwrite" in err
    assert (dest / "report.html").read_text() == "my own notes"
    assert sorted(p.name for p in dest.iterdir()) == ["notes.txt", "report.html"]
    code, _, err = run(capsys, *argv, "--overwrite")
    assert code == 0, err
    assert (dest / "notes.txt").read_text() == "keep me"  # not pincal's: untouched
    assert (dest / "calibrated.urdf").read_bytes() == (out / "calibrated.urdf").read_bytes()
    assert not [p for p in dest.iterdir() if p.name.startswith(".pincal-")]  # no staging left


def test_validate_puts_the_heldout_result_in_the_report(fit_offset7, sim_offset7, tmp_path,
                                                        capsys):
    _, _, out = fit_offset7
    code, printed, err = run(capsys, "fit", URDF, "--observations", out / "observations.json",
                             "-o", tmp_path / "o", "--validate", sim_offset7 / "heldout")
    assert code == 0, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    val = rep["accuracy"]["validation"]
    # the same figures as evaluate of the written report on that folder
    code, _, err = run(capsys, "evaluate", URDF, sim_offset7 / "heldout", "--calibration",
                       tmp_path / "o" / "report.json", "-o", tmp_path / "ev.json")
    ev = json.loads((tmp_path / "ev.json").read_text())
    assert val["images"] == ev["n_found"] == 6
    assert abs(val["mean_px"] - ev["mean_px_after"]) < 1e-12
    assert abs(val["classic_mean_px"] - ev["mean_px_before"]) < 1e-12
    assert printed.splitlines()[0].startswith("validation on 6 other images")
    assert val["mean_px"] < 0.1


def test_evaluate_recognises_the_calibrated_urdf(fit_offset7, sim_offset7, tmp_path, capsys):
    """evaluate of calibrated.urdf gives the figures of the nominal URDF with the report (the
    corrections are not applied twice); another URDF is refused, naming its joints."""
    _, _, out = fit_offset7
    figures = {}
    for name, urdf in (("nominal", URDF), ("calibrated", out / "calibrated.urdf")):
        code, printed, err = run(capsys, "evaluate", urdf, sim_offset7 / "heldout",
                                 "--calibration", out / "report.json", "-o", tmp_path / "e.json")
        assert code == 0, err
        ev = json.loads((tmp_path / "e.json").read_text())
        assert ev["urdf"] == name and f"the URDF given is the {name} one" in printed
        figures[name] = (ev["mean_px_after"], ev["mean_px_before"])
    for a, b in zip(figures["nominal"], figures["calibrated"], strict=True):
        assert abs(a - b) < 1e-6, figures
    assert figures["nominal"][0] < 0.1
    other = tmp_path / "other.urdf"
    head, tail = URDF.read_text().split('<joint name="joint3"', 1)
    origin = tail.split('xyz="', 1)[1].split('"', 1)[0]
    moved = " ".join(repr(float(v) + 0.002) for v in origin.split())
    other.write_text(head + '<joint name="joint3"'
                     + tail.replace(f'xyz="{origin}"', f'xyz="{moved}"', 1))
    code, _, err = run(capsys, "evaluate", other, sim_offset7 / "heldout", "--calibration",
                       out / "report.json")
    assert code == 2 and "neither the nominal nor the calibrated" in err and "joint3" in err


def _turntable_held_still(still_joint=0, seed=4):
    """Poses of offset7 whose joint `still_joint` was held still (readings jitter by 0.1 mrad),
    from a perturbed truth: (kinematics, observations record, corrections of the truth)."""
    import numpy as np

    from benchmarking import synthetic_rig
    from pincal.inputs.measurements import PoseTable
    from pincal.model.chain import KinematicModel, exp6
    from pincal.model.measured import PoseModel
    from pincal.model.parameters import ParameterMap
    from pincal.observe.record import Observations

    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    rng = np.random.default_rng(seed)
    C, B, _, _ = synthetic_rig(kin, distance=2.0)
    pm = ParameterMap(kin.joint_names)
    corr = np.column_stack([rng.normal(0, 2e-3, (kin.n, 3)),
                            rng.normal(0, np.radians(0.3), (kin.n, 3))])
    corr[0] = 0.0
    Q = kin.random_joint_values(rng, 120, span=1.2)
    Q[:, still_joint] = rng.normal(0, 1e-4, len(Q))
    T = PoseModel(kin, pm, C, B).sensor_T_target(pm.with_joint_corrections(pm.zeros(), corr), Q)
    meas = np.array([t @ exp6(np.r_[rng.normal(0, 1e-4, 3), rng.normal(0, 5e-4, 3)])
                     for t in T])
    names = tuple(f"r{i:03d}" for i in range(len(Q)))
    guess = {"camera_T_base": C @ exp6(rng.normal(0, 2e-3, 6)),
             "tool_T_board": B @ exp6(rng.normal(0, 2e-3, 6))}
    rec = Observations("poses", "synthetic", spec.tool_frame, "eye-to-hand", kin.joint_names,
                       names, Q, initial_guess=guess,
                       table=PoseTable(names, meas, kin.joint_names, Q), position_std=1e-4,
                       orientation_std=5e-4)
    return kin, rec, corr


def test_what_the_data_cannot_see_stays_nominal():
    """A turntable held still (the first joint jitters by 0.1 mrad): by rank alone the fit moves
    joint placements by centimetres with a predicted tool std of decimetres; with the still
    joint fixed and the directions whose predicted std exceeds 1 mm / 1 mrad kept at their
    start, no correction moves more than the data justify, and report.json says why. By rank
    alone with the tolerance prior (the default) what the data cannot see is bounded by it."""
    import numpy as np

    from pincal.options import FitOptions
    from pincal.outputs.report.build import build_report
    from pincal.pipeline import run_fit

    kin, rec, corr = _turntable_held_still()
    rank_only = FitOptions(still_joint=0.0, max_param_std_mm=1e9, max_param_std_mrad=1e9,
                           tolerance_prior=False)
    # by rank alone but with the tolerance prior: what the data cannot see is bounded by it
    bounded = FitOptions(still_joint=0.0, max_param_std_mm=1e9, max_param_std_mrad=1e9)
    fo = run_fit(kin, rec, bounded)
    c = fo.model.full_parameters.joint_corrections(fo.fine.x)
    truth_mm = np.abs(corr[:, :3]).max() * 1e3
    assert np.abs(c[:, :3]).max() * 1e3 < 2 * truth_mm + 2
    for opts in (rank_only, FitOptions()):
        fo = run_fit(kin, rec, opts)
        c = fo.model.full_parameters.joint_corrections(fo.fine.x)
        rep = build_report(fo, opts, robot("offset7").urdf)
        std_mm = rep["accuracy"]["predicted_tool_std_mm"]["max"]
        moved_mm, turned_mrad = np.abs(c[:, :3]).max() * 1e3, np.abs(c[:, 3:]).max() * 1e3
        if opts is rank_only:  # the failure this guards against, and the gate that catches it
            assert moved_mm > 30 and std_mm > 10, (moved_mm, std_mm)
            assert rep["verdict"]["ok"] is False
            continue
        truth_mm, truth_mrad = np.abs(corr[:, :3]).max() * 1e3, np.abs(corr[:, 3:]).max() * 1e3
        assert moved_mm < 2 * truth_mm + 2 and turned_mrad < 2 * truth_mrad + 2, (
            moved_mm, turned_mrad, truth_mm, truth_mrad)
        assert std_mm < 0.5 and rep["verdict"]["ok"], std_mm
        why = rep["identifiability"]["fixed"]
        assert "barely moves" in why["joint1.rz"] and "rad of travel" in why["joint1.rz"]
        weak = [w for w in why.values() if "seen too weakly" in w]
        assert weak and all("predicted std would be" in w and "worth estimating" in w
                            for w in weak)
        assert rep["identifiability"]["condition_number"] < 1e3
