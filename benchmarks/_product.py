"""Timing the product itself: `python -m pincal fit` as a user runs it, its peak memory (the
whole process tree: detection's and the figures' processes too), and a busy process beside
it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path


def _tree_rss(root_pid: int) -> int:
    """Resident memory [bytes] of a process and all its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    rss = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                stat = f.read()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/statm") as f:
                rss[int(d)] = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(d))
    total, stack = 0, [root_pid]
    while stack:
        p = stack.pop()
        total += rss.get(p, 0)
        stack += children.get(p, [])
    return total


def installed_bytecode() -> None:
    """Compile pincal's modules to bytecode (``compileall``), as ``pip install`` does and as
    Python itself does on an editable install's first run: a machine that sets
    PYTHONDONTWRITEBYTECODE (this one does) would otherwise time the compilation of pincal's 40
    modules (about 0.1 s) into every command. The variable only stops the writing; the
    commands read the bytecode made here."""
    import compileall

    import pincal

    compileall.compile_dir(str(Path(pincal.__file__).parent), quiet=1)


_COMPILED: list = []


def run(args: list[str], cwd: Path | None = None, runner: list[str] | None = None) -> dict:
    """Run ``python -m pincal ARGS`` (``runner``: another command line before ARGS in place of
    ``-m pincal``, e.g. benchmarks/_white.py SIGMA); returns {wall [s], peak_mb (process
    tree), rc, stderr}."""
    if not _COMPILED:
        installed_bytecode()
        _COMPILED.append(True)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *(runner or ["-m", "pincal"]), *args], cwd=cwd,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = [0]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _tree_rss(proc.pid))
            done.wait(0.2)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    done.set()
    th.join()
    return {"wall": wall, "peak_mb": peak[0] / 2 ** 20, "rc": proc.returncode, "stderr": err}


def fit_command(robot: str, captures: Path | None, out: Path,
                observations: Path | None = None) -> dict:
    """One `pincal fit` (images, or --observations): wall time, peak memory and the stage
    times of its report.json."""
    args = ["fit", robot] + ([str(captures)] if captures else [])
    if observations:
        args += ["--observations", str(observations)]
    r = run(args + ["-o", str(out), "--overwrite"])
    if r["rc"] not in (0, 3):
        raise RuntimeError(f"pincal fit failed ({r['rc']}): {r['stderr'][-2000:]}")
    r["seconds"] = json.loads((out / "report.json").read_text())["seconds"]
    return r


class Busy:
    """One CPU-bound process beside the measurement (a context manager)."""

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        time.sleep(0.3)
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()
