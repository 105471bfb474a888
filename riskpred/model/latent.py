r"""Discrete latent variable z: N categorical variables of K values (N=1, K=25).

Logits come from a linear layer, reshaped to [B, N, K], made mean-zero over K
and, in training, clipped to :math:`[-c, c]` with the annealed clip value c.

Training objective terms, as Trajectron++ eccv2020:

* KL with free bits: :math:`\sum_n \max(\kappa, \frac1B \sum_b KL(q_{bn} \| p_{bn}))`,
  :math:`\kappa` = ``kl_min``, the batch mean taken *before* the clamp.
* InfoVAE mutual information of :math:`p(z|x)` over the batch:
  :math:`\sum_n H(\frac1B \sum_b p_{bn}) - \frac1B \sum_b H(p_{bn})`.

eccv2020 trains by enumerating all :math:`K^N` latent values (the decoder's
output is a mixture weighted by q); :func:`gumbel_softmax_sample` is the
relaxed sampler of the original CVAE (temperature annealed), available as
``latent_train_mode="gumbel_softmax"``.
"""
from __future__ import annotations

import itertools
from typing import Callable

import torch


def latent_logits(h: torch.Tensor, N: int, K: int, clip: float | None) -> torch.Tensor:
    """[B, N*K] -> normalised log-probabilities [B, N, K] (mean-zero, optionally
    clipped, then log-softmax)."""
    logits = h.reshape(h.shape[0], N, K)
    logits = logits - logits.mean(dim=-1, keepdim=True)
    if clip is not None:
        logits = torch.clamp(logits, min=-clip, max=clip)
    return torch.log_softmax(logits, dim=-1)


def entropy(log_p: torch.Tensor) -> torch.Tensor:
    """Entropy over the last dim: [..., K] -> [...]."""
    return -(log_p.exp() * log_p).sum(-1)


def kl_categorical(log_q: torch.Tensor, log_p: torch.Tensor) -> torch.Tensor:
    """KL(q || p) over the last dim: [..., K] -> [...]."""
    q = log_q.exp()
    return torch.where(q > 0, q * (log_q - log_p), torch.zeros_like(q)).sum(-1)


def batch_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean over the batch dim: [B, ...] -> [...]. (Data-parallel training
    passes a mean over the examples of all ranks instead.)"""
    return x.mean(dim=0)


def kl_free_bits(log_q: torch.Tensor, log_p: torch.Tensor, kl_min: float,
                 mean: Callable[[torch.Tensor], torch.Tensor] = batch_mean) -> torch.Tensor:
    """Scalar: sum over N of max(kl_min, batch-mean KL). Inputs [B, N, K]."""
    kl = mean(kl_categorical(log_q, log_p))  # mean over B -> [N]
    if kl_min > 0:
        kl = torch.clamp(kl, min=kl_min)
    return kl.sum()


def mutual_information(log_p: torch.Tensor,
                       mean: Callable[[torch.Tensor], torch.Tensor] = batch_mean) -> torch.Tensor:
    """Scalar: H(batch-mean p) - mean H(p), summed over N. Input [B, N, K]."""
    p_mean = mean(log_p.exp())  # [N, K]
    h_marginal = -(p_mean * torch.log(p_mean.clamp(min=1e-38))).sum(-1)  # [N]
    return (h_marginal - mean(entropy(log_p))).sum()


def all_one_hot(N: int, K: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Every latent value as concatenated one-hots: [K**N, N*K], first
    variable slowest (the original's enumeration order)."""
    eye = torch.eye(K, device=device, dtype=dtype)
    combos = list(itertools.product(range(K), repeat=N))
    return torch.stack([torch.cat([eye[i] for i in c]) for c in combos])


def most_likely(log_p: torch.Tensor) -> torch.Tensor:
    """One-hot of the arg-max per variable: [B, N, K] -> [B, N*K]."""
    z = torch.nn.functional.one_hot(log_p.argmax(-1), log_p.shape[-1]).to(log_p.dtype)  # [B, N, K]
    return z.reshape(z.shape[0], -1)


def sample_one_hot(log_p: torch.Tensor, num_samples: int) -> torch.Tensor:
    """Categorical samples as one-hots: [B, N, K] -> [S, B, N*K]."""
    idx = torch.distributions.Categorical(logits=log_p).sample((num_samples,))  # [S, B, N]
    z = torch.nn.functional.one_hot(idx, log_p.shape[-1]).to(log_p.dtype)  # [S, B, N, K]
    return z.reshape(num_samples, log_p.shape[0], -1)


def gumbel_softmax_sample(log_q: torch.Tensor, tau: float, num_samples: int) -> torch.Tensor:
    """Relaxed one-hot samples at temperature ``tau``: [B, N, K] -> [S, B, N*K]."""
    logits = log_q.unsqueeze(0).expand(num_samples, *log_q.shape)
    z = torch.nn.functional.gumbel_softmax(logits, tau=tau, hard=False, dim=-1)  # [S, B, N, K]
    return z.reshape(num_samples, log_q.shape[0], -1)
