import os

# BLAS on one thread in every process of the run (the two workers, their rendering pools, the
# commands they start), before numpy loads: the fit holds it so itself (pincal.pipeline), and
# elsewhere two workers each spinning a thread pool on small matrices oversubscribe two cores
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from pincal.inputs.robots import robot  # noqa: E402
from pincal.model.chain import KinematicModel  # noqa: E402

ARMS = ("offset7", "panda", "ur5", "scara4", "gantry4")

def pytest_configure(config):
    """One render cache for the run (pincal.simulate.cache), shared by pytest-xdist's workers,
    which inherit the controller's environment: a capture two tests render alike is made once.
    A folder named in PINCAL_RENDER_CACHE beforehand is used as it is (and kept). With two
    workers or more, pincal's own pools are held to one process (PINCAL_PROCESSES, unless set
    beforehand)."""
    from pincal.simulate.cache import ENV

    if hasattr(config, "workerinput"):
        return
    if (getattr(config.option, "numprocesses", None) or 0) > 1:
        # the run's own workers fill the cores: pincal's pools (image search, rendering, the
        # folds of --model auto) would only compete with them, for 1.6x the CPU time
        from pincal.cores import ENV as PROCESSES

        os.environ.setdefault(PROCESSES, "1")
    if os.environ.get(ENV):
        return
    import tempfile

    config._pincal_render_cache = tempfile.mkdtemp(prefix="pincal-render-cache-")
    os.environ[ENV] = config._pincal_render_cache


LONGEST_FIRST = ("test_tree", "test_family", "test_terms", "test_watch", "test_recovery",
                 "test_recording", "test_sessions", "test_browser", "test_notebooks")
"""The files whose tests take longest (15-160 s a file on 2 cores), handed to the workers
first: the run then ends on short tests, not on one worker finishing a long one while the
other waits."""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """pytest-xdist's workers (``--dist loadgroup``): the tests of a file that share a
    module-scoped fixture (a rig rendered and fitted once for the file) run on one worker, as
    one group; every other test goes to whichever worker is free, so that a file of long
    independent tests (the trees') is not one worker's alone. The files of
    :data:`LONGEST_FIRST` go first, in that order; the others keep theirs."""
    for item in items:
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {}) or {}
        if any(d.scope in ("module", "package", "class") for ds in defs.values() for d in ds):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items[:] = sorted(items, key=lambda it: rank.get(it.module.__name__.rsplit(".", 1)[-1],
                                                     len(rank)))


def pytest_unconfigure(config):
    import shutil

    where = getattr(config, "_pincal_render_cache", None)
    if where:
        shutil.rmtree(where, ignore_errors=True)


# calibrated.urdf names the date of its fit: one fixed date for the whole session, so that a
# rerun compared byte for byte cannot straddle midnight (tests/test_exports.py checks the date)
os.environ.setdefault("SOURCE_DATE_EPOCH", "1796256000")


@pytest.fixture(params=ARMS)
def arm(request):
    spec = robot(request.param)
    return spec, KinematicModel.from_urdf(spec.urdf, spec.tool_frame)


def assert_close(actual, expected, atol, rtol=0.0, what=""):
    """Like np.testing.assert_allclose, but also fails on NaN anywhere in actual."""
    actual = np.asarray(actual, float)
    assert np.all(np.isfinite(actual)), f"{what}: non-finite values"
    np.testing.assert_allclose(actual, expected, atol=atol, rtol=rtol, err_msg=what)


@pytest.fixture(scope="session")
def sim_offset7(tmp_path_factory):
    """The paper's protocol on offset7 (10 angles per joint, 12 intrinsics images) plus 5 random
    poses and 6 held-out ones, rendered once for the whole session."""
    from pincal.simulate.rig import SimulationOptions, simulate

    out = tmp_path_factory.mktemp("sim_offset7")
    spec = robot("offset7")
    simulate(spec.urdf, out, SimulationOptions(seed=5, tool_frame=spec.tool_frame, n_random=5,
                                                n_heldout=6))
    return out


@pytest.fixture(scope="session")
def detections_offset7(sim_offset7):
    """The observations record of the session's offset7 captures (corners, intrinsics, poses)."""
    from pincal.inputs.captures import read_capture
    from pincal.observe.record import observe

    return observe(read_capture(sim_offset7 / "captures"))


def load_truth(sim_dir):
    import json

    from pincal.model.camera import Intrinsics

    t = json.loads((sim_dir / "truth" / "truth.json").read_text())
    kin = KinematicModel.from_urdf(sim_dir / "truth" / "truth.urdf", t["tool_frame"])
    intr = Intrinsics(np.array(t["K"]), np.array(t["dist"]), tuple(t["image_size"]))
    return t, kin, np.array(t["camera_T_base"]), np.array(t["tool_T_board"]), intr


@pytest.fixture(scope="session")
def fit_offset7(sim_offset7, tmp_path_factory):
    """fit on the session's simulated offset7 captures, PNG figures too: (outcome, report,
    output folder)."""
    from pincal.options import FitOptions
    from pincal.outputs.fit_files import write_outputs
    from pincal.pipeline import fit_outcome

    spec = robot("offset7")
    fo = fit_outcome(spec.urdf, sim_offset7 / "captures", FitOptions())
    out = tmp_path_factory.mktemp("fit_offset7")
    rep = write_outputs(fo, FitOptions(), spec.urdf, out, png=True)
    return fo, rep, out


def run_cli(capsys, *argv):
    """``python -m pincal ARGV`` in-process: (exit code, stdout, stderr), never a traceback."""
    from pincal.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


@pytest.fixture(scope="session")
def board_moved_capture(tmp_path_factory):
    """offset7, 30 random poses, the board re-bolted 4 mm and 1 degree off before the 21st, as
    one capture folder: (that folder, the moved rig's own captures/ (the same poses), the
    joints.csv rows, the names of the moved images). Rendered once for the session."""
    import shutil

    from pincal.simulate.rig import SimulationOptions, simulate

    root = tmp_path_factory.mktemp("board_moved")
    spec = robot("offset7")
    kw = dict(seed=5, tool_frame=spec.tool_frame, sweep_count=0, n_random=30, n_heldout=0)
    simulate(spec.urdf, root / "a", SimulationOptions(**kw))
    simulate(spec.urdf, root / "b", SimulationOptions(
        **kw, n_intrinsics=0, board_moved=(0.004, 0, 0, 0, np.radians(1.0), 0)))
    one = shutil.copytree(root / "a" / "captures", root / "one")
    rows = (one / "joints.csv").read_text().splitlines()[1:]
    moved = [r.split(",")[0] for r in rows[20:]]
    for name in moved:  # the same poses, seen with the board moved
        (one / "images" / name).write_bytes((root / "b" / "captures" / "images" / name)
                                            .read_bytes())
    return one, root / "b" / "captures", rows, moved
