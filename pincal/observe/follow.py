"""A capture folder followed while it is taken (``pincal watch``): its rig from capture.yaml at
the start, then at each look the rows of joints.csv written so far (whole lines only) and the
corners of each image once it has arrived and decodes.

A row is read once; a row that is not one (a wrong cell count, a reading that is not finite or
is outside the joint limits) is named at once with why, and a row whose image has not arrived
(or does not decode) after ``image_timeout`` seconds is named and skipped. What has arrived is
handed to the fit as a :class:`pincal.inputs.captures.Capture` with its corners.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from ..inputs.captures import Capture, read_rig
from ..inputs.csvfiles import rows_so_far
from ..model.chain import KinematicModel
from ..vision.detect import read_gray
from .detection import find_corners

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif")


@dataclass
class Row:
    name: str
    q: np.ndarray | None
    """Chain joint values (n,), None for a row that is not one (``reason`` says why)."""
    seen: float
    """When the row was first read (time.monotonic)."""
    reason: str = ""
    corners: object = None
    """Detection's Corners once the image is read."""


@dataclass
class Follower:
    """A capture folder as it grows: its rig (capture.yaml, read at the start), the rows of
    joints.csv so far and the corners of the images that arrived."""

    root: Path
    kin: KinematicModel
    image_timeout: float = 30.0
    rows: dict = field(default_factory=dict)
    order: list = field(default_factory=list)
    intrinsics: dict = field(default_factory=dict)
    """{path: Corners} of intrinsics/ images, found at the start."""

    def __post_init__(self):
        rig = read_rig(self.root)
        self.tree, self.boards = rig.tree, rig.boards
        self.board, self.tool_frame, self.mount = rig.board, rig.tool_frame, rig.mount
        self.camera = rig.camera
        self.search = self.boards if self.tree is not None else self.board
        self.header_idx = None
        intr = sorted(p.name for p in (self.root / "intrinsics").glob("*")
                      if p.suffix.lower() in IMAGE_SUFFIXES)
        if intr:
            self.intrinsics = find_corners([self.root / "intrinsics" / n for n in intr],
                                           self.search)

    def poll(self, now: float) -> list[str]:
        """New rows read, images detected; returns the names whose state changed."""
        rows = rows_so_far(self.root / "joints.csv")
        if not rows:
            return []
        header = [h.strip() for h in rows[0]]
        if self.header_idx is None:
            where = self.root / "joints.csv"
            if not header or header[0] != "image":
                raise CaptureError(str(where), "the header must start with 'image'", line=1)
            self.header_idx = self.kin.column_indices(header[1:], f"{where} header")
            self.header = header
        changed = []
        for lineno, cells in enumerate(rows[1:], start=2):
            if not cells or not any(c.strip() for c in cells):
                continue
            name = cells[0].strip()
            if name in self.rows:
                continue
            row = Row(name, None, now)
            try:
                if len(cells) != len(self.header):
                    raise ValueError(f"{len(cells)} cells, expected {len(self.header)}")
                vals = np.array([float(c) for c in cells[1:]], float)
                if not np.all(np.isfinite(vals)):
                    raise ValueError("a reading that is not finite")
                q = vals[self.header_idx]
                lo, hi = self.kin.limits()
                if np.any(q < lo - 1e-3) or np.any(q > hi + 1e-3):
                    raise ValueError("a reading outside the joint limits")
                row.q = q
            except ValueError as exc:
                row.reason = f"joints.csv line {lineno}: {exc}"
            self.rows[name] = row
            self.order.append(name)
            changed.append(name)
        for name in self.order:
            row = self.rows[name]
            if row.corners is not None or row.reason:
                continue
            path = self.root / "images" / name
            if not path.is_file() or read_gray(path) is None:
                if now - row.seen > self.image_timeout:
                    row.reason = (f"its image has not arrived (or does not decode) after "
                                  f"{self.image_timeout:g} s")
                    changed.append(name)
                continue
            row.corners = find_corners([path], self.search, workers=1)[path]
            changed.append(name)
        return changed

    def capture(self) -> Capture | None:
        """The capture of the rows whose images arrived and were read (None: none yet)."""
        done = [n for n in self.order if self.rows[n].corners is not None]
        if not done:
            return None
        Q = np.array([self.rows[n].q for n in done])
        intr = tuple(sorted(p.name for p in self.intrinsics))
        return Capture(self.root, self.board, self.camera, self.tool_frame, self.mount,
                       tuple(self.kin.joint_names), tuple(done), Q, intr, tree=self.tree,
                       boards=tuple(self.boards))

    def found(self) -> dict:
        cap = self.capture()
        out = {cap.image_path(n): self.rows[n].corners for n in cap.images}
        out.update(self.intrinsics)
        return out

    def named(self) -> list[dict]:
        return [{"image": n, "reason": self.rows[n].reason} for n in self.order
                if self.rows[n].reason]
