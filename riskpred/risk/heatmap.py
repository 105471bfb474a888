"""Location-risk heatmaps: closest moving-vehicle / VRU interaction per frame -> counts -> weights.

Input per map, flat over all annotated road users of all training samples:
``frame_id`` [M] (a sample id unique across the map's scenes), ``xy`` [M, 2]
raw global position (metres, x east, y north), ``role`` [M] (``ROLE_OTHER``,
``ROLE_MOVING_VEHICLE``, ``ROLE_VRU``). For every frame with at least one
moving vehicle and one VRU, the closest (vehicle, VRU) pair adds one count to
the grid bin of the interaction location (the VRU's position by default, the
pair's midpoint as an option). Counts become weights by a per-map min-max onto
[1, 10] (``normalize_counts``). The caller assigns roles from category and
attribute NAMES (a vehicle that is not stationary is "moving"; pedestrians and
riders of bicycles and motorcycles are VRUs), never from table positions.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Mapping

import numpy as np
from tqdm import tqdm

from riskpred.risk.grid import DEFAULT_BINS, Grid
from riskpred.runtime.notices import describe
from riskpred.runtime.paths import atomic_write

ROLE_OTHER = 0
ROLE_MOVING_VEHICLE = 1
ROLE_VRU = 2  # pedestrians, riders of bicycles and motorcycles

HEATMAP_SCHEMA_VERSION = 1


class InteractionLocation(str, Enum):
    """Where a (vehicle, VRU) interaction is counted."""

    VRU = "vru"  # the VRU's position (default, as the paper's generator)
    MIDPOINT = "midpoint"  # halfway between the vehicle and the VRU


@dataclass
class HeatmapConfig:
    n_bins: int = DEFAULT_BINS  # bins per axis (the paper: 100 x 100)
    location: InteractionLocation = InteractionLocation.VRU
    weight_low: float = 1.0  # weight of the least-visited bin
    weight_high: float = 10.0  # weight of the most-visited bin
    max_pairs_per_chunk: int = 4_000_000  # memory bound of the pair expansion


def normalize_counts(counts, low: float = 1.0, high: float = 10.0) -> np.ndarray:
    """Min-max map ``counts`` (any shape, one map) onto [low, high]; float64, same shape.

    ``low + (c - min) / (max - min) * (high - low)``. When every value is equal
    (no contrast, e.g. an all-zero map) every bin gets ``low``: no location is
    riskier than another, so nothing is up-weighted. An empty array returns an
    empty array.
    """
    values = np.asarray(counts, dtype=np.float64)
    if not low <= high:
        raise ValueError(f"normalize_counts: expected low <= high, got low={low}, high={high}")
    if values.size == 0:
        return values.copy()
    if not np.isfinite(values).all():
        raise ValueError("normalize_counts: counts must be finite (found NaN or inf)")
    c_min, c_max = values.min(), values.max()
    if c_max == c_min:
        return np.full(values.shape, float(low))
    return low + (values - c_min) / (c_max - c_min) * (high - low)


@dataclass
class Interactions:
    """The closest (moving vehicle, VRU) pair of each frame that has both, P frames."""

    frame_id: np.ndarray  # [P] int64, ascending
    vehicle_index: np.ndarray  # [P] row of the vehicle in the input arrays
    vru_index: np.ndarray  # [P] row of the VRU in the input arrays
    distance: np.ndarray  # [P] metres


def _exclusive_cumsum(counts: np.ndarray) -> np.ndarray:
    out = np.zeros(counts.shape[0], dtype=np.int64)
    np.cumsum(counts[:-1], out=out[1:])
    return out


def _check_inputs(frame_id, xy, role) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    frame_id = np.asarray(frame_id)
    xy = np.asarray(xy, dtype=np.float64)
    role = np.asarray(role)
    if frame_id.ndim != 1 or not np.issubdtype(frame_id.dtype, np.integer):
        raise ValueError(f"heatmap input: frame_id must be a 1-D integer array, got {frame_id.dtype} {frame_id.shape}")
    m = frame_id.shape[0]
    if xy.shape != (m, 2):
        raise ValueError(f"heatmap input: xy must have shape [{m}, 2] like frame_id, got {xy.shape}")
    if role.shape != (m,):
        raise ValueError(f"heatmap input: role must have shape [{m}], got {role.shape}")
    if not np.isin(role, (ROLE_OTHER, ROLE_MOVING_VEHICLE, ROLE_VRU)).all():
        raise ValueError("heatmap input: role values must be 0 (other), 1 (moving vehicle) or 2 (VRU)")
    relevant = role != ROLE_OTHER
    if not np.isfinite(xy[relevant]).all():
        raise ValueError("heatmap input: xy of moving vehicles and VRUs must be finite")
    return frame_id.astype(np.int64), xy, role


def closest_interactions(frame_id, xy, role, max_pairs_per_chunk: int = 4_000_000,
                         progress: bool = False) -> Interactions:
    """Per frame, the closest (moving vehicle, VRU) pair, vectorized over all pairs.

    Pairs are expanded with ``np.repeat`` frame by frame group (chunks of at
    most ``max_pairs_per_chunk`` pairs; a frame is never split) and reduced with
    ``np.minimum.reduceat``. Ties go to the first vehicle, then the first VRU,
    in input order.
    """
    frame_id, xy, role = _check_inputs(frame_id, xy, role)
    veh = np.flatnonzero(role == ROLE_MOVING_VEHICLE)
    vru = np.flatnonzero(role == ROLE_VRU)
    veh = veh[np.argsort(frame_id[veh], kind="stable")]
    vru = vru[np.argsort(frame_id[vru], kind="stable")]
    frames_v, start_v, count_v = np.unique(frame_id[veh], return_index=True, return_counts=True)
    frames_u, start_u, count_u = np.unique(frame_id[vru], return_index=True, return_counts=True)
    frames, iv, iu = np.intersect1d(frames_v, frames_u, assume_unique=True, return_indices=True)
    nv, sv = count_v[iv].astype(np.int64), start_v[iv].astype(np.int64)  # [F]
    nu, su = count_u[iu].astype(np.int64), start_u[iu].astype(np.int64)  # [F]
    n_pairs = nv * nu  # [F]
    empty = np.zeros(0, dtype=np.int64)
    if frames.size == 0:
        return Interactions(empty, empty, empty, np.zeros(0))

    chunk_of_frame = (np.cumsum(n_pairs) - 1) // max(int(max_pairs_per_chunk), 1)  # [F], non-decreasing
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(chunk_of_frame)) + 1, [frames.size]])
    veh_rows_out, vru_rows_out, d2_out = [], [], []
    for lo, hi in tqdm(list(zip(bounds[:-1], bounds[1:])), desc="closest pairs", disable=not progress):
        c_nv, c_nu, c_sv, c_su, c_np = nv[lo:hi], nu[lo:hi], sv[lo:hi], su[lo:hi], n_pairs[lo:hi]
        # one row per vehicle of the chunk's frames
        veh_rows = np.repeat(c_sv, c_nv) + np.arange(c_nv.sum()) - np.repeat(_exclusive_cumsum(c_nv), c_nv)
        nu_per_veh = np.repeat(c_nu, c_nv)
        # one row per (vehicle, VRU) pair, grouped by frame
        pair_veh = np.repeat(veh_rows, nu_per_veh)
        offset = np.arange(nu_per_veh.sum()) - np.repeat(_exclusive_cumsum(nu_per_veh), nu_per_veh)
        pair_vru = np.repeat(np.repeat(c_su, c_nv), nu_per_veh) + offset
        d2 = np.sum((xy[veh[pair_veh]] - xy[vru[pair_vru]]) ** 2, axis=1)  # [P_chunk]
        frame_start = _exclusive_cumsum(c_np)
        d2_min = np.minimum.reduceat(d2, frame_start)  # [F_chunk]
        hits = np.flatnonzero(d2 == np.repeat(d2_min, c_np))
        hit_frame = np.repeat(np.arange(hi - lo), c_np)[hits]
        first = hits[np.unique(hit_frame, return_index=True)[1]]  # [F_chunk], first minimum per frame
        veh_rows_out.append(veh[pair_veh[first]])
        vru_rows_out.append(vru[pair_vru[first]])
        d2_out.append(d2_min)
    return Interactions(frames, np.concatenate(veh_rows_out), np.concatenate(vru_rows_out),
                        np.sqrt(np.concatenate(d2_out)))


def interaction_points(interactions: Interactions, xy, location: InteractionLocation) -> np.ndarray:
    """Where each interaction is counted: [P, 2] metres, global frame."""
    xy = np.asarray(xy, dtype=np.float64)
    location = InteractionLocation(location)
    if location is InteractionLocation.VRU:
        return xy[interactions.vru_index]
    return 0.5 * (xy[interactions.vru_index] + xy[interactions.vehicle_index])


def count_on_grid(points, grid: Grid) -> tuple[np.ndarray, int]:
    """Histogram of ``points`` [P, 2] on ``grid``: (counts [n_y, n_x] int64, number outside)."""
    row, col, inside = grid.cell_index(points)
    flat = row[inside] * grid.n_x + col[inside]
    counts = np.bincount(flat, minlength=grid.n_x * grid.n_y).reshape(grid.n_y, grid.n_x)
    return counts, int((~inside).sum())


@dataclass
class RiskHeatmap:
    """One map's counts and weights, clean layout (``[row = y from south, col = x from west]``)."""

    map_name: str
    grid: Grid
    counts: np.ndarray  # [n_y, n_x] interaction counts
    weights: np.ndarray  # [n_y, n_x] in [weight_low, weight_high]
    location: str = InteractionLocation.VRU.value
    meta: dict = field(default_factory=dict)  # provenance: n_frames, n_interactions, n_outside, source

    def __post_init__(self) -> None:
        self.counts = np.asarray(self.counts)
        self.weights = np.asarray(self.weights, dtype=np.float64)
        if self.counts.shape != self.grid.shape or self.weights.shape != self.grid.shape:
            raise ValueError(f"RiskHeatmap {self.map_name}: counts {self.counts.shape} and weights "
                             f"{self.weights.shape} must both have the grid's shape {self.grid.shape}")

    def weight_at(self, xy, outside: float = 1.0) -> np.ndarray:
        """Weights [M] at positions ``xy`` [M, 2] (metres, global); ``outside`` off the grid."""
        row, col, inside = self.grid.cell_index(xy)
        return np.where(inside, self.weights[row, col], outside)


def build_heatmap(map_name: str, frame_id, xy, role, extent: tuple[float, float, float, float],
                  config: HeatmapConfig | None = None, progress: bool = False) -> RiskHeatmap:
    """The heatmap of one map from its training annotations; ``extent`` = (x_min, x_max, y_min, y_max)."""
    config = config or HeatmapConfig()
    grid = Grid(*map(float, extent), n_x=config.n_bins, n_y=config.n_bins)
    inter = closest_interactions(frame_id, xy, role, config.max_pairs_per_chunk, progress=progress)
    counts, n_outside = count_on_grid(interaction_points(inter, xy, config.location), grid)
    weights = normalize_counts(counts, config.weight_low, config.weight_high)
    meta = {"n_frames": int(np.unique(np.asarray(frame_id)).size), "n_interactions": int(inter.frame_id.size),
            "n_outside": n_outside, "source": "riskpred"}
    return RiskHeatmap(map_name, grid, counts, weights, InteractionLocation(config.location).value, meta)


def save_heatmaps(heatmaps: Mapping[str, RiskHeatmap], path: str | Path) -> Path:
    """Write heatmaps (keyed by map name) with their grids to one ``.npz``, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = sorted(heatmaps)
    header = {"schema_version": HEATMAP_SCHEMA_VERSION, "maps": [
        {"map_name": n, "grid": heatmaps[n].grid.to_dict(), "location": heatmaps[n].location,
         "meta": heatmaps[n].meta} for n in names]}
    arrays = {"header": np.array(json.dumps(header))}
    for i, name in enumerate(names):
        arrays[f"counts_{i}"] = heatmaps[name].counts
        arrays[f"weights_{i}"] = heatmaps[name].weights
    return atomic_write(path, lambda handle: np.savez(handle, **arrays))


def load_heatmaps(path: str | Path) -> dict[str, RiskHeatmap]:
    """Read heatmaps written by ``save_heatmaps``: map name -> RiskHeatmap."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"heatmap file not found: {path}")
    try:  # a truncated or bit-flipped file fails here, in the zip reader
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
    except Exception as error:
        raise ValueError(f"{path}: not a readable heatmap npz ({describe(error)})") from None
    if "header" not in data:
        raise ValueError(f"{path}: not a riskpred heatmap file (no header)")
    header = json.loads(str(data["header"]))
    if header.get("schema_version") != HEATMAP_SCHEMA_VERSION:
        raise ValueError(f"{path}: heatmap schema_version {header.get('schema_version')}, "
                         f"expected {HEATMAP_SCHEMA_VERSION}")
    return {m["map_name"]: RiskHeatmap(m["map_name"], Grid.from_dict(m["grid"]), data[f"counts_{i}"],
                                       data[f"weights_{i}"], m["location"], m["meta"])
            for i, m in enumerate(header["maps"])}
