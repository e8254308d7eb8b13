"""The observations a chain model predicts, flattened unit by unit: corners seen in images
(:class:`CornerObservations`, a unit of 2 pixel components), measured target poses
(:class:`PoseObservations`, 6) and tracked marker points (:class:`PointObservations`, 3); each
unit knows its image (or pose row), each image its joint values and, where there are several,
its session and its target. What the residuals of these units are is
:mod:`pincal.model.predict`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ModelError


class _Units:
    """Shared by the observation kinds: ``joint_values`` (N, n) per image or robot pose and
    ``image_index`` (M,) of each residual unit."""

    @property
    def n_images(self) -> int:
        return int(np.asarray(self.joint_values).shape[0])

    @property
    def n_units(self) -> int:
        return len(self.image_index)

    @cached_property
    def unit_slots(self) -> tuple[np.ndarray, int, np.ndarray]:
        """Of the units (sorted by image): the units per image (N,), the most of any image K,
        and each unit's slot (0 .. K-1) within its image. Kept: a solver asks at every
        evaluation of the same observations."""
        idx = np.asarray(self.image_index)
        counts = np.bincount(idx, minlength=self.n_images)
        K = int(counts.max()) if len(idx) else 0
        return counts, K, np.arange(len(idx)) - (np.cumsum(counts) - counts)[idx]

    @cached_property
    def seen_slots(self) -> tuple[np.ndarray, np.ndarray]:
        """The images with a unit (n,), and each unit's row (M,) in a layout of those images'
        units padded to K each (n K rows: row j K + slot for the j-th image seen)."""
        counts, K, slot = self.unit_slots
        seen = np.flatnonzero(counts)
        rank = np.zeros(self.n_images, int)
        rank[seen] = np.arange(len(seen))
        return seen, rank[np.asarray(self.image_index)] * K + slot


@dataclass(frozen=True)
class CornerObservations(_Units):
    """Detected corners of many images, flattened; corners sorted by image."""

    joint_values: np.ndarray
    """Chain joint values per image [rad or m]. Shape (N, n)."""
    image_index: np.ndarray
    """Image of each corner, non-decreasing. Shape (M,)."""
    board_points: np.ndarray
    """Each corner in the board frame [m]. Shape (M, 3)."""
    pixels: np.ndarray | None = None
    """Each corner as detected [px]. Shape (M, 2)."""
    session: np.ndarray | None = None
    """Session of each image (several capture folders in one fit), None for one session.
    Shape (N,)."""
    target: np.ndarray | None = None
    """A tree's target of each row (an image's view of one board), None for one target.
    Shape (N,)."""

    group = 2
    """Residual components per unit (u, v)."""
    data_name = "the images"
    in_pixels = True
    """Residuals in pixels (not in units of a stated noise)."""

    def unit_errors(self, r: np.ndarray) -> dict:
        """{'px': distance (M,) [px] of each corner} from the residuals."""
        return {"px": np.linalg.norm(np.asarray(r).reshape(-1, 2), axis=1)}

    def __post_init__(self):
        idx = np.asarray(self.image_index)
        if idx.size and np.any(np.diff(idx) < 0):
            raise ModelError("corners must be sorted by image")

    def subset(self, keep: np.ndarray) -> CornerObservations:
        """Only the corners kept (images keep their indices). The subset knows what it was
        cut from (``subset_of``: these observations and the mask), so a model's evaluation of
        the whole at x answers for the subset at x (its rows, unchanged)."""
        sub = CornerObservations(self.joint_values, self.image_index[keep],
                                 self.board_points[keep], self.pixels[keep], self.session,
                                 self.target)
        object.__setattr__(sub, "subset_of", (self, np.asarray(keep)))
        return sub

    @classmethod
    def full_board(cls, joint_values: np.ndarray, board_points: np.ndarray,
                   pixels: np.ndarray | None = None) -> CornerObservations:
        """Every corner of ``board_points`` (K, 3) seen in every image; pixels (N, K, 2)."""
        jv = np.atleast_2d(joint_values)
        N, K = jv.shape[0], board_points.shape[0]
        return cls(jv, np.repeat(np.arange(N), K), np.tile(board_points, (N, 1)),
                   None if pixels is None else np.asarray(pixels).reshape(N * K, 2))


@dataclass(frozen=True)
class PoseObservations(_Units):
    """Measured sensor_T_target poses, one per row (poses.csv)."""

    joint_values: np.ndarray
    """Chain joint values per row [rad or m]. Shape (N, n)."""
    poses: np.ndarray
    """Measured sensor_T_target [m]. Shape (N, 4, 4)."""
    position_std: float
    """Noise of each position component [m]."""
    orientation_std: float
    """Noise of each rotation-vector component [rad]."""
    image_index: np.ndarray | None = None
    """Row of each unit (one unit per row; a subset drops rows). Default: 0..N-1."""
    session: np.ndarray | None = None
    """Session of each row, None for one session. Shape (N,)."""
    target: np.ndarray | None = None
    """A tree's target of each row, None for one target. Shape (N,)."""
    row_scale: np.ndarray | None = None
    """Per row, a factor on its residual (N,): the stated noise over the row's own
    (:mod:`pincal.identify.row_noise`: poses.csv's std columns beside each pose's own error),
    so that the residual is in units of each row's noise; None: every row at the stated."""

    group = 6
    """Residual components per unit: position (3) / position_std, rotation (3) /
    orientation_std (times ``row_scale``)."""
    data_name = "the measured poses"
    in_pixels = False

    def physical(self, r: np.ndarray) -> np.ndarray:
        """The residual units (M, 6) in metres and radians: the scale taken off."""
        r = np.asarray(r, float).reshape(-1, 6)
        if self.row_scale is not None:
            r = r / np.asarray(self.row_scale, float)[np.asarray(self.image_index)][:, None]
        return r * np.array([self.position_std] * 3 + [self.orientation_std] * 3)

    def unit_errors(self, r: np.ndarray) -> dict:
        """{'position_m': (M,) [m], 'orientation_rad': (M,) [rad]} per row."""
        e = self.physical(r)
        return {"position_m": np.linalg.norm(e[:, :3], axis=1),
                "orientation_rad": np.linalg.norm(e[:, 3:], axis=1)}

    def __post_init__(self):
        if self.image_index is None:
            object.__setattr__(self, "image_index", np.arange(len(self.poses)))

    def subset(self, keep: np.ndarray) -> PoseObservations:
        return PoseObservations(self.joint_values, self.poses, self.position_std,
                                self.orientation_std, self.image_index[keep], self.session,
                                self.target, self.row_scale)


@dataclass(frozen=True)
class PointObservations(_Units):
    """Measured marker positions in the tracker frame (points.csv), sorted by row."""

    joint_values: np.ndarray
    """Chain joint values per robot pose [rad or m]. Shape (N, n)."""
    image_index: np.ndarray
    """Robot pose of each point, non-decreasing. Shape (M,)."""
    marker: np.ndarray
    """Marker index of each point (into the tool_points table). Shape (M,)."""
    points: np.ndarray
    """Measured positions [m]. Shape (M, 3)."""
    position_std: float
    """Noise of each coordinate [m]."""
    session: np.ndarray | None = None
    """Session of each robot pose, None for one session. Shape (N,)."""
    target: np.ndarray | None = None
    """A tree's target of each row, None for one target. Shape (N,)."""
    unit_scale: np.ndarray | None = None
    """Per measured point, a factor on its residual (M,): the stated noise over the point's
    own (:mod:`pincal.identify.row_noise`); None: every point at the stated."""

    group = 3
    data_name = "the measured points"
    in_pixels = False

    def physical(self, r: np.ndarray) -> np.ndarray:
        """The residual units (M, 3) in metres: the scale taken off."""
        r = np.asarray(r, float).reshape(-1, 3)
        if self.unit_scale is not None:
            r = r / np.asarray(self.unit_scale, float)[:, None]
        return r * self.position_std

    def unit_errors(self, r: np.ndarray) -> dict:
        """{'position_m': (M,) [m]} per measured point."""
        return {"position_m": np.linalg.norm(self.physical(r), axis=1)}

    def subset(self, keep: np.ndarray) -> PointObservations:
        return PointObservations(self.joint_values, self.image_index[keep], self.marker[keep],
                                 self.points[keep], self.position_std, self.session,
                                 self.target, None if self.unit_scale is None
                                 else np.asarray(self.unit_scale)[keep])
