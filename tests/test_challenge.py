"""The nuScenes prediction challenge: the sample city's split file, riskpred
export-challenge (a tiny trained run and the constant-velocity baseline) and
riskpred score-challenge through the devkit's own metrics, on a few scenes of
the sample city (its tables cut down to them, so the devkit loads them fast)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from model_factory import make_batch

from riskpred import cli
from riskpred.data.config import nuscenes_config
from riskpred.data.nuscenes import PREDICTION_SPLIT_FILE
from riskpred.data.sample_city import build_sample_city
from riskpred.experiments import challenge
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron

pytestmark = pytest.mark.usefixtures("one_thread")

VERSION = "v1.0-sumo"
REPO = Path(__file__).resolve().parents[1]
TABLES = ("category", "attribute", "visibility", "sensor", "calibrated_sensor")  # kept whole


@pytest.fixture(scope="module")
def city() -> Path:
    return Path(build_sample_city(REPO / "cache" / "sample_city", seed=0)["dataroot"])


def _read(root: Path, table: str) -> list[dict]:
    return json.loads((root / VERSION / f"{table}.json").read_text())


def write_small_city(city: Path, out: Path, splits: dict[str, list[str]]) -> Path:
    """A dataroot holding only the city scenes named in ``splits`` (every
    table cut down to them), its maps linked, and its prediction split file
    written by the sample city's writer."""
    from riskpred.data.sample_city.prediction_split import write_prediction_split

    names = {name for scenes in splits.values() for name in scenes}
    scene = [s for s in _read(city, "scene") if s["name"] in names]
    scene_tokens, log_tokens = {s["token"] for s in scene}, {s["log_token"] for s in scene}
    sample = [s for s in _read(city, "sample") if s["scene_token"] in scene_tokens]
    sample_tokens = {s["token"] for s in sample}
    sample_data = [d for d in _read(city, "sample_data") if d["sample_token"] in sample_tokens]
    pose_tokens = {d["ego_pose_token"] for d in sample_data}
    ann = [a for a in _read(city, "sample_annotation") if a["sample_token"] in sample_tokens]
    instance_tokens = {a["instance_token"] for a in ann}
    tables = {
        "scene": scene, "sample": sample, "sample_data": sample_data, "sample_annotation": ann,
        "ego_pose": [p for p in _read(city, "ego_pose") if p["token"] in pose_tokens],
        "instance": [i for i in _read(city, "instance") if i["token"] in instance_tokens],
        "log": [log for log in _read(city, "log") if log["token"] in log_tokens],
        "map": [{**m, "log_tokens": [t for t in m["log_tokens"] if t in log_tokens]} for m in _read(city, "map")],
        **{table: _read(city, table) for table in TABLES},
    }
    (out / VERSION).mkdir(parents=True)
    for table, records in tables.items():
        (out / VERSION / f"{table}.json").write_text(json.dumps(records))
    (out / VERSION / "splits.json").write_text(json.dumps(splits))
    (out / "maps").mkdir()
    (out / "maps" / "expansion").symlink_to(city / "maps" / "expansion")
    for png in (city / "maps").glob("*.png"):
        (out / "maps" / png.name).symlink_to(png)
    write_prediction_split(out, VERSION)
    return out


def _location_scenes(city: Path, names: list[str], location: str) -> list[str]:
    logs = {log["token"] for log in _read(city, "log") if log["location"] == location}
    in_location = {s["name"] for s in _read(city, "scene") if s["log_token"] in logs}
    return [name for name in names if name in in_location]


@pytest.fixture(scope="module")
def small(city, tmp_path_factory):
    """(dataroot, cache folder) of 4 train and 3 test scenes of the city, both maps in each split."""
    splits = json.loads((city / VERSION / "splits.json").read_text())
    pick = {split: _location_scenes(city, splits[split], "sumo-downtown")[:n - 1]
            + _location_scenes(city, splits[split], "sumo-arterial")[:1] for split, n in (("train", 4), ("test", 3))}
    root = tmp_path_factory.mktemp("challenge")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RISKPRED_CACHE", str(root / "cache"))  # the small city's scene arrays stay out of cache/
        yield write_small_city(city, root / "city", pick), root


@pytest.fixture(scope="module")
def run(small):
    """A tiny run: 1 epoch on every 5th timestep of the small city's train split, in riskpred train's layout."""
    from riskpred.experiments.config import ExperimentConfig, RunConfig
    from riskpred.experiments.data import load_scenes
    from riskpred.experiments.study import train_scheme
    from riskpred.runtime.paths import atomic_write_json

    root, work = small
    scenes, _ = load_scenes(root, VERSION, "train")
    cfg = ExperimentConfig(epochs=1, train_stride=5, batch_size=64, augment=False, torch_threads=1)
    out = work / "run"
    train_scheme(RunConfig(cfg, out, progress=False), scenes, {})
    atomic_write_json(out / "config.json", {"experiment": cfg.to_dict(), "data": nuscenes_config().to_dict()})
    return out


@pytest.fixture(scope="module")
def helper(small):
    from nuscenes.prediction import PredictHelper

    from riskpred.data.nuscenes import open_nuscenes

    return PredictHelper(open_nuscenes(small[0], VERSION))


def _cli(argv: list[str], capsys) -> tuple[int, list[str], str]:
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out.strip().splitlines(), captured.err.strip()


@pytest.fixture(scope="module")
def exported(small, run):
    """(model file, constant-velocity file) of the small city's test split, written by the command."""
    root, work = small
    files = []
    for source in (["--checkpoint", str(run), "--modes", "25"], ["--constant-velocity"]):
        out = work / f"{source[0].strip('-')}.json"
        assert cli.main(["export-challenge", *source, "--dataroot", str(root), "--version", VERSION,
                         "--split", "test", "--out", str(out)]) == 0
        files.append(out)
    return files


# ------------------------------------------------------------------ the split file
def test_the_city_split_file_round_trips_through_the_devkit(city, monkeypatch):
    """``get_prediction_challenge_split`` reads the city's file; its fixed
    (official) scene lists are swapped for the city's, the only part that
    cannot know the city's scene names."""
    import nuscenes.eval.prediction.splits as devkit_splits

    splits = json.loads((city / VERSION / "splits.json").read_text())
    content = json.loads((city / PREDICTION_SPLIT_FILE).read_text())
    assert set(content) == {name for names in splits.values() for name in names}  # every scene has its entry
    for split in ("train", "test"):
        monkeypatch.setattr(devkit_splits, "create_splits_scenes", lambda s=split: {"val": splits[s]})
        devkit = devkit_splits.get_prediction_challenge_split("val", dataroot=str(city))
        ours = challenge.challenge_split(city, VERSION, split)
        assert devkit == ours and len(ours) > 1000
        assert all(len(token.split("_")) == 2 for token in ours) and len(set(ours)) == len(ours)
    manifest = json.loads((city / "sample_city_manifest.json").read_text())
    assert manifest["prediction_challenge_agents"]["test"] == len(challenge.challenge_split(city, VERSION, "test"))


def test_the_split_holds_exactly_the_devkit_rule(small, helper, city):
    """Every vehicle annotation with 2 s of past and 6 s of future by the
    devkit's helper is listed, nothing else; the writer gives the same entries
    on the cut-down tables as on the whole city."""
    root, _ = small
    ours = json.loads((root / PREDICTION_SPLIT_FILE).read_text())
    full = json.loads((city / PREDICTION_SPLIT_FILE).read_text())
    assert ours == {name: full[name] for name in ours}
    listed = {token for tokens in ours.values() for token in tokens}
    expected, kinds = set(), set()
    for ann in helper.data.sample_annotation:
        past = helper.get_past_for_agent(ann["instance_token"], ann["sample_token"], 2, in_agent_frame=False)
        future = helper.get_future_for_agent(ann["instance_token"], ann["sample_token"], 6, in_agent_frame=False)
        if ann["category_name"].startswith("vehicle.") and len(past) == 4 and len(future) == 12:
            expected.add(f"{ann['instance_token']}_{ann['sample_token']}")
            kinds.add(ann["category_name"])
    assert listed == expected and len(listed) > 100 and "vehicle.car" in kinds


# ------------------------------------------------------------------ the model's modes
@pytest.mark.parametrize("node_type", ["VEHICLE", "PEDESTRIAN"])
def test_the_top_mode_is_most_likely_z(node_type):
    cfg = ModelConfig.int_ee_me()
    torch.manual_seed(3)
    model = Trajectron(cfg)
    batch = make_batch(cfg, node_type, B=6, seed=2)
    positions, probabilities = model.predict_modes(batch, 12)
    assert positions.shape == (25, 6, 12, 2) and probabilities.shape == (6, 25)
    torch.testing.assert_close(probabilities.sum(1), torch.ones(6))
    top = positions[probabilities.argmax(1), torch.arange(6)]  # [B, T, 2]
    torch.testing.assert_close(top, model.predict(batch, 12, mode="most_likely_z")[0], atol=1e-5, rtol=0)
    assert (positions - top[None]).abs().amax(dim=(2, 3)).gt(1e-3).sum() >= 6 * 20  # the other modes differ


# ------------------------------------------------------------------ export
def test_export_writes_the_split_pairs_riskpred_builds(small, run, exported, helper):
    root, _ = small
    pairs = challenge.challenge_split(root, VERSION, "test")
    model_records, cv_records = (json.loads(path.read_text()) for path in exported)
    keys = [f"{r['instance']}_{r['sample']}" for r in model_records]
    assert keys == [f"{r['instance']}_{r['sample']}" for r in cv_records]
    assert keys == [p for p in pairs if p in set(keys)]  # the split's order, no pair twice
    left_out = [p for p in pairs if p not in set(keys)]
    assert 0 < len(left_out) < len(pairs) / 2
    for pair in left_out:  # riskpred drops parked vehicles and cycles (Trajectron++'s rule), nothing else here
        instance, sample = pair.split("_")
        ann = helper.get_sample_annotation(instance, sample)
        names = {helper.data.get("attribute", t)["name"] for t in ann["attribute_tokens"]}
        assert "vehicle.parked" in names or ann["category_name"] in ("vehicle.bicycle", "vehicle.motorcycle")
    for record in model_records:
        prediction, probabilities = np.array(record["prediction"]), np.array(record["probabilities"])
        assert prediction.shape == (25, 12, 2) and np.all(np.diff(probabilities) <= 0)
        assert abs(probabilities.sum() - 1) < 1e-6
    for record in cv_records:
        assert np.shape(record["prediction"]) == (1, 12, 2) and record["probabilities"] == [1.0]
    # global frame: the constant-velocity step 0.5 s ahead lies near the truth
    first = [np.linalg.norm(np.array(r["prediction"][0][0])
                            - helper.get_future_for_agent(r["instance"], r["sample"], 6, in_agent_frame=False)[0])
             for r in cv_records]
    assert np.median(first) < 0.5


def test_the_exported_top_mode_is_most_likely_z_in_the_global_frame(small, run, exported):
    from riskpred.data.examples import ExampleBuilder
    from riskpred.data.nuscenes import open_nuscenes
    from riskpred.experiments.data import load_scenes
    from riskpred.training.checkpoints import load_model

    root, _ = small
    model, _ = load_model(run)
    scenes, _ = load_scenes(root, VERSION, "test")
    frames = challenge.sample_frames(open_nuscenes(root, VERSION))
    examples = challenge.challenge_examples(challenge.challenge_split(root, VERSION, "test"), scenes, frames,
                                            nuscenes_config())
    batch = ExampleBuilder(scenes, "VEHICLE", nuscenes_config()).build(examples.index.take(np.arange(20)))
    ml = model.predict(batch, 12, mode="most_likely_z")[0].double().numpy()  # [B, 12, 2] scene frame
    origin = np.stack([scenes[k].origin for k in examples.index.scene_index[:20]])
    records = json.loads(exported[0].read_text())[:20]
    top = np.array([r["prediction"][0] for r in records])
    np.testing.assert_allclose(top, ml + origin[:, None], atol=2e-3)


# ------------------------------------------------------------------ scoring
def test_scores_through_the_devkit_side_by_side(small, exported, helper, capsys):
    root, work = small
    scores = {}
    for path in exported:
        out = work / f"{path.stem}_metrics.json"
        code, lines, err = _cli(["score-challenge", "--predictions", str(path), "--dataroot", str(root),
                                 "--version", VERSION, "--out", str(out)], capsys)
        assert code == 0, err
        assert any(line.startswith("OffRoadRate") and "not computed" in line and "sumo-downtown" in line
                   for line in lines)
        assert any("riskpred road_violation_rate" in line and "not the devkit's OffRoadRate" in line
                   for line in lines)
        scores[path.stem] = json.loads(out.read_text())
        assert json.loads(lines[-1])["metrics"] == scores[path.stem]["metrics"]
    model, cv = scores["checkpoint"]["metrics"], scores["constant-velocity"]["metrics"]
    names = [f"{m}_{k}" for m in ("MinADEK", "MinFDEK", "MissRateTopK_2") for k in (1, 5, 10)]
    assert sorted(model) == sorted(cv) == sorted(names)
    assert all(np.isfinite(v) for v in [*model.values(), *cv.values()])
    for metric in ("MinADEK", "MinFDEK", "MissRateTopK_2"):
        assert model[f"{metric}_1"] >= model[f"{metric}_5"] >= model[f"{metric}_10"]
        assert model[f"{metric}_1"] > model[f"{metric}_10"] or metric == "MissRateTopK_2"
        assert cv[f"{metric}_1"] == cv[f"{metric}_5"] == cv[f"{metric}_10"]  # one mode: the devkit repeats it
    assert 0.5 < cv["MinADEK_1"] < model["MinADEK_1"]  # one epoch on a few examples does not beat the baseline
    assert 0 <= cv["MissRateTopK_2_1"] <= 1 and cv["MinFDEK_1"] > cv["MinADEK_1"]
    # the devkit's MinADEK_1 of the baseline is the mean Euclidean error against the helper's future
    records = json.loads(exported[1].read_text())
    ade = np.mean([np.linalg.norm(np.array(r["prediction"][0]) - helper.get_future_for_agent(
        r["instance"], r["sample"], 6, in_agent_frame=False), axis=1).mean() for r in records])
    assert cv["MinADEK_1"] == pytest.approx(ade, rel=1e-9)
    for result in scores.values():
        off_road = result["off_road_rate"]
        assert off_road["requested"] and not off_road["computed"] and "boston-seaport" in off_road["reason"]
        riskpred = result["riskpred_road_violation"]
        assert 0 <= riskpred["road_violation_rate"] <= 1 and set(riskpred["by_map"]) == {"sumo-downtown",
                                                                                           "sumo-arterial"}
    assert scores["constant-velocity"]["riskpred_road_violation"]["road_violation_rate"] < 0.5


def test_riskpred_road_violation_separates_road_from_off_road(small, helper):
    """The rate is 0 for the ground truth (vehicles drive on roads) and 1 for
    trajectories moved 500 m off the map's roads."""
    from riskpred.experiments.challenge_scoring import riskpred_road_violation

    root, _ = small
    records = []
    for pair in challenge.challenge_split(root, VERSION, "test")[::10]:
        instance, sample = pair.split("_")
        truth = helper.get_future_for_agent(instance, sample, 6, in_agent_frame=False)
        ann = helper.get_sample_annotation(instance, sample)
        names = {helper.data.get("attribute", t)["name"] for t in ann["attribute_tokens"]}
        if "vehicle.parked" not in names:
            records.append({"instance": instance, "sample": sample, "prediction": [truth.tolist()],
                            "probabilities": [1.0]})
    assert riskpred_road_violation(records, helper)["road_violation_rate"] < 0.05
    away = [{**r, "prediction": [(np.array(r["prediction"][0]) + [0.0, -500.0]).tolist()]} for r in records]
    assert riskpred_road_violation(away, helper)["road_violation_rate"] == 1.0


# ------------------------------------------------------------------ bad input
def _score(path: Path, root: Path, capsys, out: Path) -> tuple[int, str]:
    code, _, err = _cli(["score-challenge", "--predictions", str(path), "--dataroot", str(root), "--version",
                         VERSION, "--out", str(out)], capsys)
    return code, err


def test_bad_predictions_are_one_line_naming_the_file_and_field(small, exported, tmp_path, capsys):
    root, _ = small
    good = json.loads(exported[1].read_text())
    record = good[0]
    cases = {
        "missing": (None, "predictions file not found"),
        "not_json": ("{oops", "not a readable JSON file"),
        "not_a_list": ({"instance": "x"}, "expected a JSON list"),
        "no_field": ([{k: v for k, v in record.items() if k != "probabilities"}], "field 'probabilities' missing"),
        "flat": ([{**record, "prediction": record["prediction"][0]}], "prediction must have three dimensions"),
        "ragged": ([{**record, "prediction": [[[1.0, 2.0], [3.0]]]}], "record 0"),
        "short": ([{**record, "prediction": [record["prediction"][0][:6]]}], "field 'prediction' has 6 positions"),
        "sample": ([{**record, "sample": "f" * 32}], "field 'sample': unknown sample token"),
        "instance": ([{**record, "instance": "f" * 32}], "field 'instance': instance"),
        "twice": ([record, record], "record 1 repeats the (instance, sample) pair of record 0"),
    }
    out = tmp_path / "metrics.json"
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.json"
        if content is not None:
            path.write_text(content if isinstance(content, str) else json.dumps(content))
        code, err = _score(path, root, capsys, out)
        assert code == 2 and len(err.splitlines()) == 1, (name, err)
        assert str(path) in err and message in err, (name, err)
        assert not out.exists()


def test_export_refuses_a_split_riskpred_builds_nothing_of(small, run, exported, monkeypatch, tmp_path, capsys):
    root, _ = small
    kept = {f"{r['instance']}_{r['sample']}" for r in json.loads(exported[1].read_text())}
    left_out = [p for p in challenge.challenge_split(root, VERSION, "test") if p not in kept]
    monkeypatch.setattr(challenge, "challenge_split", lambda *_args: left_out)
    out = tmp_path / "none.json"
    code, _, err = _cli(["export-challenge", "--constant-velocity", "--dataroot", str(root), "--version", VERSION,
                         "--split", "test", "--out", str(out)], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and not out.exists()
    assert f"riskpred builds no example for any of its {len(left_out)} challenge pair(s)" in err
    monkeypatch.undo()
    for extra, message in ((["--split", "nowhere"], "--split nowhere: no such split"),
                           (["--split", "test", "--modes", "26"], "--modes: expected 1 .. 25"),
                           (["--split", "test", "--modes", "0"], "--modes: expected 1 .. 25")):
        code, _, err = _cli(["export-challenge", "--checkpoint", str(run), "--dataroot", str(root), "--version",
                             VERSION, "--out", str(out), *extra], capsys)
        assert code == 2 and message in err and not out.exists(), (extra, err)


def test_a_dataroot_without_the_split_file_is_one_line(tmp_path):
    (tmp_path / VERSION).mkdir()
    (tmp_path / VERSION / "splits.json").write_text(json.dumps({"test": ["scene-9001"]}))
    with pytest.raises(FileNotFoundError, match="prediction_scenes.json: prediction-challenge split file not found"):
        challenge.challenge_split(tmp_path, VERSION, "test")
    (tmp_path / PREDICTION_SPLIT_FILE).parent.mkdir(parents=True)
    (tmp_path / PREDICTION_SPLIT_FILE).write_text(json.dumps(["not", "an", "object"]))
    with pytest.raises(ValueError, match="prediction_scenes.json: expected a JSON object"):
        challenge.challenge_split(tmp_path, VERSION, "test")


def test_scores_table_labels_riskpreds_road_rate_as_its_own(small, exported):
    """The book's table of scored exports: the package's export and score give the
    command's records and metrics, and the road-violation column names itself riskpred's."""
    from riskpred.experiments.challenge import export
    from riskpred.experiments.challenge_scoring import score, scores_table

    root, _ = small
    cv = export(root, VERSION, "test")  # no checkpoint: constant velocity
    assert cv.records == json.loads(exported[1].read_text()) and cv.modes == 1 and cv.trained_steps is None
    table = scores_table({"constant velocity": score(cv.records, root, VERSION)})
    column = "riskpred road-violation rate (not the devkit's)"
    assert list(table.index) == ["constant velocity"] and column in table.columns
    assert table.loc["constant velocity", "records"] == len(cv.records)
    assert "OffRoadRate" not in table.columns


def test_missing_split_file_is_one_line_and_none_when_present(small, tmp_path):
    from riskpred.experiments.challenge import missing_split_file

    root, _ = small
    assert missing_split_file(root) is None
    line = missing_split_file(tmp_path)
    assert line.startswith(str(tmp_path / "maps" / "prediction" / "prediction_scenes.json")) and "\n" not in line
