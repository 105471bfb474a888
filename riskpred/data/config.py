"""Typed preprocessing and batching configuration (the data side of Trajectron++).

Units: metres, seconds, radians. State layout follows ``riskpred.data.batch``:
PEDESTRIAN [x, y, vx, vy, ax, ay], VEHICLE [..., heading, heading_rate].
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field

NODE_TYPE_IDS = {"PEDESTRIAN": 0, "VEHICLE": 1}
STATE_DIMS = {"PEDESTRIAN": 6, "VEHICLE": 8}
DERIVATIVE_MODES = ("central", "causal")


@dataclass(frozen=True)
class AttentionRadii:
    """Interaction radii (m) per unordered pair of node types."""

    pedestrian_pedestrian: float = 10.0
    pedestrian_vehicle: float = 20.0
    vehicle_vehicle: float = 30.0

    def radius(self, type_a: str, type_b: str) -> float:
        pair = frozenset((type_a, type_b))
        if pair == frozenset(("PEDESTRIAN",)):
            return self.pedestrian_pedestrian
        if pair == frozenset(("VEHICLE",)):
            return self.vehicle_vehicle
        if pair == frozenset(("PEDESTRIAN", "VEHICLE")):
            return self.pedestrian_vehicle
        raise ValueError(f"unknown node type pair {type_a!r}, {type_b!r}; expected PEDESTRIAN/VEHICLE")


@dataclass(frozen=True)
class Standardisation:
    """State std per node type (means are 0, as Trajectron++); order = state layout."""

    pedestrian: tuple[float, ...] = (1.0, 1.0, 2.0, 2.0, 1.0, 1.0)
    vehicle: tuple[float, ...] = (80.0, 80.0, 15.0, 15.0, 4.0, 4.0, math.pi, 1.0)

    def std(self, node_type: str) -> tuple[float, ...]:
        if node_type == "PEDESTRIAN":
            return self.pedestrian
        if node_type == "VEHICLE":
            return self.vehicle
        raise ValueError(f"unknown node type {node_type!r}; expected PEDESTRIAN or VEHICLE")


@dataclass(frozen=True)
class DataConfig:
    """Everything that changes the scene arrays or the batches built from them."""

    dt: float = 0.5  # s between frames
    node_types: tuple[str, ...] = ("PEDESTRIAN", "VEHICLE")
    max_history: int = 8  # H: history steps before the current one (H+1 rows)
    min_history: int = 1  # steps of history an example needs
    prediction_horizon: int = 6  # F: future steps
    attention: AttentionRadii = field(default_factory=AttentionRadii)
    standardisation: Standardisation = field(default_factory=Standardisation)
    derivative: str = "central"  # central (np.gradient, as published) | causal (backward differences)
    ekf_measurement_noise: float = 1.0  # std of every EKF measurement component
    stationary_path_length: float = 1.0  # m: smoothed tracks shorter than this are frozen
    # the original's process_data freezes such a vehicle for a scene's length of frames from its first
    # one, past its last annotation and the scene's end (an example and a neighbour to the end, its
    # last examples with a future past the end); False: over its own frames
    freeze_to_scene_end: bool = True
    # the original's process_data stops before each scene's last key frame (``while sample['next']``);
    # True keeps it (one frame more of examples per scene); the risk heatmaps see every key frame either way
    last_keyframe: bool = False
    heading_speed_threshold: float = 1.0  # m/s: heading vector is 0 below it
    scene_blacklist: tuple[int, ...] = (499, 515, 517)
    edge_addition_filter: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    edge_removal_filter: tuple[float, ...] = (1.0, 0.0)
    edge_connection_threshold: float = 1e-2  # edge values above it make a neighbour
    # The original's environment numbers its node types 1, 2, ... in this order, and its adjacency
    # cube holds the neighbour's number, not 1: nuScenes's PEDESTRIAN neighbours (2) reach the full
    # edge value after two steps of the addition filter (0.5, 1) where VEHICLE ones take four.
    edge_type_order: tuple[str, ...] = ("VEHICLE", "PEDESTRIAN")
    map_resolution: float = 3.0  # px per metre
    map_margin: float = 50.0  # m added around the scene's box
    map_node_types: tuple[str, ...] = ("VEHICLE",)  # types that get a map patch
    map_patch: tuple[int, int, int, int] = (50, 10, 50, 90)  # px [-lateral, -behind, +lateral, +ahead]
    augment_step_deg: float = 15.0  # rotation augmentation in multiples of this
    # False as the original: its augmented scene keeps the unaugmented scene graph, so neighbours'
    # histories enter unrotated, relative to the rotated example; True turns the whole neighbourhood
    rotate_neighbours: bool = False
    include_robot: bool = True  # the ego is an example too (Trajectron++ with incl_robot_node False)
    curvature_high: float = 0.2  # node frequency multiplier thresholds (path/chord - 1)
    curvature_medium: float = 0.1

    def __post_init__(self) -> None:
        if self.derivative not in DERIVATIVE_MODES:
            raise ValueError(f"DataConfig.derivative = {self.derivative!r}; expected one of {DERIVATIVE_MODES}")
        for node_type in self.node_types:
            if node_type not in NODE_TYPE_IDS:
                raise ValueError(f"DataConfig.node_types has {node_type!r}; expected PEDESTRIAN/VEHICLE")
        missing = sorted(set(self.node_types) - set(self.edge_type_order))
        if missing:
            raise ValueError(f"DataConfig.edge_type_order = {self.edge_type_order!r} lacks {missing}; expected "
                             "every node type")

    def adjacency_value(self, node_type: str) -> float:
        """What a neighbour of ``node_type`` puts in the original's adjacency cube."""
        return float(self.edge_type_order.index(node_type) + 1)

    def radius(self, type_a: str, type_b: str) -> float:
        return self.attention.radius(type_a, type_b)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "DataConfig":
        data = dict(data)
        data["attention"] = AttentionRadii(**data.get("attention", {}))
        data["standardisation"] = Standardisation(
            **{k: tuple(v) for k, v in data.get("standardisation", {}).items()})
        for key in ("node_types", "scene_blacklist", "edge_addition_filter", "edge_removal_filter",
                    "edge_type_order", "map_node_types", "map_patch"):
            if key in data:
                data[key] = tuple(data[key])
        return cls(**data)

    def preprocessing_hash(self) -> str:
        """Hash of the fields that change the stored scene arrays (cache key)."""
        keys = ("dt", "node_types", "derivative", "ekf_measurement_noise", "stationary_path_length",
                "freeze_to_scene_end", "last_keyframe", "heading_speed_threshold", "scene_blacklist",
                "map_resolution", "map_margin")
        payload = json.dumps({k: getattr(self, k) for k in keys}, sort_keys=True, default=list)
        return hashlib.sha256(payload.encode()).hexdigest()[:16]


def nuscenes_config(**overrides) -> DataConfig:
    """nuScenes keyframes at 2 Hz, Trajectron++ int_ee_me settings."""
    return dataclasses.replace(DataConfig(), **overrides)


def eth_ucy_config(**overrides) -> DataConfig:
    """ETH/UCY at 2.5 Hz, pedestrians only, attention radius 3 m, no maps,
    history 7 (8 points), horizon 12 (Trajectron++ attention_radius_3 models)."""
    base = DataConfig(
        dt=0.4, node_types=("PEDESTRIAN",), max_history=7, prediction_horizon=12,
        attention=AttentionRadii(pedestrian_pedestrian=3.0), scene_blacklist=(), edge_type_order=("PEDESTRIAN",),
        map_node_types=(), include_robot=False)
    return dataclasses.replace(base, **overrides)
