"""The only URDF writer: the input URDF with the chain joints' ``<origin>`` corrected.

For chain joint j with correction twist ``x_j`` (see :mod:`pincal.model.chain`) the new origin is::

    origin' = origin . exp(x_j)

Everything else in the file (names, limits, inertias, visuals, collisions, mesh paths, comments
and layout) is left as it was: the XML tree is edited in place with lxml and written back whole.
Numbers are written with Python's shortest round-trip repr, so the reloaded model reproduces the
corrected kinematics to rounding (1e-15 m), far inside the 1e-9 m the tests ask for.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from lxml import etree

from ..errors import InputError, URDFError
from ..model.chain import exp6, matrix_from_rpy, rpy_from_matrix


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


def corrected_origins(source: str | Path, corrections: dict[str, np.ndarray]) -> dict:
    """{joint: (xyz (3,) [m], rpy (3,) [rad])}: the URDF ``<origin>`` of each named joint of
    ``source`` after its correction, origin . exp(x) (the joint's own origin when x is zero),
    with the numbers exactly as :func:`write_corrected_urdf` writes them."""
    tree = _parse(source)
    joints = {j.get("name"): j for j in tree.getroot().findall("joint")}
    out = {}
    for name, x in corrections.items():
        if name not in joints:
            raise URDFError(str(source), f"no joint named '{name}'")
        o = joints[name].find("origin")
        xyz = _parse_triplet(None if o is None else o.get("xyz"), str(source), name, "xyz")
        rpy = _parse_triplet(None if o is None else o.get("rpy"), str(source), name, "rpy")
        x = np.asarray(x, float)
        if np.any(x):
            T = origin_matrix(xyz, rpy) @ exp6(x)
            xyz, rpy = T[:3, 3], rpy_from_matrix(T[:3, :3])
        out[name] = (np.array([float(_num(v)) for v in xyz]),
                     np.array([float(_num(v)) for v in rpy]))
    return out


def write_corrected_urdf(source: str | Path, destination: str | Path,
                         corrections: dict[str, np.ndarray], note: str | None = None) -> Path:
    """Write ``source`` to ``destination`` with ``origin . exp(x)`` for each named joint, and
    ``note`` as an XML comment after the declaration.

    ``corrections`` maps joint names to twists (6,) [m, rad]. A minimal edit: the text of the
    input is kept byte for byte except the ``xyz`` and ``rpy`` values of the origins that change
    (an origin is added to a joint that had none); the edited text is parsed back and checked
    against the same edit made on the XML tree, and that tree is written instead should they
    ever differ. The source is never written.
    """
    source, destination = Path(source), Path(destination)
    if destination.exists() and destination.resolve() == source.resolve():
        raise InputError(f"{destination}: refusing to overwrite the input URDF",
                         culprit=str(destination))
    tree = _parse(source)
    text = source.read_text(encoding="utf-8")
    joints = {j.get("name"): j for j in tree.getroot().findall("joint")}
    changed = {n: x for n, x in corrections.items() if np.any(np.asarray(x, float))}
    origins = corrected_origins(source, changed)
    try:
        edited = _edit_text(text, joints, origins)
    except ValueError:
        edited = None
    _edit_tree(joints, origins)  # the reference the text edit must equal
    if edited is not None:
        try:
            back = etree.fromstring(edited.encode("utf-8"),
                                    etree.XMLParser(remove_blank_text=False))
            same = (etree.tostring(back, method="c14n")
                    == etree.tostring(tree.getroot(), method="c14n"))
        except etree.XMLSyntaxError:
            same = False
        if not same:
            edited = None
    if edited is None:  # the tree, serialised, behind the input's prolog
        root = tree.getroot()
        lines = text.splitlines(keepends=True)
        head = "".join(lines[: root.sourceline - 1])
        first = lines[root.sourceline - 1]
        head += first[: first.find("<" + root.tag)]
        edited = head + etree.tostring(root, encoding="unicode") + "\n"
    if note:
        edited = _with_comment(edited, note)
    destination.parent.mkdir(parents=True, exist_ok=True)
    destination.write_text(edited, encoding="utf-8")
    return destination


def _origin_attrs(xyz, rpy) -> dict:
    return {"xyz": " ".join(_num(v) for v in xyz), "rpy": " ".join(_num(v) for v in rpy)}


def _edit_tree(joints: dict, origins: dict) -> None:
    for name, (xyz, rpy) in origins.items():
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
        for k, v in _origin_attrs(xyz, rpy).items():
            o.set(k, v)


def _line_offsets(text: str) -> list[int]:
    out, pos = [0], 0
    for line in text.splitlines(keepends=True):
        pos += len(line)
        out.append(pos)
    return out


def _tag_at(text: str, start_of_line: int, tag: str) -> tuple[int, int]:
    """(start, end) of the first ``<tag`` element start tag at or after a line's start."""
    m = re.compile(rf"<{tag}(?=[\s/>])").search(text, start_of_line)
    if m is None:
        raise ValueError(tag)
    end = text.find(">", m.start())
    if end < 0:
        raise ValueError(tag)
    return m.start(), end + 1


def _edit_text(text: str, joints: dict, origins: dict) -> str:
    """The input text with only the changed origins' values replaced (ValueError when an
    origin cannot be found where the parser saw it)."""
    offs = _line_offsets(text)
    edits = []  # (start, end, replacement)
    for name, (xyz, rpy) in origins.items():
        j = joints[name]
        attrs = _origin_attrs(xyz, rpy)
        o = j.find("origin")
        if o is not None:
            start, end = _tag_at(text, offs[o.sourceline - 1], "origin")
            tag = text[start:end]
            for k, v in attrs.items():
                m = re.search(rf"(\s{k}\s*=\s*)([\"'])(.*?)\2", tag)
                if m:
                    tag = tag[:m.start(3)] + v + tag[m.end(3):]
                else:
                    cut = len(tag) - (2 if tag.endswith("/>") else 1)
                    tag = f'{tag[:cut].rstrip()} {k}="{v}"{tag[cut:]}'
            edits.append((start, end, tag))
            continue
        child = j.find("child")
        if child is None:
            raise ValueError(name)
        start, end = _tag_at(text, offs[child.sourceline - 1], "child")
        line = text[offs[child.sourceline - 1]:start]
        indent = line if not line.strip() else ""
        edits.append((end, end, f'\n{indent}<origin xyz="{attrs["xyz"]}" rpy="{attrs["rpy"]}"/>'))
    for start, end, new in sorted(edits, reverse=True):
        text = text[:start] + new + text[end:]
    return text


def _with_comment(text: str, note: str) -> str:
    """``note`` as a comment after the XML declaration (or first)."""
    comment = "<!-- " + note.replace("--", "- -") + " -->\n"
    m = re.match(r"\s*<\?xml[^>]*\?>[ \t]*\r?\n?", text)
    if m:
        return text[:m.end()] + ("" if text[:m.end()].endswith("\n") else "\n") + comment \
            + text[m.end():]
    return comment + text
