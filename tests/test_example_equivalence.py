"""Training examples, tensor by tensor, against the original Trajectron++
(eccv2020) nuScenes preprocessing (experiments/nuScenes/process_data.py) and
its ``get_node_timestep_data`` / map-patch collate, on scenes of the embedded
sample city (train split).

Run: ``RISKPRED_ORIGINAL_TRAJECTRON=/path/to/patched/trajectron OMP_NUM_THREADS=1
pytest -m original_code -s tests/test_example_equivalence.py`` (``-s`` prints
the table of maximum differences). The original's ``experiments/nuScenes``
(process_data.py, kalman_filter.py) is looked up as the trajectron folder's
sibling; skips without them, without the built sample city
(``cache/sample_city``) or without the released nuScenes config
(``<shared data>/trajectron_weights/nuscenes/trajectron_int_ee_me.config.json``).
About a minute at one thread.

Scenes: the first ``PREFIX`` train scenes in split order (stationary
vehicles, curvy vehicles, pedestrians, the ego), whose node frequency
multipliers the original computes from zero as its process_data does, and
two sumo-arterial train scenes (many stationary and curvy vehicles), for
which the original's curvature counters are seeded with riskpred's counts of
the train scenes before them (processing the hundred before would take
minutes). Both codes: every VEHICLE and PEDESTRIAN example (scene, t, agent)
with >= 1 history and 6 future steps, the ego included (``incl_robot_node``
false, as released: the ego is an ordinary VEHICLE node). Hyperparameters:
the released int_ee_me config (state, pred_state, edge filters, max history
8, horizon 6, map_encoder patch size and heading_state_index);
standardisation and attention radii from process_data; each scene's
temporal scene graph precomputed as train.py does.

Compared per example: which examples exist, first_history_index and which
history rows are present, history x (positions, velocities, accelerations,
heading, heading rate) and x_st, future y and y_st, per edge type the
neighbours (which agents, their order, their standardised histories), the
edge values and their clamped sum, the map patch pixels; per scene the
keyframes, the origin (riskpred's ``origin`` against the original's x_min /
y_min), the rasters, each node's span, stationary freeze and frequency
multiplier; and the raw annotation headings. Tolerances: float32 rounding
(4 ulp of the quantity's magnitude; positions at the scene's magnitude).

Each code as it is. riskpred follows the original where its examples once
differed (each a DataConfig field or function named below, with the test that
fails without it); every example and tensor then agrees to float32 rounding,
rotated or not:

1. Last keyframe (``DataConfig.last_keyframe``, False): process_data.py's
   ``while sample['next']:`` never processes a scene's last sample
   (``test_scenes_keep_the_same_keyframes_and_origin``: frames, the origin
   round(min - 50 m), raster extents).
2. Yaw (``riskpred/data/nuscenes.py`` ``_yaw``): pyquaternion's
   ``yaw_pitch_roll[0]`` normalises the quaternion and uses ``2 (w z - x y)``,
   so due west ([0, 0, 0, -1]) is -pi, not +pi; the bicycle EKF does not wrap
   its heading innovation, so the sign changes smoothed tracks
   (``test_annotation_headings_are_pyquaternions_yaw``).
3. Stationary freeze (``DataConfig.freeze_to_scene_end``, True):
   ``x[0].repeat(max_timesteps + 1)`` keeps a vehicle whose smoothed path is
   shorter than 1 m for a scene's length of frames from its first one, past
   its last annotation and the scene's end
   (``test_stationary_vehicles_last_as_long_as_in_the_original``).
4. Edge values (``DataConfig.edge_type_order``): the original's adjacency
   cube holds the neighbour's ``NodeType.value`` (VEHICLE 1, PEDESTRIAN 2),
   so a pedestrian neighbour's edge ramps 0.5, 1 (``test_edge_values_match``).
5. Map patches (``riskpred/data/maps.py`` ``patch_stretch``): the original's
   ``warp_affine_crop`` normalises its grid for align_corners=True and
   samples with False: 0.2 % / 0.8 % stretched, half a pixel shifted
   (``test_map_patches_match``).
6. Augmentation (``DataConfig.rotate_neighbours``, False): ``augment`` hands
   the augmented scene the non-augmented scene's temporal scene graph, so
   neighbours' histories enter unrotated, relative to the rotated node
   (``test_augmented_neighbours_match``).

Neighbour order (``test_neighbour_order_matches``): the original orders its
nodes by ``pd.unique`` of rows sorted by frame with an unstable quicksort;
riskpred takes the same permutation (``riskpred/data/nuscenes.py``
``original_row_order``), so every neighbour slot holds the same node. The
model sums the neighbour encodings: any other order differs by rounding.

Patches to the original (the minimum to run it here, all in this file):

* process_data.py, pandas 2/3: ``data = data.append(data_point,
  ignore_index=True)`` (twice) -> ``data = pd.concat([data,
  data_point.to_frame().T], ignore_index=True)``; before the sort
  ``data = data.infer_objects()`` (pandas 0.25's append left float/int/bool
  columns, concat of object rows leaves object ones);
  ``heading = node_df['heading'].values`` -> ``.values.copy()`` (pandas 3's
  copy-on-write makes ``.values`` read-only; the Kalman loop writes it).
* process_data.py, ``data.sort_values('frame_id', inplace=True)`` ->
  ``data = data.iloc[np.argsort(data['frame_id'].to_numpy(dtype=object),
  kind='quicksort')]``: numpy's generic (object) introsort, the algorithm
  of the published pandas 0.25 / numpy 1.16 int64 quicksort; numpy 1.26's
  int64 quicksort dispatches to SIMD (AVX-512) kernels where the CPU has
  them, which order equal frames differently (938 of 975 positions on a
  test array here), so the pin keeps the node order independent of the CPU.
* Custom version and splits: ``process_scene`` is called per scene, in split
  order, instead of ``process_data``; its curvature counters (module
  globals) are reset before the first scene (seeded as said above for the
  arterial ones).
* nuscenes-devkit: the custom map names are appended to
  ``map_api.locations`` (as riskpred's ``load_map``), and
  ``NuScenesMapExplorer.get_map_mask`` is replaced by its own body minus the
  table of the four nuScenes maps' sizes (only read when ``patch_box`` is
  None; it raises for any other map name). ``NuScenesMap`` is opened once
  per location (process_scene opens it per scene).
* Data-only dependencies stubbed: ncls (unused), dill (unused), orjson
  (``dumps`` as json.dumps, the key of a memo).
"""
from __future__ import annotations

import json
import math
import os
import sys
import types
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch

from riskpred.runtime import paths

ORIGINAL = os.environ.get("RISKPRED_ORIGINAL_TRAJECTRON")
pytestmark = pytest.mark.original_code

VERSION = "v1.0-sumo"
PREFIX = 6  # the first train scenes in split order: counters from zero, as process_data
AUG_DEG = 30.0
EPS32 = 2.0 ** -23
ULPS = 4.0
# map pixels (0..1, at most 1 per pixel apart): a float32 heading moves a sample point of the patch
# (<= hypot(90, 50) px from the centre) by <= radius x 4 ulp(pi)
MAP_TOL = ULPS * EPS32 * math.pi * math.hypot(90, 50)
TYPES = ("VEHICLE", "PEDESTRIAN")
STD = {"VEHICLE": np.array([80, 80, 15, 15, 4, 4, math.pi, 1.0]), "PEDESTRIAN": np.array([1, 1, 2, 2, 1, 1.0])}
RADIUS = {("VEHICLE", "VEHICLE"): 30.0, ("VEHICLE", "PEDESTRIAN"): 20.0, ("PEDESTRIAN", "VEHICLE"): 20.0,
          ("PEDESTRIAN", "PEDESTRIAN"): 10.0}
COLUMNS = {"pos": slice(0, 2), "vel": slice(2, 4), "acc": slice(4, 6), "heading": slice(6, 7),
           "heading_rate": slice(7, 8)}

PATCHES = [
    ("            data = data.append(data_point, ignore_index=True)\n",
     "            data = pd.concat([data, data_point.to_frame().T], ignore_index=True)\n"),
    ("        data = data.append(data_point, ignore_index=True)\n",
     "        data = pd.concat([data, data_point.to_frame().T], ignore_index=True)\n"),
    ("    data.sort_values('frame_id', inplace=True)\n",
     "    data = data.infer_objects()\n"
     "    data = data.iloc[np.argsort(data['frame_id'].to_numpy(dtype=object), kind='quicksort')]\n"),
    ("        heading = node_df['heading'].values\n",
     "        heading = node_df['heading'].values.copy()\n"),
]


# ----------------------------------------------------------------------------- the original's code

def _experiment_dir() -> Path:
    return Path(ORIGINAL).parent / "experiments" / "nuScenes"


def _import_original():
    if not ORIGINAL or not (Path(ORIGINAL) / "model" / "dataset" / "preprocessing.py").is_file():
        pytest.skip("set RISKPRED_ORIGINAL_TRAJECTRON to the original's patched trajectron/ folder")
    if not (_experiment_dir() / "process_data.py").is_file() or not (_experiment_dir() / "kalman_filter.py").is_file():
        pytest.skip(f"the original's process_data.py / kalman_filter.py not found in {_experiment_dir()}")
    import torch.utils.data  # noqa: F401  (before the dill stub: torch probes for dill)

    for name in ("ncls", "orjson", "dill"):
        sys.modules.setdefault(name, types.ModuleType(name))
    if not hasattr(sys.modules["ncls"], "NCLS"):
        sys.modules["ncls"].NCLS = None
    if not hasattr(sys.modules["orjson"], "dumps"):  # Environment.get_standardize_params' memo key
        sys.modules["orjson"].dumps = lambda obj: json.dumps(obj).encode()
    for folder in (str(_experiment_dir()), str(ORIGINAL)):
        if folder not in sys.path:
            sys.path.insert(0, folder)
    from environment import GeometricMap
    from model.dataset.preprocessing import get_node_timestep_data

    return GeometricMap, get_node_timestep_data


def _process_data(extra=()):
    """process_data.py with PATCHES (+ ``extra``) applied, as a fresh module."""
    path = _experiment_dir() / "process_data.py"
    source = path.read_text()
    for old, new in list(PATCHES) + list(extra):
        assert source.count(old) == 1, f"{path}: patch target not found once: {old!r}"
        source = source.replace(old, new)
    module = types.ModuleType("process_data_patched")
    module.__file__ = str(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exec(compile(source, str(path), "exec"), module.__dict__)
    maps = {}
    opened = module.NuScenesMap

    def nuscenes_map(dataroot, map_name):  # once per location, not per scene
        if map_name not in maps:
            maps[map_name] = opened(dataroot=dataroot, map_name=map_name)
        return maps[map_name]

    module.NuScenesMap = nuscenes_map
    return module


def _patch_devkit(mp, locations):
    from nuscenes.map_expansion import map_api

    for location in locations:
        if location not in map_api.locations:
            map_api.locations.append(location)

    def get_map_mask(self, patch_box, patch_angle, layer_names=None, canvas_size=(100, 100)):
        """The devkit's body without its map-size table (used for patch_box None only)."""
        assert patch_box is not None and layer_names is not None and canvas_size is not None
        map_geom = self.get_map_geom(patch_box, patch_angle, layer_names)
        local_box = (0.0, 0.0, patch_box[2], patch_box[3])
        map_mask = self.map_geom_to_mask(map_geom, local_box, canvas_size)
        assert np.all(map_mask.shape[1:] == canvas_size)
        return map_mask

    mp.setattr(map_api.NuScenesMapExplorer, "get_map_mask", get_map_mask)


# ----------------------------------------------------------------------------- data of both sides

@dataclass
class Both:
    """The same scenes processed by both codes."""
    pdm: types.ModuleType
    env: object
    oscenes: list  # the original's Scene per name
    rscenes: list  # riskpred's SceneArrays per name
    offset: dict  # scene name -> original's (x_min, y_min) - riskpred's origin
    mults: dict  # scene name -> riskpred's multiplier per agent
    examples: dict = field(default_factory=dict)  # (node type, rotation) -> Comparison


@dataclass
class Comparison:
    only_original: list
    only_riskpred: list
    common: int
    ego_examples: int
    checks: "Checks"
    extension_neighbours: int = 0
    order_differs: int = 0
    order_first: object = None
    set_mismatch: list = field(default_factory=list)
    edge_pairs: dict = field(default_factory=dict)  # neighbour type -> [(original, riskpred)]
    maps: dict = field(default_factory=dict)  # name -> (max diff, examples over tol, examples, first)
    fingerprints: dict = field(default_factory=dict)  # example -> fingerprints of (riskpred's, original's) patch
    neighbour_nodes: int = 0  # neighbour Node objects the original used
    non_augmented_neighbour_nodes: int = 0  # of those, the non-augmented scene's (rotated examples)


class Checks:
    """Maximum absolute difference per tensor, the examples over tolerance and the first one."""

    def __init__(self):
        self.max, self.over, self.seen, self.first = defaultdict(float), defaultdict(int), defaultdict(int), {}

    def add(self, name, ours, theirs, tol, where):
        ours, theirs = np.asarray(ours, np.float64), np.asarray(theirs, np.float64)
        diff = np.abs(ours - theirs)
        self.seen[name] += 1
        if diff.size:
            self.max[name] = max(self.max[name], float(diff.max()))
        if diff.size and bool(np.any(diff > tol)):
            self.over[name] += 1
            if name not in self.first:
                self.first[name] = f"{where}\n    original: {_fmt(theirs)}\n    riskpred: {_fmt(ours)}"

    def table(self) -> str:
        return "\n".join(f"  {name:<40} max |diff| {self.max[name]:.3g}  over tol {self.over[name]}/{self.seen[name]}"
                         for name in sorted(self.seen))

    def failures(self, names=None) -> list[str]:
        return [f"{name}: max |diff| {self.max[name]:.3g}, {self.over[name]} of {self.seen[name]} examples over "
                f"float32 rounding; first: {self.first[name]}"
                for name in sorted(self.first) if names is None or any(name.startswith(n) for n in names)]


def _fmt(values: np.ndarray) -> str:
    text = np.array2string(values, precision=8, suppress_small=True, max_line_width=10 ** 6, threshold=10 ** 6)
    return " ".join(text.split())[:900]


def _tol(magnitude, std=1.0):
    return ULPS * EPS32 * np.maximum(np.abs(magnitude), 1.0) / std


@pytest.fixture(scope="module")
def ctx(shared_data):
    GeometricMap, get_node_timestep_data = _import_original()
    config_file = shared_data / "trajectron_weights" / "nuscenes" / "trajectron_int_ee_me.config.json"
    if not config_file.is_file():
        pytest.skip(f"released nuScenes config not found at {config_file}")
    city = paths.cache_dir() / "sample_city"
    if not (city / VERSION / "splits.json").is_file():
        pytest.skip(f"the sample city is not built at {city} (any riskpred command on it builds it)")
    hp = json.loads(config_file.read_text())
    from riskpred.data.config import NODE_TYPE_IDS, nuscenes_config
    from riskpred.data.nuscenes import open_nuscenes
    from riskpred.experiments.data import load_scenes

    config = nuscenes_config()
    # the released recipe is riskpred's config
    assert (hp["maximum_history_length"], hp["prediction_horizon"], hp["minimum_history_length"]) == (
        config.max_history, config.prediction_horizon, config.min_history)
    assert tuple(hp["edge_addition_filter"]) == config.edge_addition_filter
    assert tuple(hp["edge_removal_filter"]) == config.edge_removal_filter
    assert tuple(hp["map_encoder"]["VEHICLE"]["patch_size"]) == config.map_patch
    assert not hp["incl_robot_node"] and config.include_robot and hp["node_freq_mult_train"]
    train, _ = load_scenes(city, VERSION, "train")
    split = json.loads((city / VERSION / "splits.json").read_text())["train"]
    by_name = {s.name: s for s in train}
    order = [n for n in split if n in by_name]
    assert [s.name for s in train] == order, "riskpred's scene order is not the split's"
    veh = NODE_TYPE_IDS["VEHICLE"]
    names = order[:PREFIX]
    prefix_maps = {by_name[n].map_name for n in names}

    def curvy(s):
        moving = (s.agent_type == veh) & ~s.is_robot & (s.track_length > 1.0)
        return int((moving & (s.curvature > 0.1)).sum())

    others = [n for n in order if by_name[n].map_name not in prefix_maps]
    if others:  # another map: the first scene with a curvy vehicle and the first with >= 5 stationary ones
        names += list(dict.fromkeys([next((n for n in others if curvy(by_name[n])), others[0]),
                                     next((n for n in others if by_name[n].stationary.sum() >= 5), others[-1])]))
    nusc = open_nuscenes(city, VERSION)
    mp = pytest.MonkeyPatch()
    _patch_devkit(mp, sorted({s.map_name for s in train}))
    yield types.SimpleNamespace(GeometricMap=GeometricMap, get_node_timestep_data=get_node_timestep_data, hp=hp,
                                config=config, city=city, train=train, by_name=by_name, order=order, names=names,
                                nusc=nusc, mp=mp, processed=None)
    mp.undo()


def _counters_before(ctx, name):
    """(total, curvature > 0.2, 0.1 < curvature <= 0.2) over riskpred's non-ego vehicles of the train
    scenes before ``name``: process_data's running counters."""
    from riskpred.data.config import NODE_TYPE_IDS

    total = high = medium = 0
    for n in ctx.order[:ctx.order.index(name)]:
        s = ctx.by_name[n]
        cand = (s.agent_type == NODE_TYPE_IDS["VEHICLE"]) & ~s.is_robot
        moving = cand & (s.track_length > 1.0)
        total += int(cand.sum())
        high += int((moving & (s.curvature > 0.2)).sum())
        medium += int((moving & (s.curvature <= 0.2) & (s.curvature > 0.1)).sum())
    return total, high, medium


def _original_scenes(ctx, pdm):
    env = pdm.Environment(node_type_list=["VEHICLE", "PEDESTRIAN"], standardization=pdm.standardization)
    nt = env.NodeType
    env.attention_radius = {(getattr(nt, a), getattr(nt, b)): r for (a, b), r in RADIUS.items()}
    env.robot_type = nt.VEHICLE
    pdm.total = pdm.curv_0_2 = pdm.curv_0_1 = 0
    scenes = []
    for k, name in enumerate(ctx.names):
        if k >= PREFIX:
            pdm.total, pdm.curv_0_2, pdm.curv_0_1 = _counters_before(ctx, name)
        record = ctx.nusc.get("scene", ctx.nusc.field2token("scene", "name", name)[0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scene = pdm.process_scene(record, env, ctx.nusc, str(ctx.city))
        scene.calculate_scene_graph(env.attention_radius, ctx.hp["edge_addition_filter"],
                                    ctx.hp["edge_removal_filter"])  # as train.py
        scenes.append(scene)
    env.scenes = scenes
    return env, scenes


def _pyquaternion_yaw(rotation: np.ndarray) -> np.ndarray:
    from pyquaternion import Quaternion

    return np.array([Quaternion(q).yaw_pitch_roll[0] for q in rotation], dtype=np.float64)


def _processed(ctx) -> Both:
    if ctx.processed is not None:
        return ctx.processed
    from riskpred.data.examples import frequency_multipliers

    pdm = _process_data()
    rscenes = [ctx.by_name[n] for n in ctx.names]
    env, oscenes = _original_scenes(ctx, pdm)
    offset = {}
    for osc, rsc in zip(oscenes, rscenes):
        ego = list(rsc.agent_id).index("ego")
        theirs = next(n for n in osc.nodes if n.id == "ego").data[:, {"position": ["x", "y"]}]
        d = rsc.pos_raw[ego, :len(theirs)] - rsc.origin - theirs  # the unsmoothed ego: x_min - origin
        offset[rsc.name] = np.round(d.mean(axis=0))
        assert np.abs(d - offset[rsc.name]).max() < 1e-6, (rsc.name, d)
    mults = dict(zip(ctx.order, frequency_multipliers(ctx.train, ctx.config)))
    ctx.processed = Both(pdm, env, oscenes, rscenes, offset, mults)
    return ctx.processed


# ----------------------------------------------------------------------------- the comparison

def _compare(ctx, variant: Both, node_type: str, rotation: float = 0.0) -> Comparison:
    key = (node_type, rotation)
    if key in variant.examples:
        return variant.examples[key]
    from riskpred.data.examples import ExampleBuilder

    hp, env, pdm = ctx.hp, variant.env, variant.pdm
    nt = getattr(env.NodeType, node_type)
    edge_types = [et for et in env.get_edge_types() if et[0] is nt]
    builder = ExampleBuilder(variant.rscenes, node_type, ctx.config)
    index = builder.index()
    batch = builder.build(index, rotation_deg=np.full(len(index), rotation) if rotation else None)
    rrow = {(variant.rscenes[s].name, int(t), str(variant.rscenes[s].agent_id[a])): i
            for i, (s, t, a) in enumerate(zip(index.scene_index, index.timestep, index.agent_index))}
    dim = STD[node_type].size
    checks = Checks()
    out = Comparison([], [], 0, 0, checks)
    seen = set()
    maps_theirs, maps_rows, maps_inputs, maps_keys = [], [], [], []
    for k, (base, rsc) in enumerate(zip(variant.oscenes, variant.rscenes)):
        scene = base
        if rotation:  # what the original's NodeTypeDataset does with an augmented scene
            scene = pdm.augment_scene(base, rotation)
            scene.temporal_scene_graph, scene.map = base.temporal_scene_graph, base.map
        off = variant.offset[rsc.name]
        c, s_ = math.cos(math.radians(rotation)), math.sin(math.radians(rotation))
        off_rot = np.array([c * off[0] - s_ * off[1], s_ * off[0] + c * off[1]])  # the frame shift, rotated
        rid = {a: j for j, a in enumerate(rsc.agent_id)}
        own_nodes = {id(n) for n in scene.nodes}
        present = scene.present_nodes(np.arange(0, scene.timesteps), type=nt, min_history_timesteps=1,
                                      min_future_timesteps=hp["prediction_horizon"])
        for t, nodes in sorted(present.items()):
            sg = scene.get_scene_graph(t, env.attention_radius, hp["edge_addition_filter"], hp["edge_removal_filter"])
            for node in nodes:
                node = scene.get_node_by_id(node.id) if rotation else node
                name = (rsc.name, int(t), node.id)
                seen.add(name)
                if name not in rrow:
                    out.only_original.append(name)
                    continue
                i = rrow[name]
                out.common += 1
                out.ego_examples += node.id == "ego"
                where = f"{rsc.name} t={t} {node_type} {node.id}"
                fhi, x, y, x_st, y_st, nb, nb_value, _, map_tuple = ctx.get_node_timestep_data(
                    env, scene, t, node, hp["state"], hp["pred_state"], edge_types, hp["maximum_history_length"],
                    hp["prediction_horizon"], hp, scene_graph=sg)
                x, y, x_st, y_st = (v.double().numpy() for v in (x, y, x_st, y_st))
                hist, hist_st = batch.hist[i].double().numpy(), batch.hist_st[i].double().numpy()
                fut, fut_st = batch.fut[i].double().numpy(), batch.fut_st[i].double().numpy()
                ok = ~np.isnan(x[:, 0])
                r_fhi = int(batch.first_history_index[i])
                checks.add("first_history_index / present rows", [r_fhi, *(np.arange(9) >= r_fhi)],
                           [int(fhi), *ok], 0.5, where)
                checks.add("hist rows before first_history_index are 0", hist[~ok], 0 * hist[~ok], 0.0, where)
                scale = max(np.abs(hist[ok, :2]).max(), np.abs(fut).max(), 1.0)
                theirs = x[ok].copy()
                theirs[:, :2] += off_rot
                for col, cols in COLUMNS.items():
                    if cols.start < dim:
                        mag = scale if col == "pos" else np.abs(theirs[:, cols])
                        checks.add(f"{node_type} hist {col}", hist[ok, cols], theirs[:, cols], _tol(mag), where)
                std = STD[node_type].copy()
                std[:2] = RADIUS[(node_type, node_type)]
                mag = np.concatenate([np.full((ok.sum(), 2), scale), np.abs(theirs[:, 2:])], axis=1)
                checks.add(f"{node_type} hist_st", hist_st[ok], x_st[ok], _tol(mag, std), where)
                checks.add(f"{node_type} fut", fut, y + off_rot, _tol(scale), where)
                checks.add(f"{node_type} fut_st", fut_st, y_st, _tol(scale, STD[node_type][:2]), where)
                # neighbours: the original's lists (its scene-graph order) against riskpred's slots (scene order)
                connected = sg.nodes[sg.get_connection_mask(sg.get_index(node))]
                values = dict(zip([n.id for n in connected], nb_value[edge_types[0]].tolist()))
                extended = []
                for et in edge_types:
                    ek = f"{et[0].name}->{et[1].name}"
                    neighbours = sg.get_neighbors(node, et[1])
                    ids = [n.id for n in neighbours]
                    out.neighbour_nodes += len(neighbours)
                    out.non_augmented_neighbour_nodes += sum(id(n) not in own_nodes for n in neighbours)
                    keep = []
                    for j, a in enumerate(ids):
                        if a in rid and t > rsc.last_frame[rid[a]] and rsc.stationary[rid[a]]:
                            extended.append(a)  # frozen past its last annotation: the original's stationary rule
                        else:
                            keep.append(j)
                    out.extension_neighbours += len(ids) - len(keep)
                    mask = batch.neigh_mask[ek][i].numpy()
                    if any(ids[j] not in rid for j in keep) or int(mask.sum()) != len(keep):
                        out.set_mismatch.append((where, ek, [ids[j] for j in keep], int(mask.sum())))
                        continue
                    slots = sorted(keep, key=lambda j: rid[ids[j]])
                    if slots != keep:
                        out.order_differs += 1
                        if out.order_first is None:
                            out.order_first = (where, ek, [ids[j] for j in keep], [ids[j] for j in slots])
                    nb_std = STD[et[1].name].copy()
                    nb_std[:2] = RADIUS[(node_type, et[1].name)]
                    shared = min(nb_std.size, dim)
                    rel = np.zeros(nb_std.size)
                    rel[:shared] = np.abs(x[-1, :shared])
                    for slot, j in enumerate(slots):
                        ours = batch.neigh_hist_st[ek][i, slot].double().numpy()
                        theirs = nb[et][j].double().numpy()
                        # magnitude of the operands: the neighbour's state and the node's current one
                        mag = np.abs(theirs) * nb_std + rel
                        mag[:, :2] = scale
                        checks.add(f"{ek} neigh_hist_st", ours, theirs, _tol(mag, nb_std),
                                   f"{where} neighbour {ids[j]}")
                        pair = (values[ids[j]], float(batch.neigh_edge_value[ek][i, slot]))
                        out.edge_pairs.setdefault(et[1].name, []).append(pair + (f"{where} neighbour {ids[j]}",))
                if not extended:
                    checks.add(f"{node_type} edge_mask_all_types", float(batch.edge_mask_all_types[i]),
                               min(1.0, float(nb_value[edge_types[0]].sum())), 1e-6, where)
                if map_tuple is not None:
                    maps_theirs.append(map_tuple)
                    maps_rows.append(i)
                    maps_inputs.append((k, batch.hist[i, -1, :2].numpy().copy(), float(batch.hist[i, -1, 6])))
                    maps_keys.append(name)
    out.only_riskpred = sorted(set(rrow) - seen)
    if maps_theirs:
        out.maps, out.fingerprints = _compare_maps(ctx, variant, batch, maps_theirs, maps_rows, maps_inputs,
                                                   maps_keys, rotation)
    variant.examples[key] = out
    return out


def _compare_maps(ctx, variant, batch, theirs, rows, inputs, keys, rotation):
    """riskpred's patches against the original's; unrotated, also the original's crop of riskpred's
    raster at riskpred's position and heading against the original's patch. And a fingerprint of each
    patch of both (to compare rotated examples with unrotated ones)."""
    GeometricMap = ctx.GeometricMap
    homography = np.diag([3.0, 3.0, 3.0])
    raster_maps, fingerprints = {}, {}
    weights = torch.rand(batch.map_patch.shape[1:], generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    names = ["map_patch"] + ([] if rotation else ["map_patch (original crop of riskpred raster)"])
    worst = {name: [0.0, 0, None] for name in names}
    for start in range(0, len(theirs), 64):
        chunk = theirs[start:start + 64]
        scene_maps, points, angles, sizes = zip(*chunk)
        ours = batch.map_patch[rows[start:start + 64]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            patches = GeometricMap.get_cropped_maps_from_scene_map_batch(
                scene_maps, scene_pts=torch.Tensor(np.array(points)), patch_size=sizes[0],
                rotation=torch.Tensor(angles))
            others = {"map_patch": ours}
            if not rotation:
                mine = []
                for k, _, _ in inputs[start:start + 64]:
                    if k not in raster_maps:
                        raster_maps[k] = GeometricMap(variant.rscenes[k].map_vehicle, homography)
                    mine.append(raster_maps[k])
                points = np.array([p for _, p, _ in inputs[start:start + 64]])
                degrees = [-h * 180 / np.pi for _, _, h in inputs[start:start + 64]]
                others[names[1]] = GeometricMap.get_cropped_maps_from_scene_map_batch(
                    mine, scene_pts=torch.Tensor(points), patch_size=sizes[0], rotation=torch.Tensor(degrees))
        for j, key in enumerate(keys[start:start + 64]):
            fingerprints[key] = tuple(float((p[j].double() * weights).sum()) for p in (ours, patches))
        for name, other in others.items():
            diff = (other.double() - patches.double()).abs().flatten(1).max(dim=1).values
            entry = worst[name]
            entry[0] = max(entry[0], float(diff.max()))
            entry[1] += int((diff > MAP_TOL).sum())
            if entry[2] is None and float(diff.max()) > MAP_TOL:
                j = int(diff.argmax())
                entry[2] = (f"{keys[start + j]}: max pixel diff {float(diff[j]):.3g}, mean "
                            f"{float((other[j] - patches[j]).abs().mean()):.3g}, pixel sums original "
                            f"{float(patches[j].sum()):.2f} / other {float(other[j].sum()):.2f}")
    return {name: (m, n, len(theirs), first) for name, (m, n, first) in worst.items()}, fingerprints


def _both(ctx, rotation=0.0):
    variant = _processed(ctx)
    return variant, {nt: _compare(ctx, variant, nt, rotation) for nt in TYPES}


def _summary(title, comparisons) -> str:
    lines = [title]
    for nt, c in comparisons.items():
        lines.append(f" {nt}: {c.common} common examples ({c.ego_examples} of the ego), "
                     f"{len(c.only_original)} only in the original, {len(c.only_riskpred)} only in riskpred, "
                     f"{c.extension_neighbours} neighbours only in the original (stationary extension), "
                     f"{len(c.set_mismatch)} other neighbour-set mismatches, order differs in {c.order_differs}")
        lines.append(c.checks.table())
        for name, (m, n, total, _) in c.maps.items():
            lines.append(f"  {name:<40} max |diff| {m:.3g}  over {MAP_TOL:.2g} {n}/{total}")
        for other, pairs in c.edge_pairs.items():
            d = np.array([abs(a - b) for a, b, _ in pairs])
            lines.append(f"  edge value of {other} neighbours          max |diff| {d.max() if d.size else 0:.3g}"
                         f"  over 1e-6 {int((d > 1e-6).sum())}/{d.size}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the tests

def test_scenes_keep_the_same_keyframes_and_origin(ctx):
    variant = _processed(ctx)
    rows = [(r.name, r.num_frames, o.timesteps, tuple(variant.offset[r.name]))
            for o, r in zip(variant.oscenes, variant.rscenes)]
    print("\n(scene, riskpred frames, original frames, original x_min/y_min - riskpred origin):", rows)
    bad = [row for row in rows if row[1] != row[2] or any(row[3])]
    assert not bad, (
        f"{len(bad)} of {len(rows)} scenes differ in frames or origin: {bad[:4]}. The original's "
        "process_data.py `while sample['next']:` never processes a scene's last sample; riskpred/data/"
        "nuscenes.py scene_samples / build_scene must drop it too (DataConfig.last_keyframe False): frames, "
        "the origin = round(min - 50 m) where the last frame holds the minimum, raster extents)")


def test_annotation_headings_are_pyquaternions_yaw(ctx):
    from riskpred.data.nuscenes import _yaw

    nusc = ctx.nusc
    tokens = set()
    for name in ctx.names:
        record = nusc.get("scene", nusc.field2token("scene", "name", name)[0])
        token = record["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            tokens.update(sample["anns"])
            token = sample["next"]
    rotation = np.array([nusc.get("sample_annotation", t)["rotation"] for t in sorted(tokens)], np.float64)
    ours, theirs = _yaw(rotation), _pyquaternion_yaw(rotation)
    diff = np.abs(ours - theirs)
    at_pi = np.isclose(np.abs(theirs), np.pi)
    flipped = diff > np.pi
    print(f"\nyaw: {rotation.shape[0]} annotations, {int(flipped.sum())} at +-pi with the opposite sign, max |diff| "
          f"elsewhere {diff[~flipped].max():.3g} rad")
    assert not flipped.any() and diff.max() <= ULPS * EPS32 * np.pi, (
        f"riskpred/data/nuscenes.py _yaw differs from pyquaternion's yaw_pitch_roll[0] (the original's): "
        f"{int(flipped.sum())} of {rotation.shape[0]} annotations ({int(at_pi.sum())} at +-pi) get the opposite sign "
        f"of pi, e.g. rotation {rotation[flipped][:1].tolist()}: riskpred {ours[flipped][:1].tolist()}, original "
        f"{theirs[flipped][:1].tolist()} (riskpred: arctan2(2 (w z + x y), ..) = arctan2(+0.0, -1); pyquaternion: "
        f"2 (w z - x y) = -0.0 -> -pi); elsewhere up to {diff[~flipped].max():.3g} rad (pyquaternion normalises "
        "the quaternion first). Consequence: heading columns differ by 2 pi and the EKF smooths tracks turning "
        "into or out of west differently")


def test_examples_as_published_equal_the_originals(ctx):
    """The headline: each code as it is, every example and tensor."""
    _, comparisons = _both(ctx)
    print("\n" + _summary("as published", comparisons))
    problems = []
    for nt, c in comparisons.items():
        if c.only_original or c.only_riskpred:
            problems.append(f"{nt} examples: {len(c.only_original)} only in the original (first "
                            f"{c.only_original[:2]}), {len(c.only_riskpred)} only in riskpred "
                            f"(first {c.only_riskpred[:2]})")
        problems += [f"{nt} {p}" for p in c.checks.failures()]
        if c.extension_neighbours or c.set_mismatch:
            problems.append(f"{nt} neighbour sets: {c.extension_neighbours} neighbours only in the original "
                            f"(stationary extension), other mismatches (first) {c.set_mismatch[:1]}")
        for name, (m, n, total, first) in c.maps.items():
            if n and name == "map_patch":
                problems.append(f"{nt} {name}: max |diff| {m:.3g} in {n} of {total}; {first}")
        for other, pairs in c.edge_pairs.items():
            bad = [p for p in pairs if abs(p[0] - p[1]) > 1e-6]
            if bad:
                problems.append(f"{nt} edge values of {other} neighbours: {len(bad)} of {len(pairs)} differ, first "
                                f"{bad[0][2]}: original {bad[0][0]}, riskpred {bad[0][1]}")
    assert not problems, ("riskpred's examples differ from the original's (causes: the tests below and the "
                          "module docstring):\n" + "\n".join(problems))


def test_example_tensors_match(ctx):
    """History, future, their standardised forms, present rows, neighbour sets and standardised histories,
    for the examples both codes have, the ego's included."""
    _, comparisons = _both(ctx)
    print("\n" + _summary("as published", comparisons))
    problems = []
    for nt, c in comparisons.items():
        assert c.common > 100 and (c.ego_examples > 0 or nt != "VEHICLE"), (nt, c.common, c.ego_examples)
        assert all(c.checks.seen[f"{nt}->{o} neigh_hist_st"] > 0 for o in TYPES), (nt, dict(c.checks.seen))
        problems += [f"{nt} {p}" for p in c.checks.failures(
            ["first_history_index", "hist rows", f"{nt} hist", f"{nt} fut", f"{nt}->"])]
        problems += [f"{nt} neighbour set at {w} {ek}: original {ids}, riskpred {n} neighbours"
                     for w, ek, ids, n in c.set_mismatch[:3]]
        if c.only_riskpred:
            problems.append(f"{nt}: {len(c.only_riskpred)} examples only in riskpred, first {c.only_riskpred[:3]}")
    assert not problems, "\n".join(problems)


def test_stationary_vehicles_last_as_long_as_in_the_original(ctx):
    variant, comparisons = _both(ctx)
    c = comparisons["VEHICLE"]
    stationary = {(r.name, a) for r in variant.rscenes for a, s in zip(r.agent_id, r.stationary) if s}
    unexplained = [k for k in c.only_original if (k[0], k[2]) not in stationary]
    assert not unexplained, f"VEHICLE examples only in the original, not of stationary vehicles: {unexplained[:5]}"
    assert not comparisons["PEDESTRIAN"].only_original
    spans = [(r.name, n.id, (n.first_timestep, n.last_timestep), (int(r.first_frame[i]), int(r.last_frame[i])))
             for o, r in zip(variant.oscenes, variant.rscenes) for n in o.nodes if n.id in list(r.agent_id)
             for i in [list(r.agent_id).index(n.id)] if r.stationary[i]]
    assert not c.only_original and not sum(x.extension_neighbours for x in comparisons.values()), (
        f"stationary vehicles: {len(c.only_original)} VEHICLE examples and "
        f"{sum(x.extension_neighbours for x in comparisons.values())} neighbour slots exist only in the original. "
        "process_data.py freezes a smoothed track shorter than 1 m as x[0].repeat(max_timesteps + 1), so the node "
        "lasts a scene's length of frames from its first one, past its last annotation; riskpred/data/smoothing.py "
        f"track_states must too (DataConfig.freeze_to_scene_end). (first, last) original / riskpred: {spans[:4]}; "
        f"first extra example {c.only_original[:1]}")


def test_edge_values_match(ctx):
    _, comparisons = _both(ctx)
    problems = []
    for nt, c in comparisons.items():
        for other, pairs in c.edge_pairs.items():
            theirs = np.array([p[0] for p in pairs])
            ours = np.array([p[1] for p in pairs])
            bad = np.abs(theirs - ours) > 1e-6
            if bad.any():
                j = int(np.argmax(bad))
                doubled = bool(np.allclose(theirs, np.minimum(1.0, 2 * ours), atol=1e-6))
                problems.append(
                    f"{nt}->{other}: {int(bad.sum())} of {bad.size} edge values differ "
                    f"(max {np.abs(theirs - ours).max():.3g}); "
                    f"first {pairs[j][2]}: original {theirs[j]}, riskpred {ours[j]}; original == min(1, 2 x riskpred) "
                    f"for all: {doubled}")
        problems += [f"{nt} {p}" for p in c.checks.failures([f"{nt} edge_mask_all_types"])]
    assert not problems, (
        "edge values differ. The original's TemporalSceneGraph.create_from_temp_scene_dict puts the neighbour's "
        "NodeType.value (VEHICLE 1, PEDESTRIAN 2) into the adjacency cube that the edge-addition filter "
        "convolves, so a PEDESTRIAN neighbour's edge ramps twice as fast; riskpred's ExampleBuilder._edge_values "
        "must scale its adjacency by DataConfig.adjacency_value:\n" + "\n".join(problems))


def test_map_rasters_match(ctx):
    variant = _processed(ctx)
    bad = []
    for o, r in zip(variant.oscenes, variant.rscenes):
        for nt, ours in (("VEHICLE", r.map_vehicle), ("PEDESTRIAN", r.map_pedestrian)):
            theirs = o.map[nt].data
            if theirs.shape != ours.shape or (theirs != ours).any():
                bad.append((r.name, nt, theirs.shape, ours.shape,
                            int((theirs != ours).sum()) if theirs.shape == ours.shape else None))
    assert not bad, f"map rasters (scene, type, original shape, riskpred shape, differing pixels): {bad}"


def test_map_patches_match(ctx):
    _, comparisons = _both(ctx)
    maps = comparisons["VEHICLE"].maps
    inputs = maps["map_patch (original crop of riskpred raster)"]
    assert inputs[1] == 0, f"the original's crop of riskpred's raster at riskpred's pose differs: {inputs}"
    m, n, total, first = maps["map_patch"]
    assert n == 0, (
        f"map patches: {n} of {total} differ, max pixel |diff| {m:.3g}; first {first}. Rasters, centres and "
        "angles agree (the original's crop of riskpred's raster at riskpred's position and heading equals the "
        f"original's patch, max {inputs[0]:.3g}); the resampling differs: {_sampling_offsets(ctx)}")


def _sampling_offsets(ctx) -> str:
    """Where each code samples the raster for heading 0, in pixels from the centre."""
    from riskpred.data.maps import patch_grid

    ps = tuple(ctx.hp["map_encoder"]["VEHICLE"]["patch_size"])
    lat, long = 2 * max(ps[0], ps[2]), 2 * max(ps[1], ps[3])
    pad_x, pad_y = int(np.ceil(np.sqrt(2) * lat)), int(np.ceil(np.sqrt(2) * long))
    ramp = torch.zeros(1, 2, 2 * pad_x, 2 * pad_y)
    ramp[0, 0] = torch.arange(2 * pad_x, dtype=torch.float)[:, None]
    ramp[0, 1] = torch.arange(2 * pad_y, dtype=torch.float)[None, :]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = ctx.GeometricMap.batch_rotate(ramp, torch.tensor([[pad_y, pad_x]], dtype=torch.float),
                                              torch.zeros(1), long, lat)
    out = out[0, :, long // 2 - ps[1]:long // 2 + ps[3], lat // 2 - ps[0]:lat // 2 + ps[2]]
    theirs = torch.stack([out[0] - pad_x, out[1] - pad_y], dim=-1).double()
    ours = patch_grid(torch.zeros(1, 2, dtype=torch.float64), torch.zeros(1, dtype=torch.float64), ps)[0]
    return (f"for heading 0 the original samples x (ahead) from {theirs[0, 0, 0]:.3f} to {theirs[-1, -1, 0]:.3f} px "
            f"and y (left) from {theirs[0, 0, 1]:.3f} to {theirs[-1, -1, 1]:.3f}, riskpred from {ours[0, 0, 0]:.3f} to "
            f"{ours[-1, -1, 0]:.3f} and {ours[0, 0, 1]:.3f} to {ours[-1, -1, 1]:.3f} (max "
            f"{(theirs - ours).abs().max():.3f} px apart): the original's homography_warp normalises its grid by "
            "the image width where grid_sample(align_corners=True) expects width - 1, and spans out_width + 1 "
            "pixels with out_width samples; riskpred/data/maps.py _patch_theta must follow (patch_stretch)")


def test_neighbour_order_matches(ctx):
    _, comparisons = _both(ctx)
    orders = {nt: (c.order_differs, c.order_first) for nt, c in comparisons.items()}
    assert not any(n for n, _ in orders.values()), (
        f"neighbour slots in a different order (count, first: example, edge, original order, riskpred order): "
        f"{orders}. Same sets and histories; the original orders its nodes by pd.unique of the rows sorted by "
        "frame with an unstable quicksort (process_data.py data.sort_values('frame_id')); riskpred takes that "
        "permutation in riskpred/data/nuscenes.py original_row_order")


def test_frequency_multipliers_match(ctx):
    variant = _processed(ctx)
    rows, bad = 0, []
    for o, r in zip(variant.oscenes, variant.rscenes):
        rid = {a: j for j, a in enumerate(r.agent_id)}
        for n in o.nodes:
            if n.id in rid:
                rows += 1
                ours = int(variant.mults[r.name][rid[n.id]])
                if ours != n.frequency_multiplier:
                    bad.append((r.name, n.id, n.frequency_multiplier, ours, float(r.curvature[rid[n.id]])))
    curvy = sum(int((m > 1).sum()) for m in (variant.mults[n] for n in ctx.names))
    print(f"\nfrequency multipliers: {rows} nodes, {curvy} curvy (> 1) in riskpred, {len(bad)} differ")
    assert curvy > 0
    assert not bad, f"node frequency multipliers (scene, node, original, riskpred, curvature): {bad[:5]}"


def test_augmented_examples_match(ctx):
    """The original's augment_scene at AUG_DEG against build(rotation_deg=AUG_DEG):
    the node's own tensors; the map patch stays that of the unrotated pose in both."""
    _, comparisons = _both(ctx, AUG_DEG)
    print("\n" + _summary(f"rotated by {AUG_DEG} degrees", comparisons))
    problems = []
    for nt, c in comparisons.items():
        problems += [f"{nt} {p}" for p in c.checks.failures(["first_history_index", "hist rows", f"{nt} hist",
                                                              f"{nt} fut"])]
    # the map patch of a rotated example is its unrotated pose's, in both codes
    _, unrotated = _both(ctx)
    fingerprints, plain = comparisons["VEHICLE"].fingerprints, unrotated["VEHICLE"].fingerprints
    assert fingerprints and set(fingerprints) == set(plain)
    for side, code in enumerate(("riskpred", "original")):
        bad = [k for k in fingerprints if abs(fingerprints[k][side] - plain[k][side]) > 1e-9 * abs(plain[k][side])]
        if bad:
            problems.append(f"{code}'s map patch of {len(bad)} rotated examples is not the unrotated one, "
                            f"first {bad[0]}")
    assert not problems, "\n".join(problems)


def test_augmented_neighbours_match(ctx):
    _, comparisons = _both(ctx, AUG_DEG)
    problems = []
    for nt, c in comparisons.items():
        problems += [f"{nt} {p}" for p in c.checks.failures([f"{nt}->"])]
    used = {nt: (c.non_augmented_neighbour_nodes, c.neighbour_nodes) for nt, c in comparisons.items()}
    assert not problems, (
        f"rotated by {AUG_DEG} degrees, the neighbours' standardised histories differ. The original's neighbours "
        "are not rotated: process_data.py augment() gives the augmented scene the non-augmented scene's "
        "temporal scene graph, whose get_neighbors returns the non-augmented nodes (here (non-augmented, all) "
        f"neighbour Node objects per type: {used}); get_node_timestep_data takes their unrotated histories "
        "relative to the rotated node; riskpred must too (DataConfig.rotate_neighbours False):\n" + "\n".join(problems))
