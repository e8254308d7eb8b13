"""Calibration boards: their description and their corners in the board frame (pure numpy).

Board frame (docs/spec.md section 1): origin at the first inner corner, x along the first row of
corners, y along the columns, z = x cross y pointing away from the side that shows the printed
face. Inner corner k sits at ``(s * (k % cols), s * (k // cols), 0)``, s the square size [m].

* chessboard: ``inner_corners: [cols, rows]``. The square diagonally outside corner 0 (centred at
  (-s/2, -s/2)) is black, which fixes the corner order when ``cols + rows`` is odd (the board then
  looks different turned by 180 degrees). Boards with ``cols + rows`` even are symmetric under
  that turn and are refused: their corner order cannot be told from the image.
* charuco: ``squares: [cols, rows]`` (squares, as OpenCV counts them), ``marker_size``,
  ``dictionary``. Inner corner id k is OpenCV's ChArUco corner id k, and the board frame's origin
  is OpenCV's corner 0 (one square in from the board's outer corner).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DICTIONARIES = (
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
)


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board."""

    type: str
    """'chessboard' or 'charuco'."""
    cols: int
    """Inner corners along the board's x."""
    rows: int
    """Inner corners along the board's y."""
    square_size: float
    """Edge of one square [m]."""
    marker_size: float = 0.0
    """ChArUco: edge of one ArUco marker [m]."""
    dictionary: str = ""
    """ChArUco: OpenCV's predefined dictionary name, e.g. DICT_5X5_100."""
    first_id: int = 0
    """ChArUco: the id of its first marker (its markers are first_id, first_id + 1, ...):
    several boards in one image (a tree's targets) are told apart by their ids."""

    @property
    def n_markers(self) -> int:
        """ChArUco: its markers (one on every other square)."""
        sx, sy = self.squares
        return (sx * sy) // 2

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def squares(self) -> tuple[int, int]:
        """(columns, rows) of squares."""
        return self.cols + 1, self.rows + 1

    def object_points(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Corners (M, 3) [m] in the board frame, all of them or those with the given ids."""
        k = np.arange(self.n_corners) if ids is None else np.asarray(ids, dtype=int)
        s = self.square_size
        return np.stack([s * (k % self.cols), s * (k // self.cols), np.zeros(k.size)], axis=1)

    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) [m]: the printed squares' outer edges in the board frame."""
        s = self.square_size
        return (-s, -s, self.cols * s, self.rows * s)

    def outline(self, per_edge: int = 16) -> np.ndarray:
        """Points (4 * per_edge, 3) on the board's outer edge, white margin (one square)
        included [m]."""
        x0, y0, x1, y1 = self.extent()
        m = self.square_size
        x0, y0, x1, y1 = x0 - m, y0 - m, x1 + m, y1 + m
        t = np.linspace(0, 1, per_edge, endpoint=False)
        edges = [np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y0)]),
                 np.column_stack([np.full_like(t, x1), y0 + (y1 - y0) * t]),
                 np.column_stack([x1 - (x1 - x0) * t, np.full_like(t, y1)]),
                 np.column_stack([np.full_like(t, x0), y1 - (y1 - y0) * t])]
        e = np.vstack(edges)
        return np.column_stack([e, np.zeros(len(e))])

    def centre(self) -> np.ndarray:
        """Centre of the inner corners in the board frame [m]."""
        s = self.square_size
        return np.array([s * (self.cols - 1) / 2.0, s * (self.rows - 1) / 2.0, 0.0])

    def to_dict(self) -> dict:
        """As written in capture.yaml."""
        if self.type == "chessboard":
            return {"type": "chessboard", "inner_corners": [self.cols, self.rows],
                    "square_size": self.square_size}
        out = {"type": "charuco", "squares": [self.cols + 1, self.rows + 1],
               "square_size": self.square_size, "marker_size": self.marker_size,
               "dictionary": self.dictionary}
        if self.first_id:
            out["first_id"] = self.first_id
        return out


def symmetric_chessboard_problem(cols: int, rows: int) -> str | None:
    """Why a chessboard's corner order would be ambiguous, or None."""
    if (cols + rows) % 2 == 0:
        return (f"a chessboard of {cols} x {rows} inner corners looks the same turned by 180 "
                f"degrees, so which corner comes first cannot be told from an image; use counts "
                f"of different parity (e.g. [{cols + 1}, {rows}]) or a ChArUco board")
    return None
