"""Both notebooks run top to bottom (nbclient), show figures, and compute what they claim: the
identifiable count of the theory, a fine fit at the truth, the paper's protocol beating the
paper's own cut."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from pincal.inputs.robots import robot
from pincal.model.chain import KinematicModel

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
PAPER_CUT = 100 * (1 - 0.99 / 7.9)  # the paper's held-out 7.9 -> 0.99 px (its section 5)


def _run(name, work: Path, monkeypatch):
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs, "notebooks are committed with their outputs stripped"
    monkeypatch.setenv("PINCAL_WORK", str(work))  # the kernel inherits it: files go to tmp
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs
                 if "image/png" in o.get("data", {}))
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs)
    return images, text


@pytest.mark.slow
def test_identifiability_notebook(tmp_path, monkeypatch):
    images, text = _run("identifiability", tmp_path, monkeypatch)
    assert images >= 3, images
    # Everett and Hollerbach's count for a pose-measuring rig: 4 per revolute joint, 2 per
    # prismatic one, 6 for the camera placement
    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    expected = sum(4 if c.kind != "prismatic" else 2 for c in kin.chain) + 6
    rank, total = map(int, re.search(r"paper protocol: rank (\d+) of (\d+)", text).groups())
    assert (rank, total) == (expected, 12 * 1 + 6 * kin.n), text
    # the fine fit on that set lands on the truth (0.05 px noise from 2 m: well under 0.05 mm)
    err_mm = float(re.search(r"board corners ([\d.]+) mm from the truth", text).group(1))
    assert err_mm < 0.05, text


@pytest.mark.slow
def test_paper_replication_notebook(tmp_path, monkeypatch):
    images, text = _run("paper_replication", tmp_path, monkeypatch)
    assert images >= 3, images
    cut = float(re.search(r"cut ([\d.]+)%;", text).group(1))
    assert cut > PAPER_CUT, text
    assert (tmp_path / "fit" / "report.json").is_file()  # it worked where it was told to
