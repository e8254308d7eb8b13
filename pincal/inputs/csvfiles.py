"""The CSV files of a capture folder: one reader, one header check and one row check shared by
joints.csv, poses.csv, points.csv, tool_poses.csv and the task and target files, and the
joints.csv reader.

CSV as spreadsheets write it is read: a UTF-8 byte-order mark (Excel's "CSV UTF-8"), CRLF or CR
line ends, and a European spreadsheet's ``;`` separator with decimal commas (``0,25``) when the
header line holds ``;`` and no ``,``. Every problem raises :class:`pincal.errors.CaptureError`
naming the file, line and column.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from ..errors import CaptureError

DECIMAL_COMMA = re.compile(r"^\s*[+-]?(\d+,\d*|,\d+)([eE][+-]?\d+)?\s*$")
"""A number written with a decimal comma (``-0,25``, ``1,5e-3``)."""


def separator(text: str) -> str:
    """The CSV separator of a file's text: ``;`` when its first non-blank line holds ``;`` and
    no ``,`` (a European spreadsheet's CSV), else ``,``."""
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    return ";" if ";" in first and "," not in first else ","


def read_csv_rows(path: Path, what: str, header: str) -> list[list[str]]:
    """The rows of a CSV file with a non-empty header line, as a spreadsheet may write it (the
    module docstring: a byte-order mark, CRLF, ``;`` with decimal commas, which become points);
    ``what`` (one row per ...) and ``header`` ('image,<joint>,...') word the errors."""
    if not path.is_file():
        raise CaptureError(str(path), f"missing (one row per {what}: {header})")
    try:
        rows = text_rows(path.read_bytes().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CaptureError(str(path), f"unreadable ({exc})") from None
    if not rows or not rows[0]:
        raise CaptureError(str(path), f"empty: expected a header {header}", line=1)
    return rows


def text_rows(text: str) -> list[list[str]]:
    """The rows of a CSV file's text (its byte-order mark removed): the separator by
    :func:`separator`, decimal commas turned into points where it is ``;``."""
    sep = separator(text)
    rows = list(csv.reader(io.StringIO(text, newline=""), delimiter=sep))
    if sep == ";":
        rows = [[c.replace(",", ".") if DECIMAL_COMMA.match(c) else c for c in row]
                for row in rows]
    return rows


def rows_so_far(path: Path) -> list[list[str]]:
    """The whole lines of a CSV file another program is still writing, as rows (the last line
    is left out until its line end is written); [] while the file is missing or empty."""
    if not path.is_file():
        return []
    text = path.read_bytes().decode("utf-8-sig", errors="replace")
    text = text[:text.rfind("\n") + 1]
    return text_rows(text) if text.strip() else []


def joint_columns(path: Path, header: list[str], first: int) -> tuple[str, ...]:
    """The joint names of a CSV header from column ``first`` (0-based) on: at least one, none
    empty, none twice."""
    joints = tuple(header[first:])
    if not joints:
        raise CaptureError(str(path), "the header names no joint", line=1)
    seen = set()
    for c, name in enumerate(joints, start=first + 1):
        if not name:
            raise CaptureError(str(path), "empty column name", line=1, column=c)
        if name in seen:
            raise CaptureError(str(path), f"joint '{name}' appears twice", line=1, column=c)
        seen.add(name)
    return joints


def data_rows(path: Path, rows: list[list[str]], width: int):
    """(line number, cells) of the rows after the header, blank lines skipped, each of
    ``width`` cells."""
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != width:
            raise CaptureError(str(path), f"expected {width} values, got {len(row)}",
                               line=lineno)
        yield lineno, row


def read_joints_csv(path: Path, images_dir: Path | None):
    """(header, image names, values (N, J)) of a joints.csv; images checked if images_dir."""
    rows = read_csv_rows(path, "robot image", "image,<joint name>,...")
    header = [h.strip() for h in rows[0]]
    if header[0] != "image":
        raise CaptureError(str(path), f"the header must start with 'image', not '{header[0]}'",
                           line=1, column=1)
    joints = joint_columns(path, header, 1)
    names, values, used = [], [], set()
    for lineno, row in data_rows(path, rows, len(header)):
        image = row[0].strip()
        if not image:
            raise CaptureError(str(path), "empty image name", line=lineno, column="image")
        if image in used:
            raise CaptureError(str(path), f"image '{image}' is listed twice", line=lineno,
                               column="image")
        used.add(image)
        if images_dir is not None and not (images_dir / image).is_file():
            raise CaptureError(str(path), f"image '{image}' not found under {images_dir}",
                               line=lineno, column="image")
        vals = [number_cell(path, cell.strip(), lineno, name, "a finite joint reading")
                for name, cell in zip(joints, row[1:], strict=True)]
        names.append(image)
        values.append(vals)
    if not names:
        raise CaptureError(str(path), "no rows: expected one row per robot image", line=2)
    return joints, tuple(names), np.array(values, dtype=float)


def number_cell(path: Path, cell: str, lineno: int, column: str, finite: str = "finite",
                empty: float | None = None) -> float:
    """A cell as a finite number; else bad input naming the file, line and column (``finite``
    words what it must be); an empty cell is ``empty`` when one is given (NaN: not recorded)."""
    if empty is not None and cell == "":
        return empty
    try:
        v = float(cell)
    except ValueError:
        raise CaptureError(str(path), f"'{cell}' is not a number", line=lineno,
                           column=column) from None
    if not math.isfinite(v):
        raise CaptureError(str(path), f"{cell} is not {finite}", line=lineno, column=column)
    return v


def number_value(v, path: Path, key: str, positive: bool = False) -> float:
    """A capture.yaml value as a finite number (``positive``: above zero); else bad input
    naming the file and the key."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise CaptureError(str(path), f"'{v}' is not a number", key=key) from None
    if not math.isfinite(f):
        raise CaptureError(str(path), f"{v} is not finite", key=key)
    if positive and f <= 0:
        raise CaptureError(str(path), f"{v} must be positive", key=key)
    return f
