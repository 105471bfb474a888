"""nuScenes-format dataroot -> scenes: each Trajectron++ rule pinned on a hand-made fixture."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from nuscenes_fixture import FixtureAgent, FixtureScene, map_expansion, straight, write_nuscenes_fixture

from riskpred.data.config import NODE_TYPE_IDS, DataConfig
from riskpred.data.nuscenes import load_nuscenes
from riskpred.data.scenes import ROLE_MOVING_VEHICLE, ROLE_OTHER, ROLE_VRU, load_scene, save_scene
from riskpred.data.smoothing import derivative

VERSION = "v0.1-fixture"
T = 10
rng = np.random.default_rng(0)
NOISY = straight(215, 199, 6, 0, T) + rng.normal(0, 0.3, (T, 2))


def fixture_scenes() -> list[FixtureScene]:
    agents = [
        FixtureAgent("vehicle.car", range(T), straight(210, 196, 8, 0, T)),  # 0 moving car
        FixtureAgent("vehicle.car", range(T), straight(230, 204, 0.02, 0, T), attribute="vehicle.parked"),  # 1
        FixtureAgent("vehicle.car", range(2, 8), straight(240, 204, 0.1, 0.05, 6), yaw=0.3,
                     attribute="vehicle.stopped"),  # 2 stationary (path 0.56 m)
        FixtureAgent("vehicle.car", [0, 1, 2, 4, 5], straight(250, 196, 5, 0, 5)),  # 3 gap
        FixtureAgent("human.pedestrian.adult", range(T), straight(220, 214, 1.2, 0, T),
                     attribute=[None] + ["pedestrian.moving"] * (T - 1)),  # 4 first annotation without attribute
        FixtureAgent("human.pedestrian.adult", range(T), straight(224, 214, 1.0, 0, T), attribute=None),  # 5
        FixtureAgent("vehicle.bicycle", range(T), straight(226, 212, 3, 0, T), attribute="cycle.with_rider"),  # 6
        FixtureAgent("human.pedestrian.stroller", range(T), straight(228, 214, 1, 0, T), attribute="pedestrian.moving"),
        FixtureAgent("vehicle.car", [3], straight(260, 196, 5, 0, 1)),  # 8 single annotation
        FixtureAgent("vehicle.truck", range(T), NOISY, yaw=0.0),  # 9 noisy truck
        FixtureAgent("movable_object.barrier", range(T), straight(235, 209, 0, 0, T), attribute=None),
    ]
    ego = straight(200, 200, 5, 0, T)
    return [FixtureScene("scene-9001", T, ego, ego_yaw=0.1, agents=agents),
            FixtureScene("scene-0499", 4, straight(200, 200, 5, 0, 4),
                         agents=[FixtureAgent("vehicle.car", range(4), straight(210, 196, 8, 0, 4))]),
            FixtureScene("scene-9002", 5, straight(300, 200, 5, 0, 5),
                         agents=[FixtureAgent("human.pedestrian.child", range(5), straight(301, 214, 1, 0, 5),
                                              attribute="pedestrian.moving")])]


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    root = tmp_path_factory.mktemp("nusc")
    splits = {"train": ["scene-9001", "scene-0499"], "val": ["scene-9002"]}
    return write_nuscenes_fixture(root, fixture_scenes(), VERSION, splits=splits)


@pytest.fixture(scope="module")
def loaded(dataroot):
    scenes, report = load_nuscenes(dataroot, VERSION, "all", DataConfig(), progress=False)
    return {s.name: s for s in scenes}, report


def agent(scene, instance: str) -> int:
    ids = list(scene.agent_id)
    assert instance in ids, f"{instance} not among {ids}"
    return ids.index(instance)


def test_blacklisted_scene_excluded_and_counts(loaded):
    scenes, report = loaded
    assert sorted(scenes) == ["scene-9001", "scene-9002"]
    assert report["dropped"]["scene_blacklisted"] == 1
    # scene-9001: cars 0, 2, 9 + ego; peds 4; scene-9002: ego + ped
    assert report["agents"] == {"VEHICLE": 5, "PEDESTRIAN": 2}
    assert report["stationary_vehicles"] == 1


def test_parked_car_and_other_types_excluded(loaded):
    scene = loaded[0]["scene-9001"]
    ids = set(scene.agent_id)
    for excluded in ("inst0_1", "inst0_6", "inst0_7", "inst0_10"):  # parked, bicycle, stroller, barrier
        assert excluded not in ids
    assert loaded[1]["dropped"]["annotation_parked_vehicle"] == T


def test_annotation_without_attribute_ignored(loaded):
    scene, report = loaded
    s = scene["scene-9001"]
    ped = agent(s, "inst0_4")
    assert s.first_frame[ped] == 1 and np.isnan(s.state[ped, 0]).all()
    assert "inst0_5" not in set(s.agent_id)  # no attribute at all
    assert report["dropped"]["annotation_without_attribute"] == 1 + T + T  # ped 4, ped 5, barrier


def test_gap_and_single_annotation_agents_dropped(loaded):
    s = loaded[0]["scene-9001"]
    assert "inst0_3" not in set(s.agent_id) and "inst0_8" not in set(s.agent_id)
    assert loaded[1]["dropped"]["agent_gap_in_frames"] == 1
    assert loaded[1]["dropped"]["agent_fewer_than_2_annotations"] == 1


def test_stationary_car_frozen_at_first_pose_to_the_scene_end_and_past_it(loaded, dataroot):
    """As the original's ``x[0].repeat(max_timesteps + 1)``: a scene's length of frames from its
    first one (the scene keeps T - 1 key frames, the last dropped); False: over its own track."""
    s = loaded[0]["scene-9001"]
    car = agent(s, "inst0_2")
    assert s.stationary[car] and s.num_frames == T - 1
    assert (s.first_frame[car], s.last_frame[car]) == (2, 2 + T - 2)
    own = s.state[car, 2:]
    expected_xy = np.array([240.0, 204.0]) - s.origin
    np.testing.assert_allclose(own[:, :2], np.broadcast_to(expected_xy, (T - 3, 2)), atol=1e-4)
    np.testing.assert_allclose(own[:, 6], 0.3, atol=1e-6)
    assert (own[:, 2:6] == 0).all() and (own[:, 7] == 0).all()
    assert np.isnan(s.state[car, :2]).all()  # not before its first frame
    np.testing.assert_allclose(s.pos_raw[car, 7], [240.25, 204.125])  # raw positions kept unsmoothed
    assert np.isnan(s.pos_raw[car, 8]).all()
    own_track, _ = load_nuscenes(dataroot, VERSION, "all", DataConfig(freeze_to_scene_end=False), progress=False)
    s = next(x for x in own_track if x.name == "scene-9001")
    assert (s.first_frame[car], s.last_frame[car]) == (2, 7)
    assert np.isnan(s.state[car, 8:]).all()


def test_the_last_key_frame_is_dropped_unless_asked_for(loaded, dataroot):
    """The original's process_data stops before a scene's last sample."""
    kept, _ = load_nuscenes(dataroot, VERSION, "all", DataConfig(last_keyframe=True), progress=False)
    kept = next(x for x in kept if x.name == "scene-9001")
    assert loaded[0]["scene-9001"].num_frames == T - 1 and kept.num_frames == T
    assert loaded[0]["scene-9001"].risk_frame.max() == kept.risk_frame.max() == T - 1


def test_ego_is_robot_vehicle_from_cam_front_pose(loaded):
    s = loaded[0]["scene-9001"]
    ego = agent(s, "ego")
    assert s.is_robot[ego] and s.is_robot.sum() == 1
    assert s.agent_type[ego] == NODE_TYPE_IDS["VEHICLE"]
    np.testing.assert_allclose(s.size[ego], [4.0, 1.7, 1.5])
    np.testing.assert_allclose(s.state[ego, :, :2], straight(200, 200, 5, 0, T)[:-1] - s.origin, atol=1e-4)
    np.testing.assert_allclose(s.state[ego, :, 6], 0.1, atol=1e-6)  # unsmoothed heading = pose yaw
    np.testing.assert_allclose(s.state[ego, :, 2], 5.0, atol=1e-4)


def test_scene_origin_is_rounded_min_minus_margin(loaded):
    s = loaded[0]["scene-9001"]
    # kept-type annotations and ego: x min 200 (ego), y min 196 (car 0)
    np.testing.assert_allclose(s.origin, [150.0, 146.0])


def reference_ekf(x, y, heading, speed, dt, noise):
    """Single-track EKF written out step by step (the Trajectron++ recipe)."""
    x, y, heading, speed = (np.array(v, float) for v in (x, y, heading, speed))
    q = np.diag([(12 * dt) ** 2, (12 * dt) ** 2, (0.5 * dt) ** 2, (6 * dt) ** 2])
    r = np.eye(4) * noise ** 2
    p = np.eye(4)
    est = np.array([x[0], y[0], heading[0], speed[0]])
    out = [est]
    for i in range(len(x) - 1):
        px, py, ph, pv = est
        pred = np.array([px + dt * pv * math.cos(ph), py + dt * pv * math.sin(ph), ph, pv])
        a = np.eye(4)
        a[0, 2], a[0, 3] = -dt * pv * math.sin(ph), dt * math.cos(ph)
        a[1, 2], a[1, 3] = dt * pv * math.cos(ph), dt * math.sin(ph)
        pp = a @ p @ a.T + q
        k = pp @ np.linalg.inv(pp + r)
        est = pred + k @ (np.array([x[i + 1], y[i + 1], heading[i + 1], speed[i + 1]]) - pred)
        p = (np.eye(4) - k) @ pp
        out.append(est)
    return np.array(out)


def test_ekf_smoothing_matches_reference_and_is_sane(loaded):
    s = loaded[0]["scene-9001"]
    truck = agent(s, "inst0_9")
    raw = NOISY[:-1] - s.origin  # the last key frame dropped
    speed = np.hypot(np.gradient(raw[:, 0], 0.5), np.gradient(raw[:, 1], 0.5))
    ref = reference_ekf(raw[:, 0], raw[:, 1], np.zeros(T - 1), speed, 0.5, 1.0)
    np.testing.assert_allclose(s.state[truck, :, :2], ref[:, :2], atol=1e-3)
    np.testing.assert_allclose(s.state[truck, :, 6], ref[:, 2], atol=1e-5)
    assert not s.stationary[truck]
    np.testing.assert_allclose(s.state[truck, 0, :2], raw[0], atol=1e-4)  # first step = measurement
    assert np.abs(s.state[truck, :, :2] - raw).max() < 1.0  # stays near the measurements
    car = agent(s, "inst0_0")  # a noiseless constant-velocity car passes unchanged
    np.testing.assert_allclose(s.state[car, :, :2], straight(210, 196, 8, 0, T)[:-1] - s.origin, atol=1e-3)


def test_derivatives_central_and_causal(dataroot):
    causal, _ = load_nuscenes(dataroot, VERSION, "val", DataConfig(derivative="causal"), progress=False)
    s = causal[0]
    ped = agent(s, "inst2_0")
    np.testing.assert_allclose(s.state[ped, :, 2], 1.0, atol=1e-4)
    x = np.array([0.0, 1.0, 4.0, 9.0])
    np.testing.assert_allclose(derivative(x[None], 0.5, "central")[0], np.gradient(x, 0.5))
    np.testing.assert_allclose(derivative(x[None], 0.5, "causal")[0], [2.0, 2.0, 6.0, 10.0])


def test_custom_split_from_splits_json(dataroot):
    scenes, report = load_nuscenes(dataroot, VERSION, "train", DataConfig(), progress=False)
    assert [s.name for s in scenes] == ["scene-9001"] and report["dropped"]["scene_blacklisted"] == 1
    with pytest.raises(ValueError, match="no split 'test'"):
        load_nuscenes(dataroot, VERSION, "test", DataConfig(), progress=False)


def test_map_rasters_hold_the_layers(loaded):
    s = loaded[0]["scene-9001"]
    res = s.map_resolution

    def px(x, y):
        return (int((x - s.origin[0]) * res), int((y - s.origin[1]) * res))

    assert s.map_vehicle.shape[0] == 3 and s.map_vehicle.shape[1:] == s.map_pedestrian.shape[1:]
    i, j = px(250, 192)  # drivable area only
    assert s.map_vehicle[0, i, j] == 255 and s.map_pedestrian[2, i, j] == 255
    i, j = px(250, 214)  # walkway
    assert s.map_pedestrian[0, i, j] == 255 and s.map_vehicle[0, i, j] == 0
    i, j = px(303, 192)  # crossing
    assert s.map_pedestrian[1, i, j] == 255
    i, j = px(250.2, 203.25)  # road divider line
    assert s.map_vehicle[1, i - 1:i + 2, j - 1:j + 2].max() == 255
    assert s.map_vehicle.shape[1:] == (round(res * (round(260.0 + 50) - 150)), round(res * (round(214.0 + 50) - 146)))


def test_risk_table_roles_by_attribute_name(dataroot, loaded, tmp_path):
    s = loaded[0]["scene-9001"]
    assert len(s.risk_frame) == sum(len(a.frames) for a in fixture_scenes()[0].agents)
    roles = dict(zip(map(tuple, np.round(s.risk_xy[s.risk_frame == 4], 3)), s.risk_role[s.risk_frame == 4]))
    assert roles[(226.0, 196.0)] == ROLE_MOVING_VEHICLE  # car 0 at frame 4
    assert roles[(230.04, 204.0)] == ROLE_OTHER  # parked
    assert roles[(222.4, 214.0)] == ROLE_VRU  # pedestrian
    assert roles[(232.0, 212.0)] == ROLE_VRU  # bicycle with rider
    # reorder the attribute table: roles must not depend on token positions
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(dataroot, copy)
    table = copy / VERSION / "attribute.json"
    records = json.loads(table.read_text())[::-1]
    table.write_text(json.dumps(records))
    again, _ = load_nuscenes(copy, VERSION, "all", DataConfig(), with_maps=False, progress=False)
    np.testing.assert_array_equal(again[0].risk_role, s.risk_role)


def test_scene_npz_roundtrip(loaded, tmp_path):
    s = loaded[0]["scene-9001"]
    save_scene(s, tmp_path / "s.npz")
    back = load_scene(tmp_path / "s.npz")
    np.testing.assert_array_equal(back.state, s.state)
    np.testing.assert_array_equal(back.map_vehicle, s.map_vehicle)
    assert back.name == s.name and back.map_name == "tiny-town" and list(back.agent_id) == list(s.agent_id)


def test_scene_npz_packs_binary_rasters_and_keeps_others(loaded, tmp_path):
    """0/255 rasters travel as packed bits and unpack to the same uint8
    array; a raster with other values is stored as it is; a file written
    unpacked reads back the same."""
    s = loaded[0]["scene-9001"]
    assert s.map_vehicle is not None and set(np.unique(s.map_vehicle)) == {0, 255}
    save_scene(s, tmp_path / "packed.npz")
    with np.load(tmp_path / "packed.npz") as npz:
        assert "map_vehicle_bits" in npz.files and "map_vehicle" not in npz.files
    back = load_scene(tmp_path / "packed.npz")
    assert back.map_vehicle.dtype == np.uint8
    np.testing.assert_array_equal(back.map_vehicle, s.map_vehicle)
    np.testing.assert_array_equal(back.map_pedestrian, s.map_pedestrian)

    save_scene(s, tmp_path / "plain.npz", pack_maps=False)
    np.testing.assert_array_equal(load_scene(tmp_path / "plain.npz").map_vehicle, s.map_vehicle)

    grey = dataclasses.replace(s, map_vehicle=(s.map_vehicle // 2).astype(np.uint8))  # values 0 and 127
    save_scene(grey, tmp_path / "grey.npz")
    with np.load(tmp_path / "grey.npz") as npz:
        assert "map_vehicle" in npz.files and "map_vehicle_bits" not in npz.files
    np.testing.assert_array_equal(load_scene(tmp_path / "grey.npz").map_vehicle, grey.map_vehicle)

    with np.load(tmp_path / "packed.npz") as npz:  # a shape that does not match its bits is refused, not padded
        arrays = {name: npz[name] for name in npz.files}
    arrays["map_vehicle_shape"] = arrays["map_vehicle_shape"] * np.array([1, 2, 1])
    np.savez_compressed(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=r"bad.npz: map_vehicle: .* packed uint8 values for a .* raster"):
        load_scene(tmp_path / "bad.npz")


# ---------------------------------------------------------------- bad input
def small_root(tmp_path, **kwargs):
    scene = FixtureScene("scene-9003", 3, straight(200, 200, 5, 0, 3))
    return write_nuscenes_fixture(tmp_path / "root", [scene], VERSION, **kwargs)


def test_version_doubled_in_dataroot(tmp_path):
    root = small_root(tmp_path)
    with pytest.raises(ValueError, match="ends with the version folder"):
        load_nuscenes(root / VERSION, VERSION, progress=False)


def test_missing_table_and_corrupt_json(tmp_path):
    root = small_root(tmp_path)
    (root / VERSION / "visibility.json").unlink()
    with pytest.raises(FileNotFoundError, match="visibility.json"):
        load_nuscenes(root, VERSION, progress=False)
    (root / VERSION / "visibility.json").write_text("[]")
    (root / VERSION / "sample.json").write_text('[{"token": ')
    with pytest.raises(ValueError, match=r"sample\.json: corrupt JSON"):
        load_nuscenes(root, VERSION, progress=False)


@pytest.mark.parametrize("map_data,message", [
    (map_expansion(version="1.2"), "outdated"),
    (map_expansion(with_arclines=False), "arcline_path_3"),
])
def test_outdated_map_expansion(tmp_path, map_data, message):
    root = small_root(tmp_path, map_data=map_data)
    with pytest.raises(ValueError, match=message):
        load_nuscenes(root, VERSION, progress=False)


def test_unknown_location(tmp_path):
    root = small_root(tmp_path, location="nowhere-city")
    (root / "maps" / "expansion" / "nowhere-city.json").unlink()
    with pytest.raises(FileNotFoundError, match="nowhere-city.json"):
        load_nuscenes(root, VERSION, progress=False)


def test_rasteriser_equals_devkit_map_mask(loaded, dataroot):
    """Our tolerant rasteriser draws exactly what the devkit's get_map_mask draws."""
    from riskpred.data.maps import MAP_LAYERS, _layer_mask
    from riskpred.data.nuscenes import load_map

    nusc_map = load_map(dataroot, "tiny-town")
    patch_box, canvas = (250.3, 205.1, 80.0, 120.0), (240, 360)
    ours = np.stack([_layer_mask(nusc_map.explorer, layer, patch_box, canvas) for layer in MAP_LAYERS])
    geom = nusc_map.explorer.get_map_geom(patch_box, 0.0, list(MAP_LAYERS))
    theirs = nusc_map.explorer.map_geom_to_mask(geom, (0.0, 0.0, 80.0, 120.0), canvas)
    np.testing.assert_array_equal(ours, theirs)
    assert ours.sum() > 0


def test_rasteriser_survives_polygons_touching_the_patch_edge(dataroot):
    from riskpred.data.maps import _layer_mask
    from riskpred.data.nuscenes import load_map

    nusc_map = load_map(dataroot, "tiny-town")
    # the drivable area's south edge is y = 190.5: a patch whose north edge is exactly there
    patch_box = (250.0, 180.5, 20.0, 40.0)
    mask = _layer_mask(nusc_map.explorer, "drivable_area", patch_box, (60, 120))
    assert mask.shape == (60, 120)
