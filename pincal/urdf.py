"""The only URDF writer: the input URDF with the chain joints' ``<origin>`` corrected.

For chain joint j with correction twist ``x_j`` (see :mod:`pincal.model`) the new origin is::

    origin' = origin . exp(x_j)

Everything else in the file (names, limits, inertias, visuals, collisions, mesh paths, comments
and layout) is left as it was: the XML tree is edited in place with lxml and written back whole.
Numbers are written with Python's shortest round-trip repr, so the reloaded model reproduces the
corrected kinematics to rounding (1e-15 m), far inside the 1e-9 m the tests ask for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lxml import etree

from .errors import InputError, URDFError
from .model import exp6, matrix_from_rpy, rpy_from_matrix


def _num(v: float) -> str:
    v = float(v)
    if abs(v) < 1e-15:  # rounding noise of the exp/rpy round trip, far below 1e-9 m or rad
        return "0"
    return repr(v)


def _parse_triplet(text: str | None, path: str, joint: str, attr: str) -> np.ndarray:
    if text is None:
        return np.zeros(3)
    try:
        vals = np.array([float(t) for t in text.split()])
    except ValueError:
        raise URDFError(path, f"joint '{joint}': origin {attr}='{text}' is not three numbers") \
            from None
    if vals.shape != (3,) or not np.all(np.isfinite(vals)):
        raise URDFError(path, f"joint '{joint}': origin {attr}='{text}' is not three numbers")
    return vals


def origin_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """4x4 of a URDF origin (xyz [m], rpy [rad])."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rpy(rpy)
    T[:3, 3] = xyz
    return T


def _parse(path: str | Path):
    path = Path(path)
    if not path.is_file():
        raise URDFError(str(path), "no such file")
    try:
        parser = etree.XMLParser(remove_blank_text=False, remove_comments=False)
        return etree.parse(str(path), parser)
    except etree.XMLSyntaxError as exc:
        raise URDFError(str(path), f"malformed XML ({exc})") from None


def write_corrected_urdf(source: str | Path, destination: str | Path,
                         corrections: dict[str, np.ndarray]) -> Path:
    """Write ``source`` to ``destination`` with ``origin . exp(x)`` for each named joint.

    ``corrections`` maps joint names to twists (6,) [m, rad]. The source is never written.
    """
    source, destination = Path(source), Path(destination)
    if destination.exists() and destination.resolve() == source.resolve():
        raise InputError(f"{destination}: refusing to overwrite the input URDF",
                         culprit=str(destination))
    tree = _parse(source)
    joints = {j.get("name"): j for j in tree.getroot().findall("joint")}
    for name, x in corrections.items():
        if name not in joints:
            raise URDFError(str(source), f"no joint named '{name}'")
        x = np.asarray(x, float)
        if not np.any(x):
            continue
        j = joints[name]
        o = j.find("origin")
        if o is None:
            o = etree.Element("origin")
            anchor = j.find("child")
            if anchor is not None:
                anchor.addnext(o)
                o.tail = anchor.tail
            else:
                j.insert(0, o)
        xyz = _parse_triplet(o.get("xyz"), str(source), name, "xyz")
        rpy = _parse_triplet(o.get("rpy"), str(source), name, "rpy")
        T = origin_matrix(xyz, rpy) @ exp6(x)
        o.set("xyz", " ".join(_num(v) for v in T[:3, 3]))
        o.set("rpy", " ".join(_num(v) for v in rpy_from_matrix(T[:3, :3])))
    destination.parent.mkdir(parents=True, exist_ok=True)
    # keep the prolog (declaration, leading comments, line breaks) byte for byte
    root = tree.getroot()
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    head = "".join(lines[: root.sourceline - 1])
    first = lines[root.sourceline - 1]
    head += first[: first.find("<" + root.tag)]
    body = etree.tostring(root, encoding="unicode")
    destination.write_text(head + body + "\n", encoding="utf-8")
    return destination
