"""The weighted loss: weights enter the log-likelihood only; overfitting one batch."""
from dataclasses import replace

import pytest
import torch
from model_factory import make_batch

from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron

pytestmark = pytest.mark.usefixtures("one_thread")


def _loss(model, batch, seed=3):
    torch.manual_seed(seed)  # the decoder samples its feedback controls
    return model.loss(batch)


def test_zero_weight_removes_the_examples_likelihood_gradient():
    cfg = ModelConfig.eth_ucy()
    torch.manual_seed(0)
    model = Trajectron(cfg).eval()
    b = make_batch(cfg, "PEDESTRIAN", B=5)
    fut = b.fut.clone().requires_grad_(True)  # the unstandardised future enters only the likelihood
    w = torch.tensor([1.0, 0.0, 1.0, 2.0, 1.0])
    loss, _ = _loss(model, replace(b, fut=fut, weight=w))
    loss.backward()
    g = fut.grad.abs().sum(dim=(1, 2))
    assert g[1] == 0 and bool((g[[0, 2, 3, 4]] > 0).all())
    # parameter gradients: the zero-weight example's future can be anything
    other = b.fut.clone()
    other[1] += 100.0
    model.zero_grad()
    _loss(model, replace(b, weight=w))[0].backward()
    g1 = [p.grad.clone() for p in model.parameters() if p.grad is not None]
    model.zero_grad()
    _loss(model, replace(b, fut=other, weight=w))[0].backward()
    g2 = [p.grad.clone() for p in model.parameters() if p.grad is not None]
    assert all(torch.allclose(a, c, atol=1e-6) for a, c in zip(g1, g2))


@pytest.mark.parametrize("norm", ["batch", "weights"])
def test_weights_scale_only_the_log_likelihood(norm):
    cfg = ModelConfig.eth_ucy(loss_normalisation=norm)
    torch.manual_seed(0)
    model = Trajectron(cfg).eval()
    b = make_batch(cfg, "PEDESTRIAN", B=6)
    w = torch.tensor([0.5, 1.0, 3.0, 0.0, 1.0, 2.0])
    loss_w, parts_w = _loss(model, replace(b, weight=w))
    loss_1, parts_1 = _loss(model, b)  # weight None -> ones
    ll = parts_1["per_example_log_likelihood"]
    assert torch.allclose(parts_w["per_example_log_likelihood"], ll)
    denom = 6.0 if norm == "batch" else float(w.sum())
    assert torch.allclose(parts_w["log_likelihood"], (w * ll).sum() / denom, atol=1e-5)
    assert torch.allclose(parts_1["log_likelihood"], ll.mean(), atol=1e-5)
    # KL and MI do not depend on the weights
    assert torch.equal(parts_w["kl"], parts_1["kl"]) and torch.equal(parts_w["mutual_info_p"], parts_1["mutual_info_p"])
    kl_w = parts_w["kl_weight"]
    assert torch.allclose(loss_w, -(parts_w["log_likelihood"] - kl_w * parts_w["kl"] + parts_w["mutual_info_p"]))


def test_loglik_is_clipped_at_six_per_step():
    cfg = ModelConfig.eth_ucy(log_p_yt_xz_max=-50.0)  # a clip every step hits
    torch.manual_seed(0)
    model = Trajectron(cfg).eval()
    _, parts = _loss(model, make_batch(cfg, "PEDESTRIAN", B=4))
    assert torch.allclose(parts["per_example_log_likelihood"], torch.full((4,), -50.0 * cfg.prediction_horizon))


def test_model_overfits_one_small_batch():
    """150 Adam steps on six examples: the log-likelihood rises by more than 10
    nats (the mean of the last ten steps against the first, since single steps
    of this tiny batch swing by several nats) and the most-likely ADE falls
    below half. The learning rate is low enough that float rounding (another
    convolution algorithm, another thread count) does not change the outcome."""
    cfg = ModelConfig.int_ee_me()
    torch.manual_seed(0)
    model = Trajectron(cfg)
    b = make_batch(cfg, "VEHICLE", B=6, seed=1)
    opt = torch.optim.Adam(model.parameters(), lr=0.002)

    def ade():
        pred = model.predict(b, cfg.prediction_horizon, mode="most_likely_z")[0]
        return float((pred - b.fut).norm(dim=-1).mean())

    ade0 = ade()
    log_likelihoods = []
    for _ in range(150):
        model.step_annealers("VEHICLE")
        opt.zero_grad()
        loss, parts = model.loss(b)
        loss.backward()
        opt.step()
        log_likelihoods.append(float(parts["log_likelihood"]))
    first, last = log_likelihoods[0], sum(log_likelihoods[-10:]) / 10
    assert last > first + 10, (first, last)
    assert ade() < 0.5 * ade0, (ade0, ade())
