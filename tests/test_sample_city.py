"""The SUMO sample city: loaded by the real nuscenes-devkit, realistic, deterministic, safe to interrupt."""
from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import shapely

from riskpred.commands import sample_city as command
from riskpred.data.sample_city import SampleCityConfig, build_sample_city
from riskpred.data.sample_city import export as export_module

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "cache" / "sample_city"
MAP_LAYERS = ["drivable_area", "road_segment", "road_block", "lane", "ped_crossing", "walkway",
              "stop_line", "carpark_area", "road_divider", "lane_divider"]
VEHICLES = ("vehicle.car", "vehicle.truck", "vehicle.bus.rigid")
PEDESTRIANS = ("human.pedestrian.adult", "human.pedestrian.child")


def tiny_config() -> SampleCityConfig:
    base = SampleCityConfig()
    town = dataclasses.replace(base.location("sumo-downtown"), logs=2)
    return dataclasses.replace(base, locations=("sumo-downtown",), warmup_s=30.0, scenes_per_log=2,
                               location_overrides=(town,))


@pytest.fixture(scope="session")
def summary() -> dict:
    return build_sample_city(CACHE, seed=0)


@pytest.fixture(scope="session")
def nusc(summary):
    from nuscenes.nuscenes import NuScenes
    return NuScenes(summary["version"], summary["dataroot"], verbose=False)


@pytest.fixture(scope="session")
def ann_table(nusc) -> pd.DataFrame:
    """Annotations with scene, sample timestamp, category, attribute, position, yaw, size."""
    anns = pd.DataFrame(nusc.sample_annotation)
    samples = pd.DataFrame(nusc.sample).set_index("token")
    xyz = np.array(anns["translation"].tolist())
    q = np.array(anns["rotation"].tolist())
    size = np.array(anns["size"].tolist())
    attr = {a["token"]: a["name"] for a in nusc.attribute}
    return pd.DataFrame({
        "sample": anns["sample_token"], "instance": anns["instance_token"],
        "scene": samples.loc[anns["sample_token"], "scene_token"].to_numpy(),
        "timestamp": samples.loc[anns["sample_token"], "timestamp"].to_numpy(),
        "category": anns["category_name"], "attribute": [attr[t[0]] for t in anns["attribute_tokens"]],
        "x": xyz[:, 0], "y": xyz[:, 1], "yaw": 2 * np.arctan2(q[:, 3], q[:, 0]),
        "w": size[:, 0], "l": size[:, 1]})


def test_devkit_loads_all_tables(nusc, summary):
    assert len(nusc.scene) >= 60
    assert {s["name"] for s in nusc.scene} == {f"scene-{9001 + i}" for i in range(len(nusc.scene))}
    for scene in nusc.scene[:3]:
        sample = nusc.get("sample", scene["first_sample_token"])
        assert {"LIDAR_TOP", "CAM_FRONT"} <= set(sample["data"])
        path, boxes, _ = nusc.get_sample_data(sample["data"]["LIDAR_TOP"])
        assert path.endswith(".pcd.bin") and len(boxes) > 0
    splits = json.loads((Path(summary["dataroot"]) / summary["version"] / "splits.json").read_text())
    names = {s["name"] for s in nusc.scene}
    assert set(splits) == {"train", "val", "test"} and all(splits.values())
    assert set(sum(splits.values(), [])) == names and len(sum(splits.values(), [])) == len(names)
    locations = {log["location"] for log in nusc.log}
    assert locations == {"sumo-downtown", "sumo-arterial"}
    assert all(s["nbr_samples"] == 40 for s in nusc.scene)


def test_categories_and_attributes_are_nuscenes_names(ann_table):
    assert set(ann_table["category"]) == {"vehicle.car", "vehicle.truck", "vehicle.bus.rigid", "vehicle.bicycle",
                                          "human.pedestrian.adult", "human.pedestrian.child"}
    assert {"vehicle.moving", "vehicle.stopped", "vehicle.parked", "pedestrian.moving", "pedestrian.standing",
            "cycle.with_rider"} == set(ann_table["attribute"])


def test_map_layers_non_empty_through_explorer(summary):
    from nuscenes.map_expansion import map_api
    from nuscenes.map_expansion.map_api import NuScenesMap
    # A signalised junction of each town, patch edges offset from the round network coordinates.
    for location, centre in (("sumo-downtown", (260.3, 550.7)), ("sumo-arterial", (610.3, 350.7))):
        if location not in map_api.locations:
            map_api.locations.append(location)
        nmap = NuScenesMap(summary["dataroot"], location)
        box = (centre[0], centre[1], 80.3, 80.7)
        geom = nmap.explorer.get_map_geom(box, 0.0, MAP_LAYERS)
        masks = nmap.explorer.map_geom_to_mask(geom, (0, 0, 80.3, 80.7), (803, 807))
        assert masks.shape == (len(MAP_LAYERS), 803, 807)
        empty = [layer for layer, mask in zip(MAP_LAYERS, masks) if mask.sum() == 0]
        assert not empty, f"{location}: empty layers {empty}"
        lane = nmap.get_closest_lane(centre[0] + 30.0, centre[1] - 1.5, radius=5)
        assert lane and nmap.get_outgoing_lane_ids(lane)
        assert len(nmap.discretize_lanes([lane], 1.0)[lane]) > 5


def test_semantic_prior_png_matches_drivable_area(nusc, summary):
    import cv2
    for record in nusc.map:
        png = cv2.imread(str(Path(summary["dataroot"]) / record["filename"]), cv2.IMREAD_GRAYSCALE)
        assert png is not None and set(np.unique(png)) == {0, 255}
    ego = nusc.ego_pose[0]
    log = nusc.get(
        "log", nusc.get("scene", nusc.get("sample", nusc.sample_data[0]["sample_token"])["scene_token"])["log_token"]
    )
    mask = nusc.get("map", log["map_token"])["mask"]
    # the ego drives on drivable area: the mask pixel under it is set
    assert mask.is_on_mask(ego["translation"][0], ego["translation"][1])[0]


def test_predict_helper_past_and_future(nusc):
    from nuscenes.prediction import PredictHelper
    helper = PredictHelper(nusc)
    instance = max(nusc.instance, key=lambda i: i["nbr_annotations"])
    ann = nusc.get("sample_annotation", instance["first_annotation_token"])
    for _ in range(6):
        ann = nusc.get("sample_annotation", ann["next"])
    past = helper.get_past_for_agent(instance["token"], ann["sample_token"], 3, in_agent_frame=False)
    future = helper.get_future_for_agent(instance["token"], ann["sample_token"], 3, in_agent_frame=False)
    assert past.shape == (6, 2) and future.shape == (6, 2)
    assert np.allclose(past[0], nusc.get("sample_annotation", ann["prev"])["translation"][:2])


def test_box_yaw_follows_the_motion(ann_table):
    # Moving vehicles' yaw agrees with their displacement direction (fcd angle conversion).
    veh = ann_table[ann_table["attribute"] == "vehicle.moving"].sort_values(["instance", "timestamp"])
    dx = veh.groupby("instance")["x"].diff().to_numpy()
    dy = veh.groupby("instance")["y"].diff().to_numpy()
    step = np.hypot(dx, dy)
    ok = step > 2.0
    heading = np.arctan2(dy[ok], dx[ok])
    err = np.abs(np.angle(np.exp(1j * (heading - veh["yaw"].to_numpy()[ok]))))
    assert np.median(err) < 0.1


def test_realism_figures(ann_table, summary):
    veh = ann_table[ann_table["category"].isin(VEHICLES)].sort_values(["instance", "timestamp"])
    assert len(veh) >= 20_000
    assert ann_table["category"].isin(PEDESTRIANS).sum() >= 10_000
    step = np.hypot(veh.groupby("instance")["x"].diff(), veh.groupby("instance")["y"].diff()).fillna(0.0)
    path = step.groupby(veh["instance"]).sum()
    stationary = float((path < 1.0).mean())
    assert 0.15 <= stationary <= 0.35, stationary
    assert (veh["attribute"] == "vehicle.parked").any()
    assert math.isclose(stationary, summary["realism"]["stationary_vehicle_share"], abs_tol=1e-9)
    high = summary["realism"]["high_speed_vehicle_share"]
    assert 0.03 <= high <= 0.15, high
    for location, fig in summary["realism_by_location"].items():
        assert fig["peds_in_front_of_moving_vehicles"] > 0, location


def test_sideways_steps_are_counted_and_no_vehicle_teleports(ann_table, summary):
    """`riskpred sample-city` prints the share of moving vehicles' 0.5 s steps that go more
    than 1 m sideways (across the mean heading of the step's two annotations, so that a turn
    counts 0): the figure equals the annotation table's, and with lane changes spread over
    SampleCityConfig.lane_change_duration_s, as nuScenes vehicles change lanes over seconds,
    it is at most 0.1 % (SUMO's instant lane change made it 0.5-0.7 %). No track steps faster
    than 30 m/s (a teleport)."""
    veh = ann_table[ann_table["category"].isin(VEHICLES)].sort_values(["instance", "timestamp"])
    same = veh["instance"].to_numpy()[1:] == veh["instance"].to_numpy()[:-1]
    moving = (veh["attribute"].to_numpy()[:-1] == "vehicle.moving") & same
    dx, dy = np.diff(veh["x"].to_numpy()), np.diff(veh["y"].to_numpy())
    yaw = veh["yaw"].to_numpy()
    across = np.angle(np.exp(1j * yaw[:-1]) + np.exp(1j * yaw[1:]))
    sideways = np.abs(-dx * np.sin(across) + dy * np.cos(across))[moving]
    share = float((sideways > 1.0).mean())
    assert share <= 0.001, share
    assert math.isclose(share, summary["realism"]["sideways_step_share"], rel_tol=1e-9, abs_tol=1e-12)
    assert np.hypot(dx, dy)[same].max() / 0.5 <= 30.0


def test_boxes_of_agents_that_move_jitter_and_parked_boxes_do_not(ann_table):
    """Annotated boxes jitter: the centre of every vehicle and pedestrian that moves within its
    scene carries N(0, 2 cm) noise per axis (SampleCityConfig.annotation_noise_m,
    pedestrian_annotation_noise_m), so between two standing frames it moves by the difference
    of two such draws, whose median size per axis is 0.6745 * 2.83 = 1.9 cm (slow creeping
    adds a little); a vehicle parked for the whole scene keeps its exact box."""
    table = ann_table.sort_values(["instance", "timestamp"])
    same = table["instance"].to_numpy()[1:] == table["instance"].to_numpy()[:-1]
    steps = np.stack([np.diff(table["x"].to_numpy()), np.diff(table["y"].to_numpy())], axis=1)[same]
    attribute = table["attribute"].to_numpy()
    moves = table.groupby("instance")["attribute"].transform(
        lambda a: a.isin(["vehicle.moving", "pedestrian.moving"]).any()).to_numpy()
    for standing in ("vehicle.stopped", "pedestrian.standing"):
        still = ((attribute[:-1] == standing) & (attribute[1:] == standing) & moves[:-1])[same]
        median = float(np.median(np.abs(steps[still])))
        assert still.sum() > 100 and 0.015 < median < 0.025, (standing, int(still.sum()), median)
    parked = ((attribute[:-1] == "vehicle.parked") & ~moves[:-1])[same]
    assert parked.sum() > 100 and np.abs(steps[parked]).max() == 0.0


# Issue 26: the location-risk structure the paper's method feeds on, per map of the train split.
MIN_INTERACTIONS, MIN_NONEMPTY_BINS = 2_400, 250
TOP5_SHARE, ABOVE_EDGE_SHARE = (0.20, 0.32), (0.04, 0.15)
MIN_TEST_MOVING_VEHICLES, MIN_TEST_PEDESTRIANS_H = 200, 1_000
# 1.8 x the city before issue 26: the annotation jitter makes some slow tracks curvy for the
# frequency multiplier, a lane change over 3 s is a curve, and stationary vehicles stay examples to
# the scene's end, as in the original
MAX_EPOCH_VEHICLE_EXAMPLES = int(1.8 * 189_128)


def test_location_risk_figures(summary):
    """The city's build and riskpred's own heatmaps of its train split: interaction
    counts, coverage and concentration like the paper's nuScenes maps; enough moving test
    vehicles in every location category; a training epoch not much dearer than before. Whether
    H brakes more often than L is measured (chapter 01), not asserted: it depends on the draw
    (z from -2.3 to +4.0 over builds of one design). (Its build time is bench/bench_sample_city.py's.)"""
    from riskpred.experiments.split_figures import split_statistics

    built = summary  # the repository's seed-0 city at the default config (built here where make has not)
    stats = split_statistics(built["dataroot"], built["version"])  # the content-keyed scene cache
    table = stats["heatmap_table"]
    assert set(table.index) == {"sumo-downtown", "sumo-arterial"}
    for name, row in table.iterrows():
        assert row["interaction_counts"] >= MIN_INTERACTIONS, (name, row.to_dict())
        assert row["nonempty_bins"] >= MIN_NONEMPTY_BINS, (name, row.to_dict())
        assert TOP5_SHARE[0] <= row["top5pct_share"] <= TOP5_SHARE[1], (name, row.to_dict())
        assert ABOVE_EDGE_SHARE[0] <= row["share_above_3.25"] <= ABOVE_EDGE_SHARE[1], (name, row.to_dict())
    categories = stats["categories"]
    assert (categories["moving VEHICLE"] >= MIN_TEST_MOVING_VEHICLES).all(), categories
    assert categories.loc["H", "PEDESTRIAN"] >= MIN_TEST_PEDESTRIANS_H, categories
    assert stats["epoch_vehicle_examples"] <= MAX_EPOCH_VEHICLE_EXAMPLES, stats["epoch_vehicle_examples"]
    realism_figures = built["realism"]
    assert 0.15 <= realism_figures["stationary_vehicle_share"] <= 0.35, realism_figures
    assert 0.03 <= realism_figures["high_speed_vehicle_share"] <= 0.15, realism_figures


def test_heatmap_statistics_of_the_paper_maps():
    """The same statistics read the paper's released counts (when they are there)."""
    from riskpred.report import risk_statistics
    from riskpred.risk.paper_counts import default_paper_dir, paper_heatmaps

    if not (default_paper_dir() / "grid_info_all.csv").is_file():
        pytest.skip(f"the paper's heatmap counts are not in {default_paper_dir()} (riskpred fetch-data)")
    table = risk_statistics.heatmap_statistics(paper_heatmaps())
    assert len(table) == 4
    assert table["interaction_counts"].min() >= 2_400 and table["nonempty_bins"].min() >= 250
    assert table["top5pct_share"].between(0.20, 0.32).all()


def test_no_two_boxes_overlap(ann_table):
    key = pd.factorize(ann_table["sample"])[0].astype(float)
    c, s = np.cos(ann_table["yaw"].to_numpy()), np.sin(ann_table["yaw"].to_numpy())
    hl, hw = 0.5 * ann_table["l"].to_numpy(), 0.5 * ann_table["w"].to_numpy()
    sl, sw = np.array([1, 1, -1, -1]), np.array([1, -1, -1, 1])
    x = ann_table["x"].to_numpy()[:, None] + sl * (hl * c)[:, None] - sw * (hw * s)[:, None] + key[:, None] * 1e4
    y = ann_table["y"].to_numpy()[:, None] + sl * (hl * s)[:, None] + sw * (hw * c)[:, None]
    polys = shapely.polygons(np.stack([x, y], axis=-1))  # [M] boxes, samples kept 10 km apart
    left, right = shapely.STRtree(polys).query(polys, predicate="intersects")
    pair = left < right
    area = shapely.area(shapely.intersection(polys[left[pair]], polys[right[pair]]))
    assert (area > 1e-3).sum() == 0


def test_reuse_and_cli_last_line_is_json(summary):
    again = build_sample_city(CACHE, seed=0)
    assert again["reused"] and again["realism"] == summary["realism"]
    parser = argparse.ArgumentParser()
    command.register(parser.add_subparsers())
    args = parser.parse_args(["sample-city", "--out", str(CACHE), "--seed", "0"])
    out = io.StringIO()
    with redirect_stdout(out):
        assert args.func(args) == 0
    lines = out.getvalue().strip().splitlines()
    last = json.loads(lines[-1])
    assert last["dataroot"] == str(CACHE) and last["version"] == "v1.0-sumo"
    assert any("stationary_vehicle_share" in line for line in lines[:-1])


def test_same_seed_gives_identical_bytes(tmp_path):
    cfg = tiny_config()
    a = build_sample_city(tmp_path / "a", seed=3, config=cfg)
    b = build_sample_city(tmp_path / "b", seed=3, config=cfg)
    files_a = sorted(p.relative_to(a["dataroot"]) for p in Path(a["dataroot"]).rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b["dataroot"]) for p in Path(b["dataroot"]).rglob("*") if p.is_file())
    # tables, splits, expansion, png, prediction-challenge split, manifest
    assert files_a == files_b and len(files_a) == 13 + 1 + 1 + 1 + 1 + 1
    assert Path("maps/prediction/prediction_scenes.json") in files_a
    for rel in files_a:
        assert (Path(a["dataroot"]) / rel).read_bytes() == (Path(b["dataroot"]) / rel).read_bytes(), rel
    c = build_sample_city(tmp_path / "c", seed=4, config=cfg)
    rel = Path("v1.0-sumo") / "sample_annotation.json"
    assert (Path(c["dataroot"]) / rel).read_bytes() != (Path(a["dataroot"]) / rel).read_bytes()


def test_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown location 'atlantis'"):
        build_sample_city(tmp_path / "x", config=SampleCityConfig(locations=("atlantis",)))
    with pytest.raises(ValueError, match="scene_duration_s"):
        build_sample_city(tmp_path / "x", config=SampleCityConfig(scene_duration_s=0.0))
    with pytest.raises(ValueError, match="seed"):
        build_sample_city(tmp_path / "x", seed=-1)
    with pytest.raises(FileNotFoundError, match="no-such-sumo"):
        build_sample_city(tmp_path / "x", config=SampleCityConfig(sumo_binary="no-such-sumo"))
    with pytest.raises(FileNotFoundError, match="/nowhere/netconvert"):
        build_sample_city(tmp_path / "x", config=SampleCityConfig(netconvert_binary="/nowhere/netconvert"))
    assert not (tmp_path / "x").exists()
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not a sample-city build"):
        build_sample_city(foreign, config=tiny_config())
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_interrupted_build_leaves_no_dataroot(tmp_path, monkeypatch):
    calls = []
    real = export_module.write_records

    def failing(frame, path):
        calls.append(path)
        if len(calls) == 4:
            raise KeyboardInterrupt("injected mid-export")
        real(frame, path)

    monkeypatch.setattr(export_module, "write_records", failing)
    with pytest.raises(KeyboardInterrupt):
        build_sample_city(tmp_path / "city", seed=0, config=tiny_config())
    assert len(calls) == 4
    assert list(tmp_path.iterdir()) == []
    # an existing good build survives a failed rebuild with another seed
    monkeypatch.setattr(export_module, "write_records", real)
    good = build_sample_city(tmp_path / "city", seed=0, config=tiny_config())
    monkeypatch.setattr(export_module, "write_records", failing)
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        build_sample_city(tmp_path / "city", seed=1, config=tiny_config())
    assert build_sample_city(tmp_path / "city", seed=0, config=tiny_config())["reused"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city"] and good["dataroot"] == str(tmp_path / "city")


def test_braking_contrast_is_a_two_proportion_z():
    from riskpred.report import risk_statistics

    table = pd.DataFrame({"moving": [1000, 100, 200], "braking": [100, 10, 40]}, index=["L", "M", "H"])
    table["share"] = table["braking"] / table["moving"]
    contrast = risk_statistics.braking_contrast(table)
    pooled = 140 / 1200
    assert contrast["ratio"] == pytest.approx(2.0)
    assert contrast["z"] == pytest.approx(0.1 / math.sqrt(pooled * (1 - pooled) * (1 / 200 + 1 / 1000)))
    same = table.assign(braking=[100, 10, 20])
    assert risk_statistics.braking_contrast(same)["z"] == pytest.approx(0.0)
    assert math.isnan(risk_statistics.braking_contrast(table.assign(moving=[1000, 100, 0]))["z"])
