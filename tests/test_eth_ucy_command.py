"""`riskpred eth-ucy` end to end on a small cut of the real zara1 split: it
trains, resumes, evaluates under both history rules and writes the files
the validation chapter reads."""
from __future__ import annotations

import dataclasses
import json
import shlex

import numpy as np
import pandas as pd
import pytest
import torch

from riskpred import cli
from riskpred.experiments.config import EthUcyRunConfig
from riskpred.experiments.eth_ucy_run import evaluate_split, published_row, training_data
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.report.validation import validation_table
from riskpred.schema.eth_ucy import HISTORY_RULES, METRIC_KEYS
from riskpred.training.checkpoints import load_checkpoint


def _cut(src, dst, frames: int) -> None:
    """The first ``frames`` annotated frames (frame_id < 10 * frames) of a file."""
    lines = [line for line in src.read_text().splitlines()
             if line.strip() and float(line.split("\t")[0]) < 10 * frames]
    dst.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def small_root(shared_data, tmp_path_factory):
    root = tmp_path_factory.mktemp("eth_ucy_cut")
    for data_class, names, frames in (("train", ["crowds_zara02_train.txt"], 60), ("test", ["crowds_zara01.txt"], 60)):
        folder = root / "zara1" / data_class
        folder.mkdir(parents=True)
        for name in names:
            _cut(shared_data / "eth_ucy" / "zara1" / data_class / name, folder / name, frames)
    return root


def test_eth_ucy_trains_resumes_and_writes_metrics(small_root, tmp_path, capsys, one_thread):
    out = tmp_path / "run"
    base = ["eth-ucy", "--scene", "zara1", "--eth-ucy-root", str(small_root), "--kde-samples", "20",
            "--out", str(out)]
    assert cli.main(base + ["--epochs", "1"]) == 0
    first = json.loads((out / "metrics.json").read_text())
    assert first["epochs"] == 1 and len(first["epoch_losses"]) == 1
    assert cli.main(base + ["--epochs", "2"]) == 0  # resumes: one more epoch, not two
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["epochs"] == 2 and set(METRIC_KEYS) <= set(last)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs"] == 2 and len(metrics["epoch_losses"]) == 2
    assert metrics["epoch_losses"][0] == pytest.approx(first["epoch_losses"][0])
    segments = metrics["training_segments"]  # one per invocation, each with its commit and machine
    assert [(s["first_epoch"], s["last_epoch"]) for s in segments] == [(1, 1), (2, 2)]
    assert all(s["commit"] == metrics["commit"] and s["torch_threads"] == 1 and s["world_size"] == 1
               and s["device"] == "cpu" for s in segments)
    assert segments[0]["started_utc"] <= segments[1]["started_utc"]
    assert [s["command"] for s in segments] == [shlex.join(["riskpred", *base, "--epochs", e]) for e in "12"]
    assert metrics["command"] == segments[1]["command"]
    state = load_checkpoint(out / "checkpoints" / "checkpoints" / "epoch_0002.pt")
    assert state["data"] == training_data(EthUcyRunConfig(scene="zara1")) and state["data"]["scene"] == "zara1"
    # the folder was trained with the central derivative: continuing it with the causal one is refused
    assert cli.main(base + ["--epochs", "3", "--derivative", "causal"]) == 2
    assert "\n  derivative: 'central' -> 'causal'\n" in capsys.readouterr().err
    assert json.loads((out / "metrics.json").read_text()) == metrics  # the refused call wrote nothing
    # the same command on a folder trained to its epochs trains nothing and evaluates as the run did
    # (how a run committed at its last epoch with its evaluation unfinished is continued)
    assert cli.main(base + ["--epochs", "2"]) == 0
    again = json.loads((out / "metrics.json").read_text())
    assert again["training_segments"] == segments and again["epoch_losses"] == metrics["epoch_losses"]
    for rule, values in metrics["rules"].items():  # all but the evaluation's wall-clock seconds
        assert {k: v for k, v in again["rules"][rule].items() if k != "seconds"} == \
            {k: v for k, v in values.items() if k != "seconds"}, rule
    assert sorted(p.name for p in (out / "checkpoints" / "checkpoints").glob("epoch_*.pt")) == \
        ["epoch_0001.pt", "epoch_0002.pt"]
    full, original = metrics["rules"]["full_history"], metrics["rules"]["original_rule"]
    assert full["min_history"] == 7 and original["min_history"] == 1
    assert original["agents"] > full["agents"] > 0  # the original rule admits agents with a short history
    assert full["most_likely_mode"] == "full_dist_mode"
    for key in METRIC_KEYS:
        assert metrics[key] == full[key]
    assert 0 < full["best_of_20_ade"] <= full["ml_ade"] * 1.5 and full["best_of_20_fde"] > 0
    assert metrics["published"] == published_row("zara1") and metrics["published"]["ml_fde"] == 0.79
    assert len(metrics["commit"] or "") in (0, 40)
    table = pd.read_csv(out / "per_agent_full_history.csv")
    assert len(table) == full["agents"] and {"ade", "fde", "ade_best", "fde_best", "kde_nll"} <= set(table)
    assert (table["history_steps"] == 7).all() and metrics["shared_evaluation"] is True
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["scene"] == "zara1" and config["data"]["derivative"] == "central"
    assert config["train"]["learning_rate"] == 0.001 and config["history_rules"]["full_history"] == 7
    rows = validation_table(tmp_path)
    assert len(rows) == 2 * len(METRIC_KEYS) and set(rows["rule"]) == {"full_history", "original_rule"}

    # --checkpoint evaluates a trained model without training, exactly as the run evaluated it (same seed)
    assert cli.main(base[:-1] + [str(tmp_path / "evaluated"), "--checkpoint", str(out)]) == 0
    evaluated = json.loads((tmp_path / "evaluated" / "metrics.json").read_text())
    assert evaluated["epochs"] == 2 and evaluated["epoch_losses"] == []
    assert evaluated["checkpoint"].endswith("epoch_0002.pt")
    for rule in ("full_history", "original_rule"):
        for key in METRIC_KEYS:
            assert evaluated["rules"][rule][key] == metrics["rules"][rule][key], (rule, key)
    assert json.loads((tmp_path / "evaluated" / "config.json").read_text())["train"] is None
    # a run folder records its derivative: evaluating it with the other one is refused in one line
    assert cli.main(base[:-1] + [str(tmp_path / "wrong"), "--checkpoint", str(out), "--derivative", "causal"]) == 2
    assert "trained with derivative 'central'" in capsys.readouterr().err


def test_eth_ucy_run_config_rejects_bad_values():
    with pytest.raises(ValueError, match="scene"):
        EthUcyRunConfig(scene="zara3")
    with pytest.raises(ValueError, match="derivative"):
        EthUcyRunConfig(scene="eth", derivative="forward")
    with pytest.raises(ValueError, match="kde_samples"):
        EthUcyRunConfig(scene="eth", kde_samples=2)


def test_eth_ucy_command_reports_a_missing_split(tmp_path, capsys):
    assert cli.main(["eth-ucy", "--scene", "eth", "--eth-ucy-root", str(tmp_path), "--epochs", "1",
                     "--out", str(tmp_path / "o")]) == 2
    assert "no .txt files" in capsys.readouterr().err


def test_shared_evaluation_pass_gives_each_rule_the_agents_and_errors_of_its_own_pass(small_root, one_thread):
    """The shared pass is only valid if an agent's input does not depend on the
    history rule: then the subset of the loosest pass holds the same agents and
    the same most-likely errors as a pass of its own."""
    torch.manual_seed(3)
    model = Trajectron(ModelConfig.eth_ucy()).eval()
    cfg = EthUcyRunConfig(scene="zara1", kde_samples=20)
    shared = evaluate_split(model, cfg, small_root, progress=False)
    separate = evaluate_split(model, dataclasses.replace(cfg, shared_evaluation=False), small_root, progress=False)
    keys = ["scene", "t", "node"]
    for rule, min_history in HISTORY_RULES.items():
        a = shared[rule][0].sort_values(keys).reset_index(drop=True)
        b = separate[rule][0].sort_values(keys).reset_index(drop=True)
        assert len(a) > 0 and a[keys].equals(b[keys]), rule
        assert (a["history_steps"] >= min_history).all() and a["history_steps"].equals(b["history_steps"])
        for col in ("ade", "fde", "pred_x_last", "pred_y_last"):
            np.testing.assert_allclose(a[col], b[col], rtol=0, atol=1e-5, err_msg=f"{rule} {col}")
        assert np.isfinite(a[["ade_best", "fde_best"]].to_numpy()).all()
    assert shared["original_rule"][1] == shared["full_history"][1]  # one pass, one time
    assert len(shared["original_rule"][0]) > len(shared["full_history"][0])


def test_eth_ucy_evaluates_the_released_weights(shared_data, small_root, tmp_path, capsys, one_thread):
    weights = shared_data / "trajectron_weights" / "eth_ucy"
    assert cli.main(["import-weights", "--weights", str(weights / "zara1_attention_radius_3-100.npz"),
                     "--config", str(weights / "zara1_attention_radius_3.config.json"),
                     "--out", str(tmp_path / "released")]) == 0
    assert cli.main(["eth-ucy", "--scene", "zara1", "--eth-ucy-root", str(small_root), "--kde-samples", "20",
                     "--checkpoint", str(tmp_path / "released"), "--out", str(tmp_path / "out")]) == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["epochs"] == 100 and not (tmp_path / "out" / "checkpoints").exists()  # nothing trained
    assert 0 < metrics["best_of_20_fde"] < metrics["ml_fde"] < 2.0  # a trained model on its own held-out scene


def test_most_likely_only_evaluation_gives_the_full_evaluations_most_likely_errors(shared_data, small_root,
                                                                                   tmp_path, one_thread):
    """--best-of 0 --kde-samples 0: the per-agent most-likely table of the full
    evaluation, with no sampled columns, and NaN for the sampled metrics."""
    weights = shared_data / "trajectron_weights" / "eth_ucy"
    assert cli.main(["import-weights", "--weights", str(weights / "zara1_attention_radius_3-100.npz"),
                     "--config", str(weights / "zara1_attention_radius_3.config.json"),
                     "--out", str(tmp_path / "released")]) == 0
    common = ["eth-ucy", "--scene", "zara1", "--eth-ucy-root", str(small_root),
              "--checkpoint", str(tmp_path / "released")]
    assert cli.main(common + ["--kde-samples", "20", "--out", str(tmp_path / "full")]) == 0
    assert cli.main(common + ["--best-of", "0", "--kde-samples", "0", "--out", str(tmp_path / "ml")]) == 0
    for rule in HISTORY_RULES:
        full = pd.read_csv(tmp_path / "full" / f"per_agent_{rule}.csv")
        ml = pd.read_csv(tmp_path / "ml" / f"per_agent_{rule}.csv")
        assert not {"ade_best", "fde_best", "kde_nll"} & set(ml.columns)
        pd.testing.assert_frame_equal(ml, full[ml.columns])
    metrics = json.loads((tmp_path / "ml" / "metrics.json").read_text())
    assert metrics["ml_fde"] == json.loads((tmp_path / "full" / "metrics.json").read_text())["ml_fde"]
    assert all(np.isnan(metrics[k]) for k in ("best_of_20_ade", "best_of_20_fde", "kde_nll"))
    with pytest.raises(ValueError, match="or both 0"):
        EthUcyRunConfig(scene="eth", best_of=0)


def test_eth_ucy_checkpoint_must_be_an_eth_ucy_model(tmp_path, capsys):
    assert cli.main(["eth-ucy", "--scene", "eth", "--checkpoint", str(tmp_path / "none"),
                     "--out", str(tmp_path / "o")]) == 2
    assert "none: no checkpoint epoch_*.pt" in capsys.readouterr().err


def test_a_model_of_another_step_is_refused_for_eth_ucy():
    from riskpred.experiments.eth_ucy_eval import require_eth_ucy_model

    require_eth_ucy_model(Trajectron(ModelConfig.eth_ucy()), "ok")
    with pytest.raises(ValueError, match=r"here: not an ETH/UCY model .* at dt 0\.5"):
        require_eth_ucy_model(Trajectron(dataclasses.replace(ModelConfig.eth_ucy(), dt=0.5)), "here")
