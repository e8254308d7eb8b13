"""fit's figures and HTML page, evaluate on a held-out folder, and the demo end to end."""

import json

import cv2
import matplotlib.image as mpimg
import numpy as np
import pytest

from pincal.cli import main
from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel

FIGURES = ("pixel_error", "board_positions", "convergence", "axes", "corrections")


def test_refined_intrinsics_reported_with_the_fits_std(fit_offset7):
    """K and dist calibrated from the images are refined by default: report.json's intrinsics
    are the refined values with the fit's std (calibrateCamera's kept beside them), and
    camera_info.yaml carries them."""
    import yaml

    fo, rep, out = fit_offset7
    c = rep["intrinsics"]
    assert c["source"].endswith("(refined in the fit)")
    byname = {p["name"]: p for p in rep["parameters"]}
    for k in ("fx", "fy", "cx", "cy"):
        p = byname[f"intrinsics.{k}"]
        assert p["identifiable"] and c["std"][k] == p["std"]
        assert c["std"][k] < c["calibration_std"][k]  # the chain ties the views together
    # the parameter is the offset from calibrateCamera's estimate
    fx0 = fo.observations.camera.K[0, 0]
    assert abs(c["K"][0][0] - (fx0 + byname["intrinsics.fx"]["estimate"])) < 1e-9
    info = yaml.safe_load((out / "camera_info.yaml").read_text())
    assert abs(info["camera_matrix"]["data"][0] - c["K"][0][0]) < 1e-9
    # the command's summary says so, with the std
    from pincal.outputs.report.summary import fit_summary

    line = next(x for x in fit_summary(rep, out).splitlines() if x.startswith("camera: "))
    assert "(refined in the fit)" in line and "--hold-intrinsics" in line
    assert f"fx {c['K'][0][0]:.2f} +- {c['std']['fx']:.2f}" in line


def test_figures_and_html(fit_offset7):
    _, rep, out = fit_offset7
    for name in FIGURES:
        p = out / f"{name}.png"
        assert p.stat().st_size > 5000, name
        img = mpimg.imread(p)
        assert img.shape[:2] == (500, 1000), (name, img.shape)
        assert img.std() > 0.01  # not a blank canvas
    html = (out / "report.html").read_text()
    for name in FIGURES:  # drawn in the page, the PNG linked
        assert f"<div id='chart-{name}'" in html and f"href='{name}.png'" in html
        assert f'Plotly.newPlot("chart-{name}"' in html
    assert "Identifiability" in html and "merges into" in html
    # the page's calibrated pixel error, recomputed independently: OpenCV's projectPoints of
    # the board through the written calibrated.urdf and the report's placements and intrinsics,
    # against the corners in observations.json
    obs = json.loads((out / "observations.json").read_text())
    kin = KinematicModel.from_urdf(out / "calibrated.urdf", rep["tool_frame"])
    C, B = np.array(rep["camera_T_base"]), np.array(rep["tool_T_board"])
    K, dist = np.array(rep["intrinsics"]["K"]), np.array(rep["intrinsics"]["dist"])
    cols, rows = obs["board"]["inner_corners"]
    size = obs["board"]["square_size"]
    rejected = {(c["image"], c["corner"]) for c in rep["rejected_corners"]}
    used = {i["image"] for i in rep["images"] if i["used"]}
    d = []
    for row in obs["rows"]:
        if row["name"] not in used:
            continue
        q = np.array(row["joints"])  # offset7: the columns are the chain's, in order
        T = C @ kin.forward(q[None])[0] @ B
        ids = np.array(row["ids"])
        pts = np.stack([size * (ids % cols), size * (ids // cols), np.zeros(len(ids))], 1)
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        uv = cv2.projectPoints(pts, rvec, T[:3, 3], K, dist)[0].reshape(-1, 2)
        err = np.linalg.norm(uv - np.array(row["pixels"]), axis=1)
        d += [e for k, e in zip(ids, err, strict=True) if (row["name"], int(k)) not in rejected]
    mean_after = float(np.mean(d))
    assert abs(mean_after - rep["residuals_px"]["mean_after"]) < 1e-6
    assert f"{mean_after:.3f}" in html


def test_evaluate_on_heldout(fit_offset7, sim_offset7, tmp_path, capsys):
    _, rep, out = fit_offset7
    ev_path = tmp_path / "ev.json"
    code = main(["evaluate", str(robot("offset7").urdf), str(sim_offset7 / "heldout"),
                 "--calibration", str(out / "report.json"), "-o", str(ev_path)])
    printed = capsys.readouterr().out
    assert code == 0 and "calibrated" in printed and "classic" in printed
    ev = json.loads(ev_path.read_text())
    assert ev["n_found"] == ev["n_images"] == 6
    assert ev["mean_px_after"] < 0.1
    assert ev["mean_px_after"] < 0.05 * ev["mean_px_before"]
    # each image against what the calibration predicts a new image at its pose will show
    # (predict's expected_px and expected_p95_px there), and the share within the 95% value
    from pincal.identify.accuracy import PointSpec
    from pincal.outputs.report.accuracy import accuracy_at

    fo = fit_offset7[0]
    ex, rows = ev["expected"], [i for i in ev["images"] if i["found"]]
    assert ex["rows"] == 6 and ex["unit"] == "px" and "95% value" in printed
    t = json.loads((sim_offset7 / "truth" / "truth.json").read_text())
    lines = (sim_offset7 / "heldout" / "joints.csv").read_text().splitlines()
    names = lines[0].split(",")[1:]
    Q = np.array([[float(v) for v in ln.split(",")[1:]] for ln in lines[1:]])
    Q = Q[:, fo.kin.column_indices(names, "joints.csv")]
    # each held-out image's noise as its own pixels say (detection's predicted corner std)
    from pincal.inputs.captures import read_capture
    from pincal.observe.record import observe

    held = observe(read_capture(sim_offset7 / "heldout"))
    det = held.detection_var(range(len(held.images)))
    noise = fo.fine.pose_noise
    assert np.all(det > 0) and noise.detection_var > 0
    direct = accuracy_at(fo, Q, PointSpec("target"), detection=det)
    plain = accuracy_at(fo, Q, PointSpec("target"))
    np.testing.assert_allclose(direct.expected_px ** 2 - plain.expected_px ** 2,
                               2 * (noise.detection_sigma ** 2 * det / noise.detection_var
                                    - noise.unit_sigma ** 2), rtol=1e-6, atol=1e-12)
    assert np.ptp(det / noise.detection_var) > 0.1  # the six views differ
    np.testing.assert_allclose([i["expected_px"] for i in rows], direct.expected_px, rtol=1e-3)
    np.testing.assert_allclose([i["expected_p95_px"] for i in rows], direct.expected_p95_px,
                               rtol=1e-3)
    inside = sum(i["rms_px_after"] <= i["expected_p95_px"] for i in rows)
    assert ex["within_p95"] == inside / 6
    # the placement test judges these rows against what is predicted for them (their poses,
    # their images' noise), never below the fit's in-sample residual
    v, own = ev["verdict"], rep["residuals_px"]["rms_after"]
    assert v["ok"] and v["expected_source"] == "expected here"
    assert v["limit"] == pytest.approx(
        1.5 * max(float(np.sqrt(np.mean(direct.expected_px ** 2))), own), rel=1e-6)
    # the chance of so few within where the calibration holds: Binomial(6, 0.95)'s tail
    from math import comb

    assert ex["p_value"] == pytest.approx(sum(comb(6, i) * 0.95 ** i * 0.05 ** (6 - i)
                                              for i in range(inside + 1)))
    assert ("so few in" in printed) == (ex["p_value"] < 0.01)
    assert 0.5 < ex["observed_rms"] / ex["expected_rms"] < 2.0, ex
    assert t["heldout"]


@pytest.mark.slow
def test_demo_end_to_end(tmp_path, capsys, monkeypatch):
    """The README's first command: run from any folder, it keeps ./pincal-demo/ and says so."""
    monkeypatch.chdir(tmp_path)
    code = main(["demo"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "held-out images" in printed and "error cut by" in printed
    cut = float(printed.split("error cut by ")[1].split("%")[0])
    assert cut > 90.0
    kept = tmp_path / "pincal-demo"
    assert (kept / "fit" / "calibrated.urdf").exists() and (kept / "fit" / "report.html").exists()
    assert str(kept.resolve()) in printed
    # run again: the kept folder is not overwritten without a word
    code = main(["demo"])
    err = capsys.readouterr().err
    assert code == 2 and "already holds files" in err and "--overwrite" in err


def test_charts_carry_the_reports_numbers(fit_offset7, tmp_path):
    """The page's figures (plotly, drawn by the browser) show report.json's figures: the
    per-image errors, the corrections and their sigmas, the board distances; a fit writes no
    PNG unless asked (matplotlib is not even imported)."""
    import subprocess
    import sys

    from pincal.outputs.report.charts import charts
    from pincal.outputs.report.painter import figure_jobs

    fo, rep, fit_out = fit_offset7
    c = charts(figure_jobs(fo, rep))
    assert set(c) == set(FIGURES)
    imgs = [i for i in rep["images"] if i["rms_px_before"] is not None]
    after = c["pixel_error"]["data"][1]
    assert after["x"] == [i["image"] for i in imgs]
    assert np.allclose(after["y"], [i["rms_px_after"] for i in imgs], atol=1e-5)
    assert f"{rep['residuals_px']['mean_after']:.3f} px" in after["name"]
    ps = [p for p in rep["parameters"] if p["kind"] == "joint" and p["identifiable"]]
    shown = {n: (x, e) for tr in c["corrections"]["data"]
             for n, x, e in zip(tr["y"], tr["x"], tr["error_x"]["array"], strict=True)}
    assert set(shown) == {p["name"] for p in ps}
    for p in ps:
        assert abs(shown[p["name"]][0] - p["estimate"] * 1e3) < 1e-5
        assert abs(shown[p["name"]][1] - p["std"] * 1e3) < 1e-5
    meas, _, cal = figure_jobs(fo, rep)[0][1]
    dist = c["board_positions"]["data"][4]
    assert np.allclose(dist["y"], np.linalg.norm(cal - meas, axis=1) * 1e3, atol=1e-5)
    # the command line's default: the page and view3d.html, no PNG, no matplotlib
    out = tmp_path / "again"
    obs_file = str(fit_out / "observations.json")
    script = ("import sys; from pincal.cli import main; "
              f"rc = main(['fit', 'offset7', '--observations', {obs_file!r}, "
              f"'-o', {str(out)!r}]); print('matplotlib' in sys.modules); sys.exit(rc)")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "False"
    assert not list(out.glob("*.png"))
    html = (out / "report.html").read_text()
    assert all(f"<div id='chart-{name}'" in html for name in FIGURES)
    assert "<div id='view3d'" in html and (out / "view3d.html").is_file()


def test_the_page_names_its_start_and_its_robot_as_the_summary_does(fit_offset7, tmp_path):
    """The start row reads as the command line's table does (here a sweep start, then the same
    report as if started from capture.yaml's initial_guess); the title shows the URDF's file
    name, its whole path below it."""
    from pincal.outputs.report.html import write_html
    from pincal.outputs.report.summary import fit_summary

    _, rep, out = fit_offset7
    page = (out / "report.html").read_text()
    assert rep["start"]["used"] == "sweeps" and "<td>rough (axis measurement)</td>" in page
    assert "<h1>pincal calibration of offset7.urdf</h1>" in page
    assert f"robot: {rep['robot']}<br>" in page and "<title>pincal: offset7.urdf</title>" in page
    guessed = {**rep, "start": {**rep["start"], "used": "initial_guess"}}
    page = write_html(guessed, {}, tmp_path / "report.html").read_text()
    assert "<td>start (initial_guess)</td>" in page and "rough (axis measurement)" not in page
    assert "start (initial_guess)" in fit_summary(guessed, out)


def test_a_run_of_rows_that_fits_worse_is_found_and_scattered_ones_are_not():
    from pincal.outputs.report.diagnosis import worse_run

    rng = np.random.default_rng(0)
    base = 0.01 * np.exp(rng.normal(0, 0.2, 30))
    step = base.copy()
    step[20:] *= 8  # the board moved before row 20
    assert worse_run(step)[:2] == (20, 29) and worse_run(step)[2] > 6
    knock = base.copy()
    knock[8:13] *= 5  # knocked and put back
    assert worse_run(knock)[:2] == (8, 12)
    scattered = base.copy()
    scattered[[3, 11, 19, 27]] *= 20  # wrong joint readings: the robust fit's business
    assert worse_run(scattered) is None and worse_run(base) is None


def test_the_worse_run_is_the_best_cell_of_the_whole_table_of_runs():
    """worse_run goes through the run lengths one at a time (memory N, not N x N: 12,000 rows
    would take 1 GB a table); its answer is the best (first, last) of the whole table, ties
    broken as the table read row by row, on random rows with and without a run."""
    from pincal.outputs.report.diagnosis import MIN_RUN, RATIO, worse_run

    def table(r):
        n, c = len(r), np.r_[0.0, np.cumsum(np.log(r))]
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        length = b - a + 1
        ok = (length >= MIN_RUN) & (n - length >= MIN_RUN)
        inside = c[np.minimum(b + 1, n)] - c[a]
        diff = inside / np.maximum(length, 1) - (c[-1] - inside) / np.maximum(n - length, 1)
        score = np.where(ok, diff * np.sqrt(np.clip(length * (n - length), 0, None) / n),
                         -np.inf)
        k = np.unravel_index(np.argmax(score), score.shape)
        if np.exp(diff[k]) < RATIO:
            return None
        rest = np.r_[r[:k[0]], r[k[1] + 1:]]
        if r[k[0]:k[1] + 1].min() <= np.median(rest):
            return None
        return int(k[0]), int(k[1]), float(np.exp(diff[k]))

    rng = np.random.default_rng(3)
    found = 0
    for t in range(120):
        n = int(rng.integers(6, 150))
        r = np.exp(rng.normal(0, 0.4, n))
        if t % 2:
            a = int(rng.integers(0, n - 3))
            r[a:a + int(rng.integers(3, 12))] *= rng.uniform(2, 10)
        want = table(r)
        got = worse_run(r)
        found += want is not None
        assert (got is None) == (want is None), t
        if got is not None:
            assert got[:2] == want[:2] and got[2] == pytest.approx(want[2], rel=1e-12), t
    assert found > 20


def test_repeated_poses_are_found_by_their_readings_among_thousands():
    """Pairs within REPEAT_RAD in every joint are found by a tree, in the order a scan of all
    pairs finds them: 3,000 distinct rows and three repeats whose target moved 3 mm."""
    from pincal.outputs.report.diagnosis import repeated_poses

    rng = np.random.default_rng(0)
    Q = rng.uniform(-3, 3, (3000, 6))
    poses = [np.eye(4) for _ in Q]
    for i, j in ((10, 2500), (7, 900), (40, 41)):
        Q[j] = Q[i] + 3e-5
        poses[j] = np.eye(4)
        poses[j][:3, 3] = [0.003, 0, 0]
    names = [f"r{k}" for k in range(len(Q))]
    (entry,) = repeated_poses(names, Q, poses)
    assert [p[:2] for p in entry["pairs"]] == [["r7", "r900"], ["r10", "r2500"], ["r40", "r41"]]
    assert entry["first"] == "r41"
    assert entry["pairs"][0][2] == pytest.approx(3.0)


def test_a_board_moved_mid_capture_is_diagnosed_by_name(board_moved_capture, tmp_path, capsys):
    """30 random poses, the board re-bolted 4 mm and 1 degree off before the 21st: the summary
    and the page name the run and say what to do."""
    from pincal.cli import main

    cap, _, rows, moved = board_moved_capture
    code = main(["fit", "offset7", str(cap), "-o", str(tmp_path / "fit")])
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "fit" / "report.json").read_text())
    (d,) = rep["diagnosis"]
    assert d["rows"] == moved and d["ratio"] > 3, d
    assert f"may have moved after {rows[19].split(',')[0]}" in d["message"]
    assert "DIAGNOSIS:" in out and code in (0, 3)
    assert "Diagnosis" in (tmp_path / "fit" / "report.html").read_text()


def test_what_the_data_cannot_tell_is_grouped_in_the_summary(fit_offset7, tmp_path):
    """A long list of what the data cannot tell (a two-arm tree's hundred weak parameters)
    reads at a glance in the summary: grouped by kind and joint with counts, the weakest
    groups first; report.json keeps every name."""
    import copy
    from types import SimpleNamespace

    from pincal.outputs.report.summary import fit_summary
    from pincal.outputs.report.unseen import cannot_tell, grouped

    joints = [f"left_j{k}" for k in range(1, 8)] + [f"right_j{k}" for k in range(1, 8)]
    weak = ([f"{j}.{c}" for j in joints for c in ("tx", "ty", "rz")]
            + ["tool_T_board.tx", "tool_T_board.ty", "intrinsics.k3"]
            + ["compliance.left_j2", "compliance.right_j2"])
    assert len(weak) == 47
    ident = SimpleNamespace(merges={}, explanations={}, weak=tuple(weak), noise=0.01)
    kin = KinematicModel.from_urdf(robot("offset7").urdf, "flange")
    told = cannot_tell(kin, ident, "camera_T_base", "tool_T_board", np.zeros(kin.n))
    entry = next(e for e in told if e["kind"] == "weak")
    assert entry["parameters"] == weak and all(n in entry["text"] for n in weak)
    short = entry["summary"]
    assert short.startswith("47 parameters are seen too weakly")
    assert "joint origins: 42 over 14 joints (left_j1 3, left_j2 3, left_j3 3, left_j4 3, " \
           "10 more joints)" in short
    assert "tool_T_board 2 (tx, ty)" in short and "intrinsics 1 (k3)" in short
    assert "compliance terms: 2 over 2 joints" in short
    assert len(short) < len(entry["text"]) / 2 and "right_j7" not in short
    # a short list is spelled out as it is
    assert grouped(["j2.tx", "j2.ty"]) == "joint origins: 2 over 1 joint (j2 2)"
    few = cannot_tell(kin, SimpleNamespace(merges={}, explanations={}, weak=("j2.tx",),
                                           noise=None), "camera_T_base", "tool_T_board",
                      np.zeros(kin.n))
    assert "summary" not in few[0]
    # the summary prints the grouped line, report.json keeps the list
    _, rep, out = fit_offset7
    rep = copy.deepcopy(rep)
    rep["identifiability"]["cannot_tell"] = told
    text = fit_summary(rep, out)
    line = next(ln for ln in text.splitlines() if "seen too weakly" in ln)
    assert line == f"  cannot tell: {short}"


def test_the_chance_of_so_few_rows_within_holds_for_thousands_of_rows():
    """evaluate's p_value (few_within): Binomial(n, 0.95)'s tail, as scipy gives it, for a few
    rows and for a tracker's thousands (whose terms overflow a float)."""
    from scipy.stats import binom

    from pincal.commands.evaluate import few_within

    for k, n in ((15, 20), (20, 20), (0, 5), (1400, 1495), (1430, 1495), (2600, 2773)):
        assert few_within(k, n) == pytest.approx(binom.cdf(k, n, 0.95), rel=1e-9, abs=1e-300)
