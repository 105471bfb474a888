"""Annealing schedules of Trajectron++: plain functions of the step count.

The original steps its annealers *before* each training iteration, so the
value used at 0-based iteration ``i`` is ``f(i + 1)``; :class:`Annealed`
evaluates the schedules at a given annealer step ``s`` (the number of times
the annealers were stepped), and the training loop steps first, then computes
the loss.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .config import ModelConfig


def sigmoid_anneal(step: float, start: float, finish: float, center_step: float, steps_lo_to_hi: float) -> float:
    """``start + (finish - start) * sigmoid((step - center_step) / steps_lo_to_hi)``."""
    u = (step - center_step) / steps_lo_to_hi
    sig = 1.0 / (1.0 + math.exp(-u)) if u > -700 else 0.0
    return start + (finish - start) * sig


def exp_anneal(step: float, start: float, finish: float, rate: float) -> float:
    """``finish - (finish - start) * rate ** step``: from ``start`` at step 0 towards ``finish``."""
    return finish - (finish - start) * rate**step


@dataclass(frozen=True)
class Annealed:
    """Values of the annealed hyperparameters at one annealer step."""

    kl_weight: float
    temperature: float  # Gumbel-softmax temperature tau
    z_logit_clip: float | None  # None when clipping is off

    @classmethod
    def at(cls, cfg: ModelConfig, step: int) -> "Annealed":
        kl = sigmoid_anneal(
            step, cfg.kl_weight_start, cfg.kl_weight, cfg.kl_crossover, cfg.kl_crossover / cfg.kl_sigmoid_divisor
        )
        tau = exp_anneal(step, cfg.tau_init, cfg.tau_final, cfg.tau_decay_rate)
        clip = None
        if cfg.use_z_logit_clipping:
            clip = sigmoid_anneal(
                step,
                cfg.z_logit_clip_start,
                cfg.z_logit_clip_final,
                cfg.z_logit_clip_crossover,
                cfg.z_logit_clip_crossover / cfg.z_logit_clip_divisor,
            )
        return cls(kl_weight=kl, temperature=tau, z_logit_clip=clip)
