"""The output folder OUT/ of a command, checked before any work: it is not an input, nor inside
one, holds no files unless ``--overwrite``, and can be created and written (a file is made in
it and removed; whatever folders the probe made are removed again). Light on purpose: the
command line runs it before the image search starts and before the solver's libraries load.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import InputError

OWN_FILES = ("calibrated.urdf", "suspect.urdf", "report.json", "observations.json",
             "report.html", "pixel_error.png", "position_error.png", "board_positions.png",
             "convergence.png", "axes.png", "corrections.png", "view3d.html", "camera_info.yaml",
             "joint_origins.yaml", "ur_kinematics.yaml", "joint_offsets.yaml",
             "handeye.yaml", "suspect.handeye.yaml", "compensation.yaml", "watch.json",
             "watch.html", "next.csv", "tree_frames.yaml")
"""Every file a fit may write into OUT/: ``--overwrite`` replaces these and no other."""


def check_writable(out: Path) -> None:
    """OUT can be created and a file written in it, else bad input naming OUT and why (a
    read-only file system, a path through a file, no permission). The folders made to find out
    are removed again: nothing is left behind by a command that then refuses its input."""
    out = Path(out)
    missing = []
    p = out.absolute()
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    made = []
    try:
        for d in reversed(missing):
            d.mkdir()
            made.append(d)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".pincal-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"output folder {out} cannot be written ({exc.strerror or exc}); "
                         "choose another -o", culprit=str(out)) from None
    finally:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass


def check_out_folder(out: Path, inputs: list[Path], overwrite: bool = False) -> None:
    """OUT must not be, or lie inside, an input folder, nor be or overwrite an input file; an
    OUT that holds files is refused unless ``overwrite``; OUT must be writable."""
    out = Path(out)
    o = out.resolve()
    written = {o / n for n in OWN_FILES}
    for p in inputs:
        pr = Path(p).resolve()
        if Path(p).is_dir() and (o == pr or pr in o.parents):
            raise InputError(f"output folder {out} is inside the input folder {p}: nothing "
                             "under the captures is ever written; choose another -o",
                             culprit=str(out))
        if not Path(p).is_dir() and (o == pr or pr in written):
            raise InputError(f"output folder {out} would overwrite the input {p}; choose "
                             "another -o", culprit=str(out))
    if out.is_file():
        raise InputError(f"output folder {out} is a file; choose another -o", culprit=str(out))
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held and not overwrite:
        shown = ", ".join(held[:5]) + (f", ... ({len(held)} in all)" if len(held) > 5 else "")
        raise InputError(f"output folder {out} already holds files ({shown}); choose a new "
                         "folder, or pass --overwrite to replace pincal's own files there "
                         "(and no other)", culprit=str(out))
    check_writable(out)
