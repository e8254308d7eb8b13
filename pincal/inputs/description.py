"""The robot description a command is given: a URDF file, the name of a robot pincal knows, or a
xacro file expanded in-process (xacrodoc on PyPI's xacro: no ROS installation needed;
``$(find pkg)`` and ``package://`` resolve through ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and the
folders above the file).

A xacro is expanded once per process into a URDF in a temporary folder (named after it:
``ROBOT.urdf``), which every stage then reads; the outputs (calibrated.urdf) are that expanded
URDF with corrected origins. Errors in a xacro are bad input: the file, and the line where the
parser or the name it could not evaluate is found.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import re
import shutil
import tempfile
from pathlib import Path

from ..errors import InputError, URDFError
from .robots import urdf_path

XACRO_SUFFIXES = (".xacro",)


def parse_xacro_args(pairs) -> dict:
    """{name: value} from ``name:=value`` strings (``--xacro-arg``)."""
    out = {}
    for p in pairs or ():
        name, sep, value = str(p).partition(":=")
        if not sep or not name.strip():
            raise InputError(f"--xacro-arg '{p}': expected name:=value", culprit="--xacro-arg")
        out[name.strip()] = value
    return out


def movable_joints(urdf: str | Path) -> list[str] | None:
    """Names of the URDF's joints that move (not fixed; mimic joints included), read with the
    standard library's XML parser: a check of joint names that needs no kinematics library
    (a misspelt joints.csv header is refused in 0.3 s, before any image is decoded). None when
    the file cannot be parsed here (the kinematics' own reader then says why)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(str(urdf)).getroot()
    except (ET.ParseError, OSError):
        return None
    return [j.get("name") for j in root.iter("joint")
            if j.get("type") not in (None, "fixed") and j.get("name")]


def all_joints(urdf: str | Path) -> list[str] | None:
    """Names of every joint of the URDF, fixed ones too (as :func:`movable_joints`; None when
    the file cannot be parsed here)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(str(urdf)).getroot()
    except (ET.ParseError, OSError):
        return None
    return [j.get("name") for j in root.iter("joint") if j.get("name")]


def chain_joints(urdf: str | Path, frame: str) -> list[str] | None:
    """The moving joints (mimic ones left out) on the path from the URDF's root to the link
    ``frame``, read with the standard library's XML parser (as :func:`movable_joints`); None
    when the file cannot be parsed here or ``frame`` is no link of it (a joint's frame, say:
    the kinematics' own reader then decides)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(str(urdf)).getroot()
    except (ET.ParseError, OSError):
        return None
    into = {}
    for j in root.iter("joint"):
        child, parent = j.find("child"), j.find("parent")
        if child is not None and parent is not None:
            into[child.get("link")] = (j, parent.get("link"))
    links = {lk.get("name") for lk in root.iter("link")}
    if frame not in links:
        return None
    out, link, seen = [], frame, set()
    while link in into and link not in seen:
        seen.add(link)
        j, link = into[link]
        if j.get("type") not in (None, "fixed") and j.find("mimic") is None:
            out.append(j.get("name"))
    return out[::-1]


def is_xacro(path: str | Path) -> bool:
    return Path(path).suffix in XACRO_SUFFIXES


_EXPANDED: dict = {}


def robot_description(arg: str | Path, xacro_args=None) -> Path:
    """The URDF file of a command's ROBOT argument: the file itself, a known robot's URDF, or a
    xacro's expansion (with ``xacro_args`` {name: value}, or ``name:=value`` strings)."""
    args = xacro_args if isinstance(xacro_args, dict) else parse_xacro_args(xacro_args)
    p = urdf_path(arg)
    if not is_xacro(p):
        if args:
            raise InputError(f"--xacro-arg is for a .xacro robot description, and {p} is not "
                             "one", culprit="--xacro-arg")
        return p
    key = (str(p.resolve()), tuple(sorted(args.items())))
    if key not in _EXPANDED:
        _EXPANDED[key] = expand_xacro(p, args)
    return _EXPANDED[key]


def _locate(text: str, message: str) -> int | None:
    """The first line of the xacro that holds a name the error message quotes."""
    names = re.findall(r"'([^']+)'|(xacro:[\w.-]+)|name ([\w.-]+)", message)
    for groups in names:
        for name in groups:
            if not name:
                continue
            for k, line in enumerate(text.splitlines(), start=1):
                if name in line:
                    return k
    return None


def expand_xacro(path: Path, args: dict) -> Path:
    """Expand ``path`` with its arguments into a URDF file of a temporary folder."""
    from xml.parsers.expat import ExpatError

    import xacro
    from xacrodoc import XacroDoc

    text = path.read_text(encoding="utf-8", errors="replace")
    noise = io.StringIO()
    try:
        with contextlib.redirect_stderr(noise), contextlib.redirect_stdout(noise):
            urdf = XacroDoc.from_file(str(path), subargs=dict(args)).to_urdf_string()
    except ExpatError as exc:
        raise URDFError(str(path), f"line {exc.lineno}, column {exc.offset}: malformed XML "
                                   f"({xacro_message(exc)})") from None
    except (xacro.XacroException, KeyError, NameError, ValueError, OSError) as exc:
        msg = xacro_message(exc)
        line = _locate(text, msg)
        where = f"line {line}: " if line else ""
        raise URDFError(str(path), f"{where}xacro could not expand it: {msg}") from None
    folder = Path(tempfile.mkdtemp(prefix="pincal-xacro-"))
    atexit.register(shutil.rmtree, folder, True)
    out = folder / (path.name[: -len(path.suffix)] if path.name.endswith(".xacro")
                    else path.stem)
    if out.suffix != ".urdf":
        out = out.with_name(out.name + ".urdf")
    out.write_text(urdf, encoding="utf-8")
    return out


def xacro_message(exc: Exception) -> str:
    """One line of an xacro error."""
    return " ".join(str(exc).split())[:300]
