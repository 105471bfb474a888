"""Latent-prior diagnostics: concentration of p(z|x), clipped likelihoods and
the two most-likely errors, on hand-set priors and a tiny random model."""
import dataclasses
import json
import math

import numpy as np
import pytest
import torch
from model_factory import make_batch

from riskpred.experiments.latent import (
    DIAGNOSTIC_COLUMNS,
    LatentDiagnosticsConfig,
    latent_diagnostics,
    prior_concentration,
    summarize_latent,
)
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.training.checkpoints import checkpoint_path, load_model, save_checkpoint

pytestmark = pytest.mark.usefixtures("one_thread")


def test_prior_concentration_uniform_and_one_hot():
    K = 25
    uniform = torch.full((3, 1, K), -math.log(K))
    h, p_max = prior_concentration(uniform)
    assert torch.allclose(h, torch.full((3,), math.log(K)))
    assert torch.allclose(p_max, torch.full((3,), 1 / K))
    peaked = torch.log_softmax(torch.tensor([[[30.0] + [0.0] * (K - 1)]]), dim=-1)
    h, p_max = prior_concentration(peaked)
    assert h.item() < 1e-9 and p_max.item() == pytest.approx(1.0)
    # N variables: entropies add, the smallest of the per-variable maxima is reported
    two = torch.stack([uniform[0, 0], peaked[0, 0]])[None]  # [1, 2, K]
    h, p_max = prior_concentration(two)
    assert h.item() == pytest.approx(math.log(K)) and p_max.item() == pytest.approx(1 / K)


def _tiny_model(node_type: str, **cfg_overrides):
    cfg = dataclasses.replace(ModelConfig.int_ee_me(), **cfg_overrides)
    torch.manual_seed(0)
    return Trajectron(cfg), make_batch(cfg, node_type, B=7, seed=1)


def test_a_one_hot_prior_makes_both_most_likely_modes_agree():
    model, b = _tiny_model("PEDESTRIAN")
    head = model.node_model("PEDESTRIAN").hx_to_z
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
        head.bias[3] = 40.0  # p(z = 3 | x) ~ 1 for every example
    table = latent_diagnostics(model, [b])
    assert list(table.columns) == list(DIAGNOSTIC_COLUMNS) and len(table) == 7
    assert (table["prior_entropy"] < 1e-6).all() and (table["prior_max"] > 0.999).all()
    # the full-mixture mode is then the dominant component's mode, up to the grid step of its search
    assert (table["fde_most_likely_z"] - table["fde_full_dist_mode"]).abs().max() < 0.05
    assert model.training  # the model's mode is restored


def test_clip_below_every_step_marks_every_example_saturated():
    model, b = _tiny_model("VEHICLE", log_p_yt_xz_max=-50.0)
    table = latent_diagnostics(model, [b])
    assert table["saturated"].all()
    assert np.allclose(table["log_likelihood"].to_numpy(), -50.0 * 6)
    model, b = _tiny_model("VEHICLE")  # the released clip (6 nats): an untrained model stays far below it
    table = latent_diagnostics(model, [b])
    assert not table["saturated"].any()
    assert (table["prior_entropy"] <= math.log(25) + 1e-6).all() and (table["prior_max"] >= 1 / 25 - 1e-6).all()


def test_standing_split_and_summary():
    model, b = _tiny_model("PEDESTRIAN")
    b.max_hist_speed = torch.tensor([0.1, 0.2, 3.0, 0.5, 2.0, 0.0, 9.0])
    table = latent_diagnostics(model, [b], LatentDiagnosticsConfig(standing_speed=0.5))
    assert table["standing"].tolist() == [True, True, False, True, False, True, False]
    summary = summarize_latent(table)
    assert summary.loc[("PEDESTRIAN", True), "examples"] == 4
    assert summary.loc[("PEDESTRIAN", False), "examples"] == 3
    assert summary.loc[("PEDESTRIAN", True), "uniform_entropy"] == pytest.approx(math.log(25))


def test_bad_horizon_and_short_futures_are_refused():
    with pytest.raises(ValueError, match="horizon"):
        LatentDiagnosticsConfig(horizon=0)
    model, b = _tiny_model("PEDESTRIAN")
    b.fut_len = torch.tensor([6, 6, 3, 6, 6, 6, 6])
    with pytest.raises(ValueError, match="fewer than horizon=6"):
        latent_diagnostics(model, [b])


def test_load_run_finds_checkpoints_in_the_train_layout(tmp_path):
    model, _ = _tiny_model("PEDESTRIAN")
    config = {"model": json.loads(model.cfg.to_json())}
    run = tmp_path / "run"
    save_checkpoint(checkpoint_path(run / "checkpoints", 2), 2, model, {}, {}, [], config)
    loaded, path = load_model(run)
    assert path.name == "epoch_0002.pt"
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)
    with pytest.raises(FileNotFoundError, match="epoch_0005.pt"):
        load_model(run, epoch=5)


def test_compare_latent_stacks_models_on_the_same_examples():
    from riskpred.experiments.latent import compare_latent

    a, b = _tiny_model("PEDESTRIAN")
    torch.manual_seed(5)
    other = Trajectron(a.cfg)
    table = compare_latent({"first": a, "second": other}, [b])
    assert table.index.names == ["model", "node_type", "standing"]
    assert set(table.index.get_level_values("model")) == {"first", "second"}
    # constant velocity does not depend on the model; the priors do
    assert table.loc["first", "fde_cv"].equals(table.loc["second", "fde_cv"])
    assert not table.loc["first", "prior_entropy"].equals(table.loc["second", "prior_entropy"])


def test_diagnostics_are_seeded_and_leave_the_callers_random_state():
    model, b = _tiny_model("VEHICLE")
    torch.manual_seed(123)
    first = latent_diagnostics(model, [b])
    after = torch.rand(1)
    torch.manual_seed(123)
    torch.rand(3)  # a different caller state: the diagnostics must not depend on it
    second = latent_diagnostics(model, [b])
    assert first.equals(second)
    torch.manual_seed(123)
    latent_diagnostics(model, [b])
    assert torch.equal(torch.rand(1), after)


def test_command_reports_a_missing_run_in_one_line(tmp_path, capsys):
    from riskpred import cli

    code = cli.main(["diagnose-latent", "--run", str(tmp_path / "nowhere")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere: no checkpoint epoch_*.pt" in err[0]
