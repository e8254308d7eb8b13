"""pincal watch (commands/watch.py): a simulated capture driven into a folder image by image,
the live page read in headless Chromium while it runs, Ctrl-C, a task reached, the image
timeout, and the bad inputs."""

import json
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import run_cli
from pincal.inputs.robots import robot
from pincal.simulate.rig import SimulationOptions, simulate

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """offset7, 18 random poses (no sweeps) and 6 held out, rendered once; the held-out
    configurations as a task."""
    root = tmp_path_factory.mktemp("watch")
    spec = robot("offset7")
    simulate(spec.urdf, root / "sim", SimulationOptions(seed=2, tool_frame=spec.tool_frame,
                                                        sweep_count=0, n_random=18,
                                                        n_heldout=6))
    lines = (root / "sim" / "heldout" / "joints.csv").read_text().splitlines()
    (root / "task.csv").write_text("\n".join(["id" + lines[0][len("image"):], *lines[1:]])
                                   + "\n")
    return root


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _feeder(src, dst, every: float, extra_rows=()):
    """Copies capture.yaml and intrinsics/ now, then each image (written whole, then renamed)
    and its joints.csv row one at a time, as a capture program would."""
    (dst / "images").mkdir(parents=True)
    shutil.copy(src / "capture.yaml", dst / "capture.yaml")
    shutil.copytree(src / "intrinsics", dst / "intrinsics")
    lines = (src / "joints.csv").read_text().splitlines()
    (dst / "joints.csv").write_text(lines[0] + "\n")

    def run():
        for row in lines[1:]:
            name = row.split(",")[0]
            shutil.copy(src / "images" / name, dst / "images" / (name + ".part"))
            (dst / "images" / (name + ".part")).rename(dst / "images" / name)
            with open(dst / "joints.csv", "a") as fh:
                fh.write(row + "\n")
            time.sleep(every)
        with open(dst / "joints.csv", "a") as fh:
            for row in extra_rows:
                fh.write(row + "\n")

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _watch(*args):
    return subprocess.Popen([sys.executable, "-m", "pincal", "watch", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path, test, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            w = json.loads(path.read_text())
            if test(w):
                return w
        except (OSError, ValueError):
            pass
        time.sleep(0.2)
    raise AssertionError(f"{path} never met the condition")


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here (.ci/run installs it)")
def test_the_live_page_follows_a_capture_and_ctrl_c_writes_out(rig, tmp_path):
    """Images arrive one by one; the page (served on 127.0.0.1, read by Chromium while the
    capture runs) shows the images so far and their residuals without a reload; a row whose
    image never comes is named after the timeout; Ctrl-C writes OUT as fit does and exits 130."""
    live, out, port = tmp_path / "live", tmp_path / "out", _free_port()
    missing = "never.png," + ",".join(["0.1"] * 7)
    feeder = _feeder(rig / "sim" / "captures", live, 0.25, extra_rows=[missing])
    proc = _watch("offset7", live, "-o", out, "--port", port, "--image-timeout", "1.5")
    try:
        w = _wait_for(out / "watch.json", lambda w: w["used"] >= 8)
        dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
                              "--virtual-time-budget=4000", "--dump-dom",
                              f"http://127.0.0.1:{port}/watch.html"],
                             capture_output=True, text=True, timeout=120).stdout
        assert 'data-images="' in dom, dom[-2000:]
        shown = int(dom.split('data-images="')[1].split('"')[0])
        assert shown >= w["images"] >= 8  # the page drew watch.json by itself
        assert "r000.png" in dom and "used" in dom and "px" in dom
        # nothing outside OUT is served
        from urllib.error import HTTPError
        from urllib.request import urlopen

        for bad in ("../", "%2e%2e/joints.csv", "../live/joints.csv", ""):
            with pytest.raises(HTTPError):
                urlopen(f"http://127.0.0.1:{port}/{bad}", timeout=5)
        feeder.join()
        w = _wait_for(out / "watch.json",
                      lambda w: any(r["image"] == "never.png" for r in w["rejected"]))
        assert "has not arrived" in next(r["reason"] for r in w["rejected"]
                                         if r["image"] == "never.png")
        assert w["used"] == 18 and w["rms_px"] < 0.05 and w["next_poses"]
    finally:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert (out / "report.json").is_file() and (out / "watch.json").is_file()
    rep = json.loads((out / "report.json").read_text())
    assert sum(i["used"] for i in rep["images"]) == 18


def test_watch_stops_when_the_task_is_reached(rig, tmp_path):
    live, out = tmp_path / "live", tmp_path / "out"
    feeder = _feeder(rig / "sim" / "captures", live, 0.2)
    proc = _watch("offset7", live, "-o", out, "--no-page", "--task", rig / "task.csv",
                  "--target-mm", "0.05", "--point", "target")
    stdout, stderr = proc.communicate(timeout=120)
    feeder.join()
    assert proc.returncode == 0, stderr
    w = json.loads((out / "watch.json").read_text())
    assert w["enough"] and w["predicted"]["task_rms_mm"] <= 0.05 == w["predicted"]["goal_mm"]
    assert w["used"] < 18 and "enough" in stdout  # it stopped before the capture's end
    assert (out / "calibrated.urdf").is_file()
    rep = json.loads((out / "report.json").read_text())
    assert rep["accuracy"]["task"]["tool_rms_mm"] <= 0.05


def test_watch_bad_input(rig, tmp_path, capsys):
    code, _, err = run_cli(capsys, "watch", "offset7", str(tmp_path / "none"), "-o",
                           str(tmp_path / "out"), "--no-page")
    assert code == 2 and "no such capture folder" in err
    live = tmp_path / "live"
    live.mkdir()
    shutil.copy(rig / "sim" / "captures" / "capture.yaml", live / "capture.yaml")
    code, _, err = run_cli(capsys, "watch", "offset7", str(live), "-o", str(tmp_path / "o2"),
                           "--task", str(rig / "task.csv"), "--target-mm", "0", "--no-page")
    assert code == 2 and "--target-mm" in err
    with socket.socket() as s:  # a port in use
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code, _, err = run_cli(capsys, "watch", "offset7", str(live), "-o",
                               str(tmp_path / "o3"), "--port", str(port))
    assert code == 2 and "--port" in err
