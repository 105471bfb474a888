"""Control spread of the first decoded step: exact per latent value (the same
Gaussian a sampled decode draws its first control from), and the prior and
posterior mass on the wide ones, on a tiny random model with hand-set heads."""

import numpy as np
import pandas as pd
import pytest
import torch
from model_factory import make_batch

from riskpred.experiments.control_spread import (
    SPREAD_COLUMNS,
    ControlSpreadConfig,
    compare_control_spread,
    control_spread,
    first_step_sigmas,
    latent_value_spread,
    step_log_terms,
    step_responsibilities,
    summarize_control_spread,
    wide_share_column,
)
from riskpred.model.config import ModelConfig
from riskpred.model.latent import all_one_hot
from riskpred.model.trajectron import Trajectron

pytestmark = pytest.mark.usefixtures("one_thread")


def _tiny_model(node_type: str):
    cfg = ModelConfig.int_ee_me()
    torch.manual_seed(0)
    model = Trajectron(cfg)
    return model, make_batch(cfg, node_type, B=6, seed=2)


@pytest.mark.parametrize("node_type", ["VEHICLE", "PEDESTRIAN"])
def test_first_step_sigmas_are_those_a_sampled_decode_draws_from(node_type):
    model, b = _tiny_model(node_type)
    sigmas, prior, posterior = first_step_sigmas(model, b)
    C = model.cfg.K ** model.cfg.N
    assert sigmas.shape == (C, 6, 2) and prior.shape == posterior.shape == (6, C)
    assert torch.allclose(prior.sum(1), torch.ones(6)) and torch.allclose(posterior.sum(1), torch.ones(6))
    assert not torch.allclose(prior, posterior)  # the posterior reads the future
    assert model.training  # the model's mode is restored
    node = model.node_model(node_type)
    model.eval()
    with torch.no_grad():
        enc = node.encode(b)
        z = all_one_hot(model.cfg.N, model.cfg.K)[:, None].expand(-1, 6, -1)
        # six steps with drawn controls fed back: the first step's Gaussian is still the exact one
        ctrl = node.control_gmm(enc, z, None, 6, False, 1)  # [C, B, 6, 1]
    assert torch.allclose(ctrl.sigmas[:, :, 0, 0], sigmas, rtol=1e-5, atol=0)
    assert not torch.allclose(ctrl.sigmas[:, :, 1, 0], sigmas, rtol=1e-3)


def _set_log_sigma_bias(model, node_type, value):
    head = model.node_model(node_type).decoder.proj_to_GMM_log_sigmas
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(value)


def test_every_value_wide_puts_all_mass_there_and_none_narrow():
    model, b = _tiny_model("VEHICLE")
    _set_log_sigma_bias(model, "VEHICLE", 10.0)  # sigma = e^10 ~ 22,000 for every latent value
    table = control_spread(model, [b])
    assert list(table.columns) == list(SPREAD_COLUMNS) and len(table) == 12  # 6 examples x 2 controls
    assert set(table["control"]) == {"heading rate (rad/s)", "acceleration (m/s^2)"}
    assert np.allclose(table["prior_mass_wide"], 1.0) and np.allclose(table["posterior_mass_wide"], 1.0)
    assert np.allclose(table["sigma_most_likely"], np.exp(10.0), rtol=1e-5)
    _set_log_sigma_bias(model, "VEHICLE", -3.0)
    table = control_spread(model, [b])
    assert (table["prior_mass_wide"] == 0).all() and (table["posterior_mass_wide"] == 0).all()


def test_mass_on_wide_values_is_the_sum_of_their_probabilities():
    model, b = _tiny_model("PEDESTRIAN")
    sigmas, prior, posterior = first_step_sigmas(model, b)
    wide = float(sigmas[..., 1].median())  # about half the values wide for the y velocity
    config = ControlSpreadConfig(wide=wide)
    table = control_spread(model, [b], config)
    y = table[table["control"] == "y velocity (m/s)"]
    mask = (sigmas[..., 1] > wide).T  # [B, C]
    assert 0 < mask.float().mean() < 1
    assert np.allclose(y["prior_mass_wide"], (prior * mask).sum(1).numpy(), atol=1e-6)
    assert np.allclose(y["posterior_mass_wide"], (posterior * mask).sum(1).numpy(), atol=1e-6)
    assert np.allclose(y["sigma_max"], sigmas[..., 1].amax(0).numpy())
    best = prior.argmax(1)
    assert np.allclose(y["sigma_most_likely"], sigmas[best, torch.arange(6), 1].numpy())

    per_value = latent_value_spread(model, [b, b], config)
    rows = per_value.loc[("PEDESTRIAN", "y velocity (m/s)")]
    assert len(rows) == 25
    assert np.allclose(rows[wide_share_column(config)], 100 * mask.float().mean(0).numpy(), atol=1e-4)
    assert np.allclose(rows["prior (%)"], 100 * prior.mean(0).numpy(), atol=1e-4)
    assert np.allclose(rows["posterior (%)"], 100 * posterior.mean(0).numpy(), atol=1e-4)


def test_summary_splits_standing_from_moving():
    model, b = _tiny_model("VEHICLE")
    b.max_hist_speed = torch.tensor([0.1, 3.0, 0.4, 8.0, 9.0, 0.0])
    _set_log_sigma_bias(model, "VEHICLE", 10.0)
    summary = summarize_control_spread(control_spread(model, [b]))
    assert summary.loc[("VEHICLE", "acceleration (m/s^2)", True), "examples"] == 3
    assert summary.loc[("VEHICLE", "acceleration (m/s^2)", False), "prior mass wide (%)"] == pytest.approx(100.0)
    assert summary.loc[("VEHICLE", "acceleration (m/s^2)", False), "examples with a value > 50 (%)"] == 100.0


def test_config_rejects_a_threshold_that_is_not_positive():
    with pytest.raises(ValueError, match="ControlSpreadConfig.wide"):
        ControlSpreadConfig(wide=0.0)
    with pytest.raises(ValueError, match="standing_speed"):
        ControlSpreadConfig(standing_speed=-1.0)


def test_comparison_names_the_latent_values_wide_for_most_examples():
    model, b = _tiny_model("VEHICLE")
    narrow, _ = _tiny_model("VEHICLE")
    _set_log_sigma_bias(model, "VEHICLE", 10.0)
    _set_log_sigma_bias(narrow, "VEHICLE", -3.0)
    table = compare_control_spread({("wide", 0): model, ("narrow", 0): narrow}, [b], names=["scheme", "seed"])
    table = table.sort_index()
    assert table.index.names[:2] == ["scheme", "seed"]
    labels = table.loc[("wide", 0, "VEHICLE", "acceleration (m/s^2)"), "wide latent values"]
    assert set(labels) == {", ".join(f"{c} (100 %)" for c in range(25))}
    assert set(table.loc[("narrow", 0), "wide latent values"]) == {"-"}
    # one pass per batch gives what the two tables give on their own
    alone = summarize_control_spread(control_spread(narrow, [b]))
    pd.testing.assert_frame_equal(table.loc[("narrow", 0)].drop(columns="wide latent values").sort_index(),
                                  alone.sort_index())


def test_command_prints_the_spread_and_the_wide_values(capsys, shared_data, tmp_path):
    from riskpred import cli

    released = shared_data / "trajectron_weights" / "nuscenes"
    if not (released / "trajectron_int_ee_me-12.npz").is_file():
        pytest.skip(f"the released nuScenes weights are not at {released}")
    run = tmp_path / "released"
    assert cli.main(["import-weights", "--weights", str(released / "trajectron_int_ee_me-12.npz"),
                     "--config", str(released / "trajectron_int_ee_me.config.json"), "--out", str(run)]) == 0
    capsys.readouterr()
    # a threshold under the default 50, so that the first 64 test examples have wide values on any city
    assert cli.main(["diagnose-latent", "--run", str(run), "--max-batches", "1", "--batch-size", "64",
                     "--control-spread", "--wide", "20", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "first decoded control, all 25 latent values" in out and "prior mass wide (%)" in out
    assert "latent values wide for some example:" in out and "acceleration (m/s^2)" in out
    assert cli.main(["diagnose-latent", "--run", str(run), "--control-spread", "--wide", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ControlSpreadConfig.wide: expected > 0" in err[0]


@pytest.mark.parametrize("node_type", ["VEHICLE", "PEDESTRIAN"])
def test_step_terms_are_the_mixture_the_training_likelihood_reads(node_type):
    model, b = _tiny_model(node_type)
    b.fut_len = torch.tensor([6, 6, 3, 6, 1, 6])
    node = model.node_model(node_type)
    model.eval()
    torch.manual_seed(5)
    _, parts = node.loss(b)  # eval: no dropout, no logit clip; the released clip (6 nats) is far above these
    torch.manual_seed(5)
    terms, valid = step_log_terms(model, b)
    assert terms.shape == (6, 6, 25) and valid.sum(1).tolist() == [6, 6, 3, 6, 1, 6]
    ll = (torch.logsumexp(terms, dim=-1) * valid).sum(1)
    assert (ll < 6.0 * valid.sum(1)).all()
    assert torch.allclose(ll, parts["per_example_log_likelihood"], rtol=1e-5, atol=1e-4)
    torch.manual_seed(5)
    resp = step_responsibilities(model, b)
    assert torch.allclose(resp.sum(-1), valid.float(), atol=1e-6)
    assert (resp[2, 3:] == 0).all() and (resp[4, 1:] == 0).all()


def test_a_wide_value_explains_a_truth_that_every_narrow_value_misses():
    model, b = _tiny_model("VEHICLE")
    dec = model.node_model("VEHICLE").decoder
    H = dec.rnn_cell.hidden_size
    with torch.no_grad():  # hidden unit 0 is 1 for latent value 0 and 0 for the others, at every step
        dec.initial_h.weight[0].zero_()
        dec.initial_h.bias[0] = 0.0
        dec.initial_h.weight[0, 0] = 1.0  # z is the first input; its first entry is value 0's one-hot
        dec.rnn_cell.bias_ih[H] = 50.0  # update gate of unit 0 open: the unit keeps its value
        dec.proj_to_GMM_log_sigmas.weight.zero_()
        dec.proj_to_GMM_log_sigmas.bias.fill_(-3.0)
        dec.proj_to_GMM_log_sigmas.weight[:, 0] = 20.0  # value 0: sigma = e^17, the others e^-3
    sigmas, _, _ = first_step_sigmas(model, b)
    assert (sigmas[0] > 1e6).all() and (sigmas[1:] < 0.1).all()
    b.fut = b.fut + 500.0  # the truth 700 m away from every path
    table = control_spread(model, [b])
    acc = table[table["control"] == "acceleration (m/s^2)"]
    assert np.allclose(acc["wide_responsibility"], 1.0, atol=1e-6)
    assert np.allclose(acc["posterior_mass_wide"], table["posterior_mass_wide"].iloc[:6].to_numpy())
    summary = summarize_control_spread(table)
    assert (summary["examples with a step explained by a wide value (%)"] == 100.0).all()
    none = control_spread(model, [b], ControlSpreadConfig(wide=1e9))
    assert (none["wide_responsibility"] == 0).all()
