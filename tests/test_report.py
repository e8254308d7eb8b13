"""fit's figures and HTML page, evaluate on a held-out folder, and the demo end to end."""

import json

import cv2
import matplotlib.image as mpimg
import numpy as np
import pytest

from pincal.cli import main
from pincal.model import KinematicModel
from pincal.robots import robot

FIGURES = ("pixel_error", "board_positions", "convergence", "axes", "corrections")


def test_figures_and_html(fit_offset7):
    _, rep, out = fit_offset7
    for name in FIGURES:
        p = out / f"{name}.png"
        assert p.stat().st_size > 5000, name
        img = mpimg.imread(p)
        assert img.shape[:2] == (500, 1000), (name, img.shape)
        assert img.std() > 0.01  # not a blank canvas
    html = (out / "report.html").read_text()
    for name in FIGURES:
        assert f"src='{name}.png'" in html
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
