"""Scene arrays: one scene's agents x time states, raw positions, metadata, map
rasters and the flat road-user table used by the risk heatmap; npz save/load.

Frames: ``state`` and ``map_*`` are in the scene frame = global frame minus
``origin`` (metres); ``pos_raw`` and ``risk_xy`` are in the global frame.
Absent (agent, frame) cells of ``state``/``pos_raw`` are NaN.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Optional

import numpy as np

from riskpred.runtime.notices import describe
from riskpred.runtime.paths import atomic_write

# 2: 0/255 map rasters stored as packed bits, ``<field>_bits`` + ``<field>_shape``;
# 3: a frozen vehicle's last_frame may lie past the scene's last frame;
# 4: agents in the original's order (nuscenes.original_row_order)
SCHEMA_VERSION = 4

# risk_role values
ROLE_OTHER, ROLE_MOVING_VEHICLE, ROLE_VRU = 0, 1, 2


@dataclass
class SceneArrays:
    name: str
    map_name: str  # nuScenes log location; "" without a map
    dt: float  # s
    origin: np.ndarray  # [2] global position of the scene frame's origin (m)
    agent_id: np.ndarray  # [A] str (instance token, "ego", or track id)
    agent_type: np.ndarray  # [A] int8, riskpred.data.config.NODE_TYPE_IDS
    is_robot: np.ndarray  # [A] bool
    first_frame: np.ndarray  # [A] int, inclusive
    last_frame: np.ndarray  # [A] int, inclusive
    stationary: np.ndarray  # [A] bool: vehicle frozen by the stationary rule
    curvature: np.ndarray  # [A] path length / chord - 1 of the smoothed track (0 if none)
    track_length: np.ndarray  # [A] m, path length of the smoothed track
    size: np.ndarray  # [A, 3] length, width, height (m)
    state: np.ndarray  # [A, T, 8] float32 scene frame; PEDESTRIAN rows use dims 0..5
    pos_raw: np.ndarray  # [A, T, 2] float64 global, unsmoothed
    risk_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # [M]
    risk_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # [M, 2] global, raw
    risk_role: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))  # [M]
    map_resolution: float = 0.0  # px per metre
    map_vehicle: Optional[np.ndarray] = None  # [3, X, Y] uint8 0/255, x index first
    map_pedestrian: Optional[np.ndarray] = None  # [3, X, Y] uint8

    @property
    def num_frames(self) -> int:
        return int(self.state.shape[1])

    @property
    def record_frames(self) -> int:
        """Key frames the scene's records span: the scene arrays' and the risk rows', which
        keep every key frame (``DataConfig.last_keyframe``)."""
        return max(self.num_frames, int(self.risk_frame.max(initial=-1)) + 1)

    @property
    def num_agents(self) -> int:
        return int(self.state.shape[0])

    def map_for(self, node_type: str) -> Optional[np.ndarray]:
        return {"VEHICLE": self.map_vehicle, "PEDESTRIAN": self.map_pedestrian}[node_type]


_SCALARS = ("name", "map_name", "dt", "map_resolution")
_OPTIONAL = ("map_vehicle", "map_pedestrian")


def save_scene(scene: SceneArrays, path: str | os.PathLike, pack_maps: bool = True) -> None:
    """Write ``scene`` as a compressed npz (no pickles), atomically (temp file, then rename).

    A map raster whose values are all 0 or 255 (every raster the nuScenes
    path makes: devkit masks times 255) is stored as its packed bits when
    ``pack_maps``: one bit per pixel instead of one byte, which decodes
    faster than the zlib-compressed bytes (``bench/bench_scene_cache.py``
    times both) and unpacks to the same array. Any other raster is stored as
    it is."""
    path = Path(path)
    arrays = {"schema_version": np.array(SCHEMA_VERSION)}
    for f in fields(scene):
        value = getattr(scene, f.name)
        if f.name in _SCALARS:
            arrays[f.name] = np.array(value)
        elif f.name in _OPTIONAL and value is not None and pack_maps and _is_binary_raster(value):
            arrays[f"{f.name}_bits"] = np.packbits(value != 0, axis=None)
            arrays[f"{f.name}_shape"] = np.array(value.shape, np.int64)
        elif value is not None:
            arrays[f.name] = np.asarray(value)
    if arrays["agent_id"].dtype == object:
        arrays["agent_id"] = arrays["agent_id"].astype(str)
    atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))  # map rasters shrink ~50x


def _is_binary_raster(raster: np.ndarray) -> bool:
    """Whether ``raster`` is uint8 with every value 0 or 255 (lossless as bits)."""
    return raster.dtype == np.uint8 and not np.any((raster != 0) & (raster != 255))


def _unpack_raster(bits: np.ndarray, shape: np.ndarray, what: str) -> np.ndarray:
    """The uint8 0/255 raster of ``shape`` whose pixels ``save_scene`` packed into ``bits``."""
    shape = tuple(int(n) for n in shape)
    pixels = int(np.prod(shape))
    if bits.dtype != np.uint8 or bits.size != -(-pixels // 8):  # unpackbits would pad a short array with zeros
        raise ValueError(f"{what}: {bits.size} packed {bits.dtype} values for a {shape} raster; "
                         f"expected {-(-pixels // 8)} uint8")
    raster = np.unpackbits(bits, count=pixels).reshape(shape)
    raster *= 255
    return raster


def load_scene(path: str | os.PathLike) -> SceneArrays:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scene file not found")
    try:  # a truncated or bit-flipped file fails here, in the zip reader or in decompression
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}
    except Exception as error:
        raise ValueError(f"{path}: not a readable scene npz ({describe(error)})") from None
    version = int(data["schema_version"]) if "schema_version" in data else -1
    if version != SCHEMA_VERSION:
        raise ValueError(f"{path}: scene schema version {version}, expected {SCHEMA_VERSION}; re-run preprocess")
    kwargs = {}
    for name in _OPTIONAL:
        if f"{name}_bits" in data:
            if f"{name}_shape" not in data:
                raise ValueError(f"{path}: field {name + '_shape'!r} missing (the shape of the packed {name!r})")
            data[name] = _unpack_raster(data.pop(f"{name}_bits"), data.pop(f"{name}_shape"), f"{path}: {name}")
    for f in fields(SceneArrays):
        if f.name not in data:
            if f.name in _OPTIONAL:
                continue
            raise ValueError(f"{path}: field {f.name!r} missing")
        value = data[f.name]
        if f.name in ("name", "map_name"):
            value = str(value)
        elif f.name in ("dt", "map_resolution"):
            value = float(value)
        kwargs[f.name] = value
    return SceneArrays(**kwargs)


def contiguous_tracks(codes: np.ndarray, frame: np.ndarray, num_agents: int, num_frames: int,
                      counts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First and last frame [A] of each agent's observations (``codes`` [M]
    agent index, ``frame`` [M]) and which agents to keep [A]: at least two
    observations and no gap (Trajectron++'s rule). The drops are added to
    ``counts`` (a Counter) under ``agent_fewer_than_2_annotations`` and
    ``agent_gap_in_frames``."""
    n_obs = np.bincount(codes, minlength=num_agents)
    first = np.full(num_agents, num_frames, np.int64)
    last = np.full(num_agents, -1, np.int64)
    np.minimum.at(first, codes, frame)
    np.maximum.at(last, codes, frame)
    too_short = n_obs < 2
    gap = ~too_short & (last - first + 1 != n_obs)
    counts["agent_fewer_than_2_annotations"] += int(too_short.sum())
    counts["agent_gap_in_frames"] += int(gap.sum())
    return first, last, ~(too_short | gap)


def kept_observations(codes: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Which observations [M] (``codes``: agent index of each) belong to a
    kept agent (``keep`` [A], from ``contiguous_tracks``), the index of each
    such observation's agent among the kept ones [M'], in their order, and
    how many agents are kept."""
    rows = keep[codes]
    return rows, (np.cumsum(keep) - 1)[codes[rows]], int(keep.sum())


def on_frame_grid(agent: np.ndarray, frame: np.ndarray, values: np.ndarray, num_agents: int,
                  num_frames: int) -> np.ndarray:
    """``values`` [M', ...] of observations at (``agent``, ``frame``) [M'] laid
    out as [num_agents, num_frames, ...] float64, NaN where an agent has no
    observation."""
    grid = np.full((num_agents, num_frames, *values.shape[1:]), np.nan)
    grid[agent, frame] = values
    return grid
