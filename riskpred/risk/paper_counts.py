"""Import of the paper's released nuScenes location-risk counts.

Files (``<shared data>/nuscenes_risk_heatmaps``): ``hist<map>_v1.0-trainval.csv``
(10,000 lines, one count per bin) and ``grid_info_all.csv`` (one column per
map, named in its header; rows x_min, x_max, y_min, y_max, x_cell_size,
y_cell_size in metres). Their generator wrote the count of bin
(x_index, y_index) to line k with ``k + 1 = 100 * (100 - y_index) + x_index``,
so line k holds ``x_index = (k + 1) mod 100`` and
``y_index = 100 - floor((k + 1) / 100)``: rows north to south and off by one.
This module reproduces exactly that placement into the clean layout
(``[row = y from south, col = x from west]``): lines 0-98 decode to
y_index = 100, outside the grid, and are dropped (their count is reported;
it is 0 in the released files), and the cells (y_index 0, x_index 1-99) that no
line reaches stay 0 (the generator lost them). Grids are always looked up by
map NAME, never by column position.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskpred.risk.grid import Grid
from riskpred.risk.heatmap import RiskHeatmap, normalize_counts
from riskpred.runtime import paths

PAPER_MAPS = ("boston-seaport", "singapore-onenorth", "singapore-queenstown", "singapore-hollandvillage")
PAPER_BINS = 100
GRID_INFO_FILE = "grid_info_all.csv"
GRID_INFO_ROWS = ("x_min", "x_max", "y_min", "y_max", "x_cell_size", "y_cell_size")
SUMMARY_THRESHOLDS = (3.25, 7.75)


def default_paper_dir() -> Path:
    """``<shared data>/nuscenes_risk_heatmaps`` (see ``riskpred.runtime.paths.shared_data``)."""
    return paths.shared_data() / "nuscenes_risk_heatmaps"


def counts_file(directory: str | Path, map_name: str) -> Path:
    return Path(directory) / f"hist{map_name}_v1.0-trainval.csv"


def read_grid_info(directory: str | Path) -> dict[str, Grid]:
    """Map name -> Grid from ``grid_info_all.csv``, by the header's names."""
    path = Path(directory) / GRID_INFO_FILE
    if not path.is_file():
        raise FileNotFoundError(f"paper grid info not found: {path}")
    table = pd.read_csv(path)
    if len(table) != len(GRID_INFO_ROWS):
        raise ValueError(f"{path}: expected {len(GRID_INFO_ROWS)} rows {GRID_INFO_ROWS}, got {len(table)}")
    grids = {}
    for name in table.columns:
        x_min, x_max, y_min, y_max, cell_x, cell_y = table[name].to_numpy(dtype=np.float64)
        grid = Grid(x_min, x_max, y_min, y_max, PAPER_BINS, PAPER_BINS)
        if not np.allclose(grid.cell_size, (cell_x, cell_y), rtol=1e-9):
            raise ValueError(f"{path}: column {name}: cell sizes {(cell_x, cell_y)} do not equal extent / {PAPER_BINS}")
        grids[name.strip()] = grid
    return grids


def paper_line_cells(n_lines: int = PAPER_BINS * PAPER_BINS) -> tuple[np.ndarray, np.ndarray]:
    """(x_index [L], y_index [L]) that the generator's numbering gives line k = 0 .. L-1."""
    k1 = np.arange(n_lines) + 1
    return k1 % PAPER_BINS, PAPER_BINS - k1 // PAPER_BINS


def read_paper_lines(directory: str | Path, map_name: str) -> np.ndarray:
    """The raw released counts of one map, [10000] in file order."""
    path = counts_file(directory, map_name)
    if not path.is_file():
        raise FileNotFoundError(f"paper counts not found for map {map_name!r}: {path}")
    lines = np.loadtxt(path, dtype=np.float64, ndmin=1)
    if lines.shape != (PAPER_BINS * PAPER_BINS,):
        raise ValueError(f"{path}: expected {PAPER_BINS * PAPER_BINS} lines, got {lines.shape[0]}")
    return lines


def place_paper_counts(lines: np.ndarray) -> tuple[np.ndarray, float]:
    """Lines [10000] -> (counts [100, 100] clean layout, total count dropped off the grid)."""
    x_index, y_index = paper_line_cells(lines.shape[0])
    on_grid = (y_index >= 0) & (y_index < PAPER_BINS)
    counts = np.zeros((PAPER_BINS, PAPER_BINS), dtype=np.float64)
    counts[y_index[on_grid], x_index[on_grid]] = lines[on_grid]  # every on-grid cell appears once
    return counts, float(lines[~on_grid].sum())


def paper_heatmaps(directory: str | Path | None = None, maps: tuple[str, ...] = PAPER_MAPS,
                   low: float = 1.0, high: float = 10.0) -> dict[str, RiskHeatmap]:
    """The paper's four nuScenes heatmaps (map name -> RiskHeatmap), weights by ``normalize_counts``."""
    directory = Path(directory) if directory is not None else default_paper_dir()
    grids = read_grid_info(directory)
    out = {}
    for name in maps:
        if name not in grids:
            raise ValueError(f"{directory / GRID_INFO_FILE}: no column for map {name!r}; has {sorted(grids)}")
        counts, dropped = place_paper_counts(read_paper_lines(directory, name))
        out[name] = RiskHeatmap(name, grids[name], counts, normalize_counts(counts, low, high), "vru",
                                {"source": str(counts_file(directory, name)), "dropped_count": dropped,
                                 "placement": "paper generator: x=(k+1)%100, y=100-(k+1)//100"})
    return out


def top_bin_share(counts, fraction: float = 0.05) -> float:
    """Share of the total count held by the top ``fraction`` of non-empty bins
    (at least one bin); 0 for an empty heatmap."""
    values = np.sort(np.asarray(counts, dtype=np.float64).ravel())[::-1]
    values = values[values > 0]
    if values.size == 0:
        return 0.0
    top = max(1, int(np.ceil(fraction * values.size)))
    return float(values[:top].sum() / values.sum())


def summarize_heatmaps(heatmaps: dict[str, RiskHeatmap],
                       thresholds: tuple[float, ...] = SUMMARY_THRESHOLDS) -> pd.DataFrame:
    """One row per map: total count, non-empty bins, the share of all counts
    held by the top 5% of non-empty bins (how concentrated risk is), sum of
    weights, and bins with weight above each threshold."""
    rows = []
    for name in sorted(heatmaps):
        h = heatmaps[name]
        row = {"map_name": name, "total_count": float(h.counts.sum()),
               "nonempty_bins": int((h.counts > 0).sum()), "top5pct_share": top_bin_share(h.counts),
               "sum_weights": float(h.weights.sum())}
        row.update({f"bins_above_{t:g}": int((h.weights > t).sum()) for t in thresholds})
        rows.append(row)
    return pd.DataFrame(rows)
