"""ETH/UCY loader: frame and centring rules on a small file, sample counts on the real splits."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import load_eth_ucy
from riskpred.data.examples import ExampleBuilder

SHARED = Path(os.environ.get("RISKPRED_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
ETH_UCY = SHARED / "eth_ucy"


def write_split(root: Path, rows: list[tuple]) -> Path:
    folder = root / "zara1" / "test"
    folder.mkdir(parents=True)
    (folder / "tiny.txt").write_text("".join(f"{f:.1f}\t{i:.1f}\t{x}\t{y}\n" for f, i, x, y in rows))
    return root


def test_frames_centring_and_drops(tmp_path):
    rows = [(f, 1, 1.0 + 0.4 * k, 2.0) for k, f in enumerate(range(30, 130, 10))]  # 10 frames
    rows += [(f, 2, 5.0, 2.0 + k) for k, f in enumerate(range(50, 90, 10))]
    rows += [(70, 3, 9.0, 9.0)]  # single point: dropped
    rows += [(f, 4, 0.0, 0.0) for f in (30, 40, 70)]  # gap: dropped and counted
    root = write_split(tmp_path, rows)
    scenes, report = load_eth_ucy(root, "zara1", "test", eth_ucy_config())
    (scene,) = scenes
    assert scene.name == "zara1_test" and scene.dt == 0.4 and scene.map_vehicle is None
    xy = np.array([(x, y) for _, _, x, y in rows])
    np.testing.assert_allclose(scene.origin, xy.mean(axis=0))
    assert list(scene.agent_id) == ["1", "2"]
    assert scene.first_frame.tolist() == [0, 2] and scene.last_frame.tolist() == [9, 5]  # frame // 10 - 3
    np.testing.assert_allclose(scene.state[0, :, 0], 1.0 + 0.4 * np.arange(10) - scene.origin[0], atol=1e-5)
    np.testing.assert_allclose(scene.state[0, :, 2], 1.0, atol=1e-5)  # 0.4 m per 0.4 s
    np.testing.assert_allclose(scene.state[1, 2:6, 3], 2.5, atol=1e-5)
    np.testing.assert_allclose(scene.pos_raw[0, 0], [1.0, 2.0])
    assert report["dropped"] == {"agent_fewer_than_2_annotations": 1, "agent_gap_in_frames": 1}


def test_bad_file_names_the_path(tmp_path):
    folder = tmp_path / "eth" / "train"
    folder.mkdir(parents=True)
    (folder / "bad.txt").write_text("1\t2\t3\n4\t5\t6\n")
    with pytest.raises(ValueError, match="bad.txt: 3 columns"):
        load_eth_ucy(tmp_path, "eth", "train")
    with pytest.raises(FileNotFoundError, match="no .txt files"):
        load_eth_ucy(tmp_path, "hotel", "train")


needs_data = pytest.mark.skipif(not ETH_UCY.is_dir(), reason=f"ETH/UCY data not found at {ETH_UCY} "
                                "(set RISKPRED_SHARED_DATA)")


@needs_data
@pytest.mark.parametrize("split,train_examples,test_agents", [
    ("eth", 37796, 364), ("zara1", 35875, 2356), ("zara2", 33145, 5910)])
def test_sample_counts_per_split(split, train_examples, test_agents):
    """Training examples (>= 1 history, 12 future steps) and evaluation agents
    (>= 7 history, 12 future) as the original code (zara1: 35,875 per epoch and
    2,356 test agents; eth 364 and zara2 5,910 agents in the reference files)."""
    cfg = eth_ucy_config()
    train, _ = load_eth_ucy(ETH_UCY, split, "train", cfg)
    test, _ = load_eth_ucy(ETH_UCY, split, "test", cfg)
    assert len(ExampleBuilder(train, "PEDESTRIAN", cfg).index()) == train_examples
    assert len(ExampleBuilder(test, "PEDESTRIAN", cfg).index(min_history=7, min_future=12)) == test_agents


@needs_data
def test_reference_keys_match(tmp_path):
    """The reference predictions' (t, node) keys are examples of ours."""
    import csv
    ref = SHARED / "trajectron_weights" / "reference" / "ml_eth.csv"
    if not ref.is_file():
        pytest.skip(f"{ref} absent")
    cfg = eth_ucy_config()
    test, _ = load_eth_ucy(ETH_UCY, "eth", "test", cfg)
    index = ExampleBuilder(test, "PEDESTRIAN", cfg).index(min_history=7, min_future=12)
    ours = {(int(t), str(test[0].agent_id[a])) for t, a in zip(index.timestep, index.agent_index)}
    with open(ref) as handle:
        theirs = {(int(r["t"]), str(r["node"])) for r in csv.DictReader(handle)}
    assert theirs == ours
