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

import numpy as np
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


def _feeder(src, dst, out, extra_rows=(), timeout=60.0, batch=1):
    """Copies capture.yaml and intrinsics/ now, then each image (written whole, then renamed)
    and its joints.csv row, ``batch`` at a time, as a capture program would: the next ones once
    OUT/watch.json counts the rows before them (watch has read them), so that watch sees the
    images arrive as they are written, whatever the machine's load; it stops feeding when the
    watch process (put in the holder it returns beside the thread) has ended."""
    (dst / "images").mkdir(parents=True)
    shutil.copy(src / "capture.yaml", dst / "capture.yaml")
    shutil.copytree(src / "intrinsics", dst / "intrinsics")
    lines = (src / "joints.csv").read_text().splitlines()
    (dst / "joints.csv").write_text(lines[0] + "\n")
    holder = {"proc": None}

    def read(k):
        t0 = time.time()
        while time.time() - t0 < timeout:
            p = holder["proc"]
            if p is not None and p.poll() is not None:
                return False
            try:
                if json.loads((out / "watch.json").read_text())["images"] >= k:
                    return True
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        raise AssertionError(f"watch did not read row {k} within {timeout} s")

    def run():
        for k, row in enumerate(lines[1:], start=1):
            name = row.split(",")[0]
            shutil.copy(src / "images" / name, dst / "images" / (name + ".part"))
            (dst / "images" / (name + ".part")).rename(dst / "images" / name)
            with open(dst / "joints.csv", "a") as fh:
                fh.write(row + "\n")
            if (k % batch == 0 or k == len(lines) - 1) and not read(k):
                return
        with open(dst / "joints.csv", "a") as fh:
            for row in extra_rows:
                fh.write(row + "\n")

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, holder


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
def test_the_live_page_follows_a_capture_and_sigterm_writes_out(rig, tmp_path):
    """Images arrive one by one; the page (served on 127.0.0.1 at / and /watch.html, read by
    Chromium while the capture runs) draws without a reload the predicted task error against
    the images, one point per fit, with the target's line; the latest image with its 54
    corners and their residuals; what is seen weakly as bars; the next poses in 3-D. A row
    whose image never comes is named after the timeout; SIGTERM (what a launcher sends) writes
    OUT as fit does and exits 143."""
    from urllib.error import HTTPError
    from urllib.request import urlopen

    import matplotlib.image as mpimg

    live, out, port = tmp_path / "live", tmp_path / "out", _free_port()
    missing = "never.png," + ",".join(["0.1"] * 7)
    # a target no capture reaches: watch runs until it is told to stop
    feeder, holder = _feeder(rig / "sim" / "captures", live, out, extra_rows=[missing])
    proc = holder["proc"] = _watch("offset7", live, "-o", out, "--port", port,
                                   "--image-timeout", "1.5", "--task", rig / "task.csv",
                                   "--target-mm", "0.001", "--point", "target")
    try:
        w = _wait_for(out / "watch.json", lambda w: w["used"] >= 8)
        root = urlopen(f"http://127.0.0.1:{port}/", timeout=5).read().decode()
        assert "pincal watch" in root and "watch.json" in root  # / is the page
        dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
                              "--virtual-time-budget=4000", "--dump-dom",
                              f"http://127.0.0.1:{port}/"],
                             capture_output=True, text=True, timeout=120).stdout
        assert 'data-images="' in dom, dom[-2000:]

        def shown(key):
            return int(dom.split(f'data-{key}="')[1].split('"')[0])

        assert shown("images") >= w["images"] >= 8  # the page drew watch.json by itself
        assert shown("fits") >= 2 and dom.count('class="fit"') == shown("fits")
        assert 'class="target"' in dom and "target 0.001 mm" in dom
        assert shown("corners") == 54 and dom.count('class="residual"') == 54
        assert "times their length" in dom and 'src="latest.jpg?v=' in dom
        assert "r000.png" in dom and "used" in dom and "px" in dom
        # nothing outside OUT is served
        for bad in ("../", "%2e%2e/joints.csv", "../live/joints.csv", "images/"):
            with pytest.raises(HTTPError):
                urlopen(f"http://127.0.0.1:{port}/{bad}", timeout=5)
        feeder.join()
        w = _wait_for(out / "watch.json",
                      lambda w: any(r["image"] == "never.png" for r in w["rejected"])
                      and w["next_view"])
        assert "has not arrived" in next(r["reason"] for r in w["rejected"]
                                         if r["image"] == "never.png")
        assert w["used"] == 18 and w["rms_px"] < 0.05 and w["next_poses"]
        assert [h["images"] for h in w["history"]] == sorted(h["images"] for h in w["history"])
        assert w["history"][-1]["mm"] == w["predicted"]["task_rms_mm"]
        view = (out / w["next_view"].split("?")[0]).read_text()
        assert "next pose" in view and "calibrated chain" in view
        shot = tmp_path / "shot.png"  # one browser start: the page and its screenshot
        dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
                              "--window-size=1200,1400", "--virtual-time-budget=4000",
                              f"--screenshot={shot}", "--dump-dom", f"http://127.0.0.1:{port}/"],
                             capture_output=True, text=True, timeout=120).stdout
        assert shown("next") == len(w["next_poses"]) and 'href="next3d.html' in dom
        assert shown("sketch") == 1 + len(w["next_poses"])  # and the captured pose nearest
        assert dom.count('class="chain"') == 2 * shown("sketch")  # front and top
        assert shown("weak") == len(w["weak_bars"]) == dom.count('class="weak"')
        img = mpimg.imread(shot)[..., :3]
        assert img.shape[0] >= 1000 and img.std() > 0.05  # not a blank page

        def has(rgb):  # pixels of one of the page's drawing colours
            return int(np.sum(np.all(np.abs(img - np.array(rgb) / 255.0) < 0.06, axis=2)))

        assert has((21, 101, 192)) > 50  # the chart's line and points
        assert has((229, 57, 53)) > 20  # the residuals on the latest image
        assert has((46, 125, 50)) > 20  # the target's line, the next pose
    finally:
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    assert (out / "report.json").is_file() and (out / "watch.json").is_file()
    rep = json.loads((out / "report.json").read_text())
    assert sum(i["used"] for i in rep["images"]) == 18
    assert json.loads((out / "watch.json").read_text())["state"] == "stopped"


@pytest.mark.parametrize("sig, code, times", [("SIGINT", 130, 1), ("SIGHUP", 129, 1),
                                              ("SIGTERM", 143, 2)])
def test_a_signal_ends_watch_as_ctrl_c_does(rig, tmp_path, sig, code, times):
    """Ctrl-C and SIGHUP (a closed terminal) end watch with 128 + the signal's number, the
    last state written, no traceback; a second SIGTERM while watch stops (a launcher and its
    wrapper both sending it) changes nothing."""
    live, out = tmp_path / "live", tmp_path / "out"
    live.mkdir()
    shutil.copy(rig / "sim" / "captures" / "capture.yaml", live / "capture.yaml")
    proc = _watch("offset7", live, "-o", out, "--no-page")
    _wait_for(out / "watch.json", lambda w: w["state"] == "waiting for images")
    for _ in range(times):
        proc.send_signal(getattr(signal, sig))
        time.sleep(0.02)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr and "internal error" not in stderr
    assert json.loads((out / "watch.json").read_text())["state"] == "stopped"


def test_watch_stops_when_the_task_is_reached(rig, tmp_path):
    live, out = tmp_path / "live", tmp_path / "out"
    feeder, holder = _feeder(rig / "sim" / "captures", live, out)
    proc = holder["proc"] = _watch("offset7", live, "-o", out, "--no-page", "--task",
                                   rig / "task.csv", "--target-mm", "0.05", "--point", "target")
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


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here (.ci/run installs it)")
def test_the_live_page_draws_weak_parameters_and_the_next_pose(tmp_path):
    """The page drawn from a watch.json of known content: a bar for each weakly seen parameter
    (its std over the std worth estimating, the weakest first) with its std and unit, the
    chains of the next poses from the front and from above, the enough banner."""
    import http.server
    from functools import partial

    from pincal.outputs.report.live import write_live_page

    write_live_page(tmp_path / "watch.html")
    w = {"robot": "scara4", "images": 30, "used": 29, "rejected": [], "rms_px": 0.01,
         "predicted": {"task_rms_mm": 0.02, "task_max_mm": 0.03, "goal_mm": 0.05},
         "enough": True, "enough_text": "the target is reached", "next_poses": [],
         "next_note": "", "updated": 0, "state": "fitted", "per_image": [], "weak": [],
         "history": [{"images": 10, "mm": 0.2}, {"images": 20, "mm": 0.05},
                     {"images": 29, "mm": 0.02}],
         "weak_bars": [{"parameter": "intrinsics.k3", "std": 0.31, "worth": 0.01,
                        "unit": "", "ratio": 31.0},
                       {"parameter": "j2.ry", "std": 2.5, "worth": 1.0, "unit": "mrad",
                        "ratio": 2.5}],
         "next_view": "next3d.html?v=1",
         "next_sketch": {"chains": [{"pose": "captured", "next": -1,
                                     "points": [[0, 0, 0], [0, 0, 400], [300, 0, 400]]},
                                    {"pose": "next 1", "next": 0,
                                     "points": [[0, 0, 0], [0, 0, 400], [0, 300, 400]]}],
                         "sensor": [1200, 0, 500]}}
    (tmp_path / "watch.json").write_text(json.dumps(w))
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), partial(http.server.SimpleHTTPRequestHandler, directory=tmp_path))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
                              "--virtual-time-budget=3000", "--dump-dom",
                              f"http://127.0.0.1:{server.server_address[1]}/watch.html"],
                             capture_output=True, text=True, timeout=120).stdout
    finally:
        server.shutdown()
        server.server_close()
    assert 'data-weak="2"' in dom and dom.count('class="weak"') == 2, dom[-3000:]
    assert dom.index(">intrinsics.k3<") < dom.index(">j2.ry<")
    assert "2.5 mrad" in dom and "worth estimating" in dom
    assert 'data-sketch="2"' in dom and dom.count('class="chain"') == 4
    assert "blue: the camera" in dom and 'data-fits="3"' in dom and 'data-enough="yes"' in dom
    assert "0.02 mm" in dom and "target 0.05 mm" in dom
