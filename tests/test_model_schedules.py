"""Annealing schedules and latent-variable terms against their formulas."""
import math

import torch
import torch.distributions as td

from riskpred.model.config import ModelConfig
from riskpred.model.latent import all_one_hot, kl_free_bits, latent_logits, mutual_information
from riskpred.model.schedules import Annealed, exp_anneal, sigmoid_anneal


def _sig(u):
    return 1 / (1 + math.exp(-u))


def test_sigmoid_and_exp_anneal_formulas():
    assert sigmoid_anneal(400, 0, 100, 400, 100) == 50.0
    assert abs(sigmoid_anneal(0, 0, 100, 400, 100) - 100 * _sig(-4)) < 1e-12
    assert abs(sigmoid_anneal(650, 0.05, 5.0, 300, 60) - (0.05 + 4.95 * _sig(350 / 60))) < 1e-12
    assert exp_anneal(0, 2.0, 0.05, 0.997) == 2.0
    assert abs(exp_anneal(100, 2.0, 0.05, 0.997) - (0.05 + 1.95 * 0.997**100)) < 1e-12


def test_annealed_values_of_the_presets():
    cfg = ModelConfig.int_ee_me()
    for step in (0, 1, 300, 400, 1000):
        a = Annealed.at(cfg, step)
        assert abs(a.kl_weight - 100 * _sig((step - 400) / 100)) < 1e-9
        assert abs(a.temperature - (0.05 - (0.05 - 2.0) * 0.997**step)) < 1e-12
        assert abs(a.z_logit_clip - (0.05 + 4.95 * _sig((step - 300) / 60))) < 1e-9
    assert Annealed.at(ModelConfig.eth_ucy(use_z_logit_clipping=False), 5).z_logit_clip is None
    for step in (0, 300, 400, 1000):  # the ETH/UCY models anneal as the nuScenes ones (their released configs)
        assert Annealed.at(ModelConfig.eth_ucy(), step) == Annealed.at(cfg, step)


def test_kl_floor_and_likelihood_clip_of_the_presets():
    g = torch.Generator().manual_seed(1)
    lq = torch.log_softmax(torch.randn(5, 1, 25, generator=g), -1)
    for cfg in (ModelConfig.int_ee_me(), ModelConfig.eth_ucy()):
        assert kl_free_bits(lq, lq, cfg.kl_min) == torch.tensor(0.07)  # free bits: KL 0 is raised to 0.07 nats
        assert cfg.log_p_yt_xz_max == 6.0  # nats: the per-step log-likelihood clip


def test_latent_logits_mean_zero_then_clipped():
    h = torch.tensor([[4.0, 0.0, -1.0]])
    lp = latent_logits(h, 1, 3, clip=0.5)
    raw = torch.tensor([[[3.0, -1.0, -2.0]]]).clamp(-0.5, 0.5)  # mean-zero then clip
    assert torch.allclose(lp, torch.log_softmax(raw, -1))


def test_kl_free_bits_and_mutual_information_match_torch():
    g = torch.Generator().manual_seed(0)
    lq = torch.log_softmax(torch.randn(7, 1, 25, generator=g), -1)
    lp = torch.log_softmax(torch.randn(7, 1, 25, generator=g), -1)
    kl_ref = td.kl_divergence(td.OneHotCategorical(logits=lq), td.OneHotCategorical(logits=lp))  # [B, N]
    assert torch.allclose(kl_free_bits(lq, lp, 0.0), kl_ref.mean(0).sum(), atol=1e-6)
    assert torch.allclose(kl_free_bits(lq, lq, 0.07), torch.tensor(0.07))  # free bits floor
    p = td.OneHotCategorical(logits=lp)
    mi_ref = (td.OneHotCategorical(probs=p.probs.mean(0)).entropy() - p.entropy().mean(0)).sum()
    assert torch.allclose(mutual_information(lp), mi_ref, atol=1e-6)


def test_all_one_hot_enumerates_every_value():
    z = all_one_hot(1, 25)
    assert torch.equal(z, torch.eye(25))
    z2 = all_one_hot(2, 3)
    assert z2.shape == (9, 6) and torch.equal(z2[5], torch.tensor([0, 1, 0, 0, 0, 1.0]))
