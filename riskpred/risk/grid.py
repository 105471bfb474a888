"""The regular grid a location-risk heatmap lives on.

Clean layout, used by every project heatmap: ``values[row, col]`` with
``row`` = y index counted from the south edge (``y_min``) and ``col`` = x index
counted from the west edge (``x_min``), in the map's global frame (metres,
x east, y north). Plot with ``imshow(values, origin="lower", extent=grid.extent)``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

DEFAULT_BINS = 100


@dataclass(frozen=True)
class Grid:
    """An ``n_y`` x ``n_x`` grid over ``[x_min, x_max] x [y_min, y_max]`` (metres, global frame)."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    n_x: int = DEFAULT_BINS
    n_y: int = DEFAULT_BINS

    def __post_init__(self) -> None:
        if not (np.isfinite([self.x_min, self.x_max, self.y_min, self.y_max]).all()):
            raise ValueError(f"Grid: extent must be finite, got {self.extent}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ValueError(f"Grid: expected x_min < x_max and y_min < y_max, got {self.extent}")
        if self.n_x < 1 or self.n_y < 1:
            raise ValueError(f"Grid: expected n_x, n_y >= 1, got {self.n_x}, {self.n_y}")

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres, the order ``imshow(extent=...)`` takes."""
        return (self.x_min, self.x_max, self.y_min, self.y_max)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) = (n_y, n_x)."""
        return (self.n_y, self.n_x)

    @property
    def cell_size(self) -> tuple[float, float]:
        """(x, y) cell size in metres."""
        return ((self.x_max - self.x_min) / self.n_x, (self.y_max - self.y_min) / self.n_y)

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells of points ``xy`` [M, 2] (metres, global): (row [M], col [M], inside [M] bool).

        A point on the north or east edge belongs to the last row / column; a
        point outside the extent (or NaN) has ``inside`` False and row = col = 0.
        """
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"Grid.cell_index: expected xy of shape [M, 2], got {xy.shape}")
        cell_x, cell_y = self.cell_size
        col = np.floor((xy[:, 0] - self.x_min) / cell_x)
        row = np.floor((xy[:, 1] - self.y_min) / cell_y)
        on_east = xy[:, 0] == self.x_max
        on_north = xy[:, 1] == self.y_max
        col = np.where(on_east, self.n_x - 1, col)
        row = np.where(on_north, self.n_y - 1, row)
        inside = (col >= 0) & (col < self.n_x) & (row >= 0) & (row < self.n_y)  # NaN compares False
        row = np.where(inside, row, 0).astype(np.int64)
        col = np.where(inside, col, 0).astype(np.int64)
        return row, col, inside

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre coordinates: x [n_x] of each column, y [n_y] of each row (metres)."""
        cell_x, cell_y = self.cell_size
        return (self.x_min + (np.arange(self.n_x) + 0.5) * cell_x,
                self.y_min + (np.arange(self.n_y) + 0.5) * cell_y)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "Grid":
        expected = {"x_min", "x_max", "y_min", "y_max", "n_x", "n_y"}
        missing = expected - set(data)
        if missing:
            raise ValueError(f"Grid.from_dict: missing fields {sorted(missing)}")
        return cls(float(data["x_min"]), float(data["x_max"]), float(data["y_min"]),
                   float(data["y_max"]), int(data["n_x"]), int(data["n_y"]))
