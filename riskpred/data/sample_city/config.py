"""Typed configuration of the embedded SUMO sample city.

Distances in metres, speeds in m/s, times in seconds, demand in agents per
simulated hour. A location is one SUMO network (one map, one map-expansion
file); every ego vehicle driving in it is one log.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

KEYFRAME_HZ = 2  # nuScenes key frames; PredictHelper assumes 2 Hz
LAYOUTS = ("grid", "arterial")


@dataclass(frozen=True)
class Hotspot:
    """A pedestrian attractor (station, shops, school) at junction (col, row)."""

    col: int
    row: int
    weight: float  # relative share of the hotspot pedestrian demand


@dataclass(frozen=True)
class LocationConfig:
    """One simulated town: street layout, speeds and demand.

    ``grid``: cols x rows junctions, ``spacing_x_m`` / ``spacing_y_m`` apart,
    the row ``main_row`` is a multi-lane avenue. ``arterial``: ``cols``
    junctions on an east-west corridor (row 1 of 3 rows), side streets of
    length ``spacing_y_m`` to the north and south of each junction.
    """

    name: str
    layout: str
    cols: int
    rows: int
    spacing_x_m: float
    spacing_y_m: float
    street_speed_mps: float
    main_speed_mps: float
    main_lanes: int  # lanes per direction on the avenue / corridor
    main_row: int  # row index of the avenue / corridor
    signalised: tuple[tuple[int, int], ...]  # junctions (col, row) with traffic lights
    hotspots: tuple[Hotspot, ...]
    vehicles_per_hour: float
    pedestrians_per_hour: float
    background_ped_share: float  # share of pedestrians walking between random edges
    bicycle_share: float  # of the moving-vehicle demand
    truck_share: float
    bus_share: float
    parked_occupancy: float  # share of parking-lane slots holding a parked car
    parking_on_main: bool  # whether the avenue / corridor has parking lanes
    through_share: float = 0.0  # share of vehicle trips from one corridor end to the other
    trip_via_edges: int = 2  # random intermediate edges per vehicle trip (longer, circulating trips)
    wait_share: float = 0.8  # of hotspot walkers, those who first wait at the hotspot's kerb (bus stop)
    logs: int = 8  # ego drives (recordings) in this town
    ego_hotspot_share: float = 0.5  # of an ego's via-edges, those at a hotspot junction (the rest: any street)
    # the ego's halt at a hotspot (s; shorter than a scene, so every scene has driving; 0: none)
    ego_stop_s: float = 15.0


def downtown() -> LocationConfig:
    """A 7 x 7 downtown grid of 160 x 150 m blocks: 40 km/h streets, one 2-lane 45 km/h
    avenue, five signals. Pedestrians cross at seven busy junctions of different pull (a
    station on the avenue the busiest; four of them unsignalised, with zebra crossings) and
    walk between any two streets besides; the egos drive all over town, mostly past them.
    The town is about 1 km across, so a bin of the 100 x 100 risk grid (about 10 m) holds a
    kerb and the lane beside it, as the paper's nuScenes bins (15-28 m) do."""
    return LocationConfig(
        name="sumo-downtown", layout="grid", cols=7, rows=7,
        spacing_x_m=160.0, spacing_y_m=150.0,
        street_speed_mps=11.11, main_speed_mps=12.5, main_lanes=2, main_row=3,
        signalised=((1, 3), (3, 3), (5, 3), (1, 1), (5, 5)),
        hotspots=(Hotspot(1, 3, 2.5), Hotspot(5, 5, 1.5), Hotspot(3, 5, 1.5), Hotspot(2, 4, 1.5),
                  Hotspot(1, 1, 1.0), Hotspot(5, 1, 1.0), Hotspot(4, 2, 1.0)),
        vehicles_per_hour=1600.0, pedestrians_per_hour=3600.0,
        background_ped_share=0.35, bicycle_share=0.006, truck_share=0.06, bus_share=0.03,
        parked_occupancy=0.02, parking_on_main=False, trip_via_edges=1, wait_share=0.0, logs=28,
        ego_hotspot_share=0.7, ego_stop_s=0.0,
    )


def arterial() -> LocationConfig:
    """A 1 km, 55 km/h corridor (2 lanes each way, sidewalks), three signals and one
    unsignalised zebra crossing at (4, 1), dead-end 250 m, 40 km/h side streets with parking.
    Pedestrians cross at four corridor junctions (a bus stop at (3, 1) the busiest) and walk
    between any two streets besides. At (2, 1), which no hotspot pulls pedestrians to, the
    corridor keeps priority without a signal, so its vehicles stop mostly where pedestrians
    cross: with a signal there too, stops away from pedestrians made braking nearly as common
    in the low-risk bins as near the crossings. The long side streets make
    the risk grid's bins about 10 x 5 m rather than 10 x 2 m."""
    return LocationConfig(
        name="sumo-arterial", layout="arterial", cols=7, rows=3,
        spacing_x_m=170.0, spacing_y_m=250.0,
        street_speed_mps=11.11, main_speed_mps=15.28, main_lanes=2, main_row=1,
        signalised=((1, 1), (3, 1), (5, 1)),
        hotspots=(Hotspot(3, 1, 3.0), Hotspot(4, 1, 2.0), Hotspot(1, 1, 1.5), Hotspot(5, 1, 1.0)),
        vehicles_per_hour=1000.0, pedestrians_per_hour=1800.0,
        background_ped_share=0.5, bicycle_share=0.005, truck_share=0.08, bus_share=0.03,
        parked_occupancy=0.06, parking_on_main=False, through_share=0.35, trip_via_edges=1,
        wait_share=0.0, logs=28, ego_hotspot_share=0.4, ego_stop_s=0.0,
    )


LOCATION_PRESETS = {"sumo-downtown": downtown, "sumo-arterial": arterial}


@dataclass(frozen=True)
class SampleCityConfig:
    """The whole build: which locations, how long, how many logs and scenes."""

    locations: tuple[str, ...] = ("sumo-downtown", "sumo-arterial")
    version: str = "v1.0-sumo"
    warmup_s: float = 120.0  # simulated time dropped before the first ego departs
    scene_duration_s: float = 20.0  # 40 key frames at 2 Hz
    scenes_per_log: int = 6
    ego_stagger_s: float = 15.0  # departure gap between consecutive egos
    step_length_s: float = 0.25  # SUMO integration step; fcd is written at 2 Hz
    # SUMO's --lanechange.duration: a lane change moves the vehicle sideways over this many
    # seconds, as a real one takes; SUMO's default, 0, jumps a lane width within one step, which no
    # real vehicle does (0.5-0.7 % of moving vehicles' 0.5 s steps then move over 1 m sideways)
    lane_change_duration_s: float = 3.0
    # std (m, per axis) of the noise added to the box centre of every annotation of a vehicle that
    # moves within the scene, as annotated boxes jitter; with SUMO's exact positions (0) a stopped
    # vehicle's future is exactly predictable, its training likelihood reaches the clip and gives
    # the latent no gradient
    annotation_noise_m: float = 0.02
    # the same for pedestrians that move within the scene: exact boxes let a model trained on them
    # predict a standing walker's future arbitrarily sharply, which no annotated data allows
    pedestrian_annotation_noise_m: float = 0.02
    annotation_radius_m: float = 50.0  # agents annotated within this distance of the ego
    moving_speed_mps: float = 0.5  # vehicle.moving above, vehicle.stopped below
    ped_moving_speed_mps: float = 0.2
    split_fractions: tuple[float, float, float] = (0.7, 0.1, 0.2)  # of each town's logs: train/val/test
    sumo_binary: str = "sumo"
    netconvert_binary: str = "netconvert"
    location_overrides: tuple[LocationConfig, ...] = field(default_factory=tuple)

    def location(self, name: str) -> LocationConfig:
        """The location's settings: an override of that name, else the preset."""
        for loc in self.location_overrides:
            if loc.name == name:
                return loc
        if name not in LOCATION_PRESETS:
            raise ValueError(
                f"SampleCityConfig.locations: unknown location {name!r}; expected one of "
                f"{sorted(LOCATION_PRESETS)} or a LocationConfig in location_overrides")
        return LOCATION_PRESETS[name]()

    @property
    def frames_per_scene(self) -> int:
        return int(round(self.scene_duration_s * KEYFRAME_HZ))

    def sim_end_s(self, loc: LocationConfig) -> float:
        """Simulated seconds: warm-up, the last ego's departure and its drive, plus slack."""
        drive = self.scenes_per_log * self.scene_duration_s + 30.0
        return self.warmup_s + (loc.logs - 1) * self.ego_stagger_s + drive

    def split_counts(self, n_logs: int) -> tuple[int, int, int]:
        """Logs of a town in train / val / test: val and test get at least one each
        when there are three or more logs, train gets the rest."""
        _, f_val, f_test = self.split_fractions
        n_val = max(1 if n_logs >= 3 else 0, int(round(f_val * n_logs)))
        n_test = max(1 if n_logs >= 3 else 0, int(round(f_test * n_logs)))
        return n_logs - n_val - n_test, n_val, n_test

    def validate(self) -> None:
        """Raise ValueError naming the field for any impossible setting."""
        positive = {
            "scene_duration_s": self.scene_duration_s, "scenes_per_log": self.scenes_per_log,
            "step_length_s": self.step_length_s,
            "annotation_radius_m": self.annotation_radius_m,
        }
        for key, value in positive.items():
            if not value > 0:
                raise ValueError(f"SampleCityConfig.{key}: expected a positive value, got {value!r}")
        for key in ("annotation_noise_m", "pedestrian_annotation_noise_m"):
            if getattr(self, key) < 0:
                raise ValueError(f"SampleCityConfig.{key}: expected >= 0 m, got {getattr(self, key)!r}")
        if self.lane_change_duration_s < 0:
            raise ValueError(f"SampleCityConfig.lane_change_duration_s: expected >= 0 s, "
                             f"got {self.lane_change_duration_s!r}")
        if self.warmup_s < 0 or self.ego_stagger_s < 0:
            raise ValueError("SampleCityConfig.warmup_s / ego_stagger_s: expected >= 0")
        if abs(self.scene_duration_s * KEYFRAME_HZ - self.frames_per_scene) > 1e-9:
            raise ValueError(f"SampleCityConfig.scene_duration_s: expected a multiple of "
                             f"{1 / KEYFRAME_HZ} s, got {self.scene_duration_s}")
        if abs((1 / KEYFRAME_HZ) / self.step_length_s - round((1 / KEYFRAME_HZ) / self.step_length_s)) > 1e-9:
            raise ValueError("SampleCityConfig.step_length_s: expected a divisor of 0.5 s")
        if not self.locations or len(set(self.locations)) != len(self.locations):
            raise ValueError("SampleCityConfig.locations: expected distinct location names")
        if abs(sum(self.split_fractions) - 1.0) > 1e-9 or min(self.split_fractions) < 0:
            raise ValueError(f"SampleCityConfig.split_fractions: expected non-negative shares summing "
                             f"to 1, got {self.split_fractions}")
        for name in self.locations:
            loc = self.location(name)
            if loc.layout not in LAYOUTS:
                raise ValueError(f"LocationConfig.layout of {name!r}: expected one of {LAYOUTS}, "
                                 f"got {loc.layout!r}")
            if loc.cols < 2 or loc.rows < 2:
                raise ValueError(f"LocationConfig cols/rows of {name!r}: expected >= 2")
            if loc.logs < 1:
                raise ValueError(f"LocationConfig.logs of {name!r}: expected >= 1, got {loc.logs}")
            if loc.vehicles_per_hour < 0 or loc.pedestrians_per_hour < 0:
                raise ValueError(f"LocationConfig demand of {name!r}: expected >= 0")

    def to_json(self) -> dict:
        """Plain JSON form (locations resolved, so a preset change changes the hash)."""
        data = dataclasses.asdict(self)
        data["resolved_locations"] = [dataclasses.asdict(self.location(n)) for n in self.locations]
        return data

    def config_hash(self) -> str:
        text = json.dumps(self.to_json(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
