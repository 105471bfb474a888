"""Where a model's far-off samples come from: the spread of the first decoded
control Gaussian of every latent value, and how much prior and posterior
probability sits on the values whose spread is physically absurd.

A sampled Trajectron++ trajectory draws a latent value from the prior p(z|x)
and then, step by step, a control (vehicles: heading rate in rad/s and
acceleration in m/s^2; pedestrians: x and y velocity in m/s) from the
decoder's Gaussian, feeding each draw back into the decoder. The first step's
Gaussian depends on (x, z) alone, so it can be read exactly for each of the
K^N latent values, without sampling. A latent value whose first control has
a standard deviation of thousands of m/s^2 throws nearly every path drawn
from it hundreds of metres; the prior mass on such values is the expected share of
samples that start that way.

The posterior q(z|x,y) is what training decodes: the likelihood shapes the
decoder only at the latent values q picks for an example. Prior mass on wide
values that the posterior leaves unused is a prior that strays where the
decoder was never fitted (a weak KL term lets it), not a decoder that learned
to be unsure. Where the posterior gives them mass too, the training
likelihood says what they do: it is, at every future step, a mixture over the
latent values weighted by q, and a value's responsibility for a step (its
share of that step's likelihood) says how much of the example it explains. A
wide value that takes most of a step explains a truth the narrow values all
miss: a catch-all component.

:func:`control_spread` gives one row per (example, control);
:func:`summarize_control_spread` the means per node type, control and
standing / moving history; :func:`latent_value_spread` one row per latent
value, which names the values that are wide.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Hashable, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
import torch

from riskpred.data.batch import Batch
from riskpred.model.latent import all_one_hot
from riskpred.model.trajectron import Trajectron, future_targets
from riskpred.report.slices import STANDING_SPEED_MPS

# the decoder's two controls per dynamics model (riskpred.model.dynamics), in output order
CONTROL_NAMES = {"Unicycle": ("heading rate (rad/s)", "acceleration (m/s^2)"),
                 "SingleIntegrator": ("x velocity (m/s)", "y velocity (m/s)")}

SPREAD_COLUMNS = ("node_type", "control", "max_hist_speed", "standing", "sigma_most_likely", "sigma_max",
                  "prior_mass_wide", "posterior_mass_wide", "wide_responsibility")


@dataclass(frozen=True)
class ControlSpreadConfig:
    """What :func:`control_spread` calls wide and standing, and the draws it
    decodes the training likelihood with.

    ``wide`` is in each control's own unit and is absurd for all four: 50 m/s^2
    is five g, 50 rad/s eight turns a second, 50 m/s a walker at 180 km/h."""

    wide: float = 50.0
    standing_speed: float = STANDING_SPEED_MPS  # m/s: a history never faster than this is "standing"
    seed: int = 0  # the controls drawn and fed back when the training likelihood is decoded (same for every model)

    def __post_init__(self) -> None:
        if not self.wide > 0:
            raise ValueError(f"ControlSpreadConfig.wide: expected > 0 (the control's unit), got {self.wide}")
        if self.standing_speed < 0:
            raise ValueError(f"ControlSpreadConfig.standing_speed: expected >= 0 m/s, got {self.standing_speed}")


@dataclass
class _Readout:
    """What one batch gives a model's control-spread tables (one encoding)."""

    sigmas: torch.Tensor  # [C, B, 2] first decoded control's standard deviations per latent value
    prior: torch.Tensor  # [B, C] p(z|x)
    posterior: torch.Tensor  # [B, C] q(z|x,y)
    terms: torch.Tensor | None  # [B, F, C] log q_c + log N_c(y_t) of the training likelihood, if asked
    valid: torch.Tensor | None  # [B, F] real future steps, if asked


def _read(model: Trajectron, batch: Batch, terms: bool) -> _Readout:
    """Encode ``batch`` once (eval mode, no logit clipping, no gradients) and
    read the first-step spreads, prior and posterior of every latent value and,
    with ``terms``, the training likelihood's per-step mixture terms (their
    draws from the caller's random state)."""
    node = model.node_model(batch.node_type)
    if terms and node.cfg.latent_train_mode != "enumerate":
        raise ValueError(f"control spread: latent_train_mode={node.cfg.latent_train_mode!r} has no mixture "
                         "over the latent values; expected 'enumerate'")
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            enc = node.encode(batch)
            B = enc.x.shape[0]
            z_all = all_one_hot(node.cfg.N, node.cfg.K, device=enc.x.device, dtype=enc.x.dtype)  # [C, Z]
            y_e = node.future_encoder(enc.present_st, batch.fut_st, batch.fut_len.long())  # [B, 4 * future dim]
            log_q = node.posterior_logits(enc.x, y_e, None)  # [B, N, K]
            prior = (node.prior_logits(enc.x, None).reshape(B, -1) @ z_all.T).exp()  # [B, C]
            posterior = (log_q.reshape(B, -1) @ z_all.T).exp()
            # one step: its Gaussian does not depend on any drawn control, so the mean feedback is exact
            steps = node.decoder(enc.x, z_all[:, None].expand(-1, B, -1), enc.present_st, 1, True)
            sigmas = steps.log_sigmas[:, 0].exp().reshape(z_all.shape[0], B, 2)  # [C*B, 1, 2] -> [C, B, 2]
            mixture, valid = None, None
            if terms:
                pos = node.future_position_gmm(batch, enc, log_q, 0.0)  # [1, B, F, C]
                y, valid = future_targets(batch)
                mixture = (pos.log_pis + pos.component_log_prob(y[None]))[0]  # [B, F, C]
    finally:
        model.train(was_training)
    return _Readout(sigmas, prior, posterior, mixture, valid)


def first_step_sigmas(model: Trajectron, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first decoded control's standard deviations of every latent value,
    [C, B, 2] (C = K^N values in ``all_one_hot``'s order), beside the prior
    p(z|x) and the posterior q(z|x,y) of each value, each [B, C] (rows sum to
    1). Without dropout and without logit clipping (as in prediction); the
    posterior reads the example's future, so every example needs at least one
    future step."""
    read = _read(model, batch, terms=False)
    return read.sigmas, read.prior, read.posterior


def step_log_terms(model: Trajectron, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """The terms of the training likelihood's per-step mixture, log q(c|x,y)
    + log N_c(y_t), [B, F, C], with N_c the position Gaussian that decoding
    latent value c with drawn controls fed back gives at future step t
    (``NodeCVAE.future_position_gmm``), and which steps are real, [B, F]. Their
    logsumexp over C, summed over the real steps, is the training objective's
    per-example log-likelihood before its clip. Without dropout and logit
    clipping; the draws come from the caller's random state. Needs
    ``latent_train_mode="enumerate"`` (the eccv2020 objective, a mixture over
    all latent values)."""
    read = _read(model, batch, terms=True)
    return read.terms, read.valid


def _responsibilities(terms: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    resp = torch.softmax(terms, dim=-1)
    return torch.where(valid[..., None], resp, torch.zeros_like(resp))


def step_responsibilities(model: Trajectron, batch: Batch) -> torch.Tensor:
    """Each latent value's responsibility for each future step under the
    training likelihood (its share of that step's mixture, from
    :func:`step_log_terms`), [B, F, C]: rows sum to 1 over C on an example's
    real steps and are 0 past its ``fut_len``."""
    return _responsibilities(*step_log_terms(model, batch))


def _readouts(model: Trajectron, batches: Iterable[Batch], config: ControlSpreadConfig) -> list[tuple[Batch, _Readout]]:
    """Every batch read once with the mixture terms, their draws from ``config.seed``
    (the caller's random state is left as it was)."""
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        return [(batch, _read(model, batch, terms=True)) for batch in batches]


def control_spread(model: Trajectron, batches: Iterable[Batch],
                   config: ControlSpreadConfig = ControlSpreadConfig()) -> pd.DataFrame:
    """One row per (example, control) of ``batches``, columns
    :data:`SPREAD_COLUMNS`:

    * ``sigma_most_likely``: the first control's standard deviation for the
      arg-max latent value of p(z|x) (what ``most_likely_z`` decodes), and
      ``sigma_max`` its largest over all latent values;
    * ``prior_mass_wide``, ``posterior_mass_wide``: p(z|x) and q(z|x,y) mass
      on the latent values whose first control has a standard deviation above
      ``config.wide`` (so the mean of ``prior_mass_wide`` over examples is the
      expected share of sampled trajectories that start with such a draw);
    * ``wide_responsibility``: the largest, over the example's future steps,
      responsibility of those values together (:func:`step_responsibilities`):
      near 1 where a wide value explains a step that every narrow one misses.

    The controls drawn inside the training likelihood come from
    ``config.seed`` (the caller's random state is left as it was); the rest is
    exact."""
    return _spread_rows(model, _readouts(model, batches, config), config)


def _spread_rows(model: Trajectron, readouts: list[tuple[Batch, _Readout]],
                 config: ControlSpreadConfig) -> pd.DataFrame:
    frames = []
    for batch, read in readouts:
        names = _control_names(model, batch.node_type)
        sigmas, prior, posterior = read.sigmas, read.prior, read.posterior  # [C, B, 2], [B, C], [B, C]
        resp = _responsibilities(read.terms, read.valid)  # [B, F, C]
        wide = (sigmas > config.wide).to(prior.dtype)  # [C, B, 2]
        speed = batch.history_max_speed()  # [B] m/s
        best = prior.argmax(dim=1)  # [B]
        rows = torch.arange(prior.shape[0], device=prior.device)
        for c, name in enumerate(names):
            frames.append(pd.DataFrame({
                "node_type": batch.node_type,
                "control": name,
                "max_hist_speed": speed.cpu().numpy(),
                "standing": (speed <= config.standing_speed).cpu().numpy(),
                "sigma_most_likely": sigmas[best, rows, c].cpu().numpy(),
                "sigma_max": sigmas[..., c].amax(dim=0).cpu().numpy(),
                "prior_mass_wide": (prior * wide[..., c].T).sum(dim=1).cpu().numpy(),
                "posterior_mass_wide": (posterior * wide[..., c].T).sum(dim=1).cpu().numpy(),
                "wide_responsibility": (resp * wide[..., c].T[:, None, :]).sum(dim=-1).amax(dim=1).cpu().numpy(),
            }))
    if not frames:
        return pd.DataFrame(columns=list(SPREAD_COLUMNS))
    return pd.concat(frames, ignore_index=True)[list(SPREAD_COLUMNS)]


def summarize_control_spread(table: pd.DataFrame, config: ControlSpreadConfig = ControlSpreadConfig()
                             ) -> pd.DataFrame:
    """Per (node type, control, standing) of a :func:`control_spread` table:
    the example count, the median and 99th percentile of ``sigma_most_likely``
    and of ``sigma_max``, the share of examples (%) with any latent value above
    ``config.wide``, the mean prior and posterior mass (%) on such values, and
    the share of examples (%) with a future step that such values explain
    (``wide_responsibility`` above 0.5)."""
    flags = table.assign(any_wide=table["sigma_max"] > config.wide, explained=table["wide_responsibility"] > 0.5)
    grouped = flags.groupby(["node_type", "control", "standing"])
    out = pd.DataFrame({
        "examples": grouped.size(),
        "sigma_most_likely median": grouped["sigma_most_likely"].median(),
        "sigma_most_likely p99": grouped["sigma_most_likely"].quantile(0.99),
        "sigma_max median": grouped["sigma_max"].median(),
        "sigma_max p99": grouped["sigma_max"].quantile(0.99),
        f"examples with a value > {config.wide:g} (%)": 100.0 * grouped["any_wide"].mean(),
        "prior mass wide (%)": 100.0 * grouped["prior_mass_wide"].mean(),
        "posterior mass wide (%)": 100.0 * grouped["posterior_mass_wide"].mean(),
        "examples with a step explained by a wide value (%)": 100.0 * grouped["explained"].mean(),
    })
    return out.astype({"examples": np.int64})


def latent_value_spread(model: Trajectron, batches: Iterable[Batch],
                        config: ControlSpreadConfig = ControlSpreadConfig()) -> pd.DataFrame:
    """One row per (node type, control, latent value c in ``all_one_hot``'s
    order) over the examples of ``batches``: the median of the first control's
    standard deviation, the share of examples (%) where it exceeds
    ``config.wide``, and the mean prior and posterior probability (%) of the
    value. A latent value wide for nearly every example, with a posterior mass
    like its prior's, is a component that training keeps broad, not one it
    never visits."""
    return _value_rows(model, [(batch, _read(model, batch, terms=False)) for batch in batches], config)


def _value_rows(model: Trajectron, readouts: list[tuple[Batch, _Readout]], config: ControlSpreadConfig
                ) -> pd.DataFrame:
    sums: dict[tuple[str, str], list] = {}
    for batch, read in readouts:
        for c, name in enumerate(_control_names(model, batch.node_type)):
            parts = sums.setdefault((batch.node_type, name), [[], [], []])
            parts[0].append(read.sigmas[..., c])  # [C, B]
            parts[1].append(read.prior)
            parts[2].append(read.posterior)
    frames = []
    for (node_type, name), (sig, prior, posterior) in sums.items():
        sig, prior, posterior = torch.cat(sig, dim=1), torch.cat(prior), torch.cat(posterior)  # [C, E], [E, C]
        frames.append(pd.DataFrame({
            "node_type": node_type, "control": name, "latent_value": np.arange(sig.shape[0]),
            "sigma median": sig.median(dim=1).values.cpu().numpy(),
            wide_share_column(config): 100.0 * (sig > config.wide).to(prior.dtype).mean(dim=1).cpu().numpy(),
            "prior (%)": 100.0 * prior.mean(dim=0).cpu().numpy(),
            "posterior (%)": 100.0 * posterior.mean(dim=0).cpu().numpy(),
        }))
    if not frames:
        raise ValueError("latent_value_spread: no batches")
    return pd.concat(frames, ignore_index=True).set_index(["node_type", "control", "latent_value"]).sort_index()


def compare_control_spread(models: Mapping[Hashable, Trajectron], batches: Sequence[Batch],
                           config: ControlSpreadConfig = ControlSpreadConfig(),
                           names: Sequence[str] | None = None) -> pd.DataFrame:
    """:func:`summarize_control_spread` of each model on the same ``batches``,
    stacked with the model's key as the first index level(s) (``names`` names
    them), and a column ``wide latent values``: the values wide for more than
    half of the examples, each with that share (%), for the row's control
    ("-" where none is)."""
    parts = {}
    for key, model in models.items():
        readouts = _readouts(model, batches, config)  # each batch encoded and decoded once for both tables
        summary = summarize_control_spread(_spread_rows(model, readouts, config), config)
        share = _value_rows(model, readouts, config)[wide_share_column(config)]
        labels = {}
        for (node_type, control), rows in share.groupby(level=["node_type", "control"]):
            wide = rows[rows > 50.0]  # % of examples: wide for most of them
            labels[(node_type, control)] = ", ".join(
                f"{index[-1]} ({value:.0f} %)" for index, value in wide.items()) or "-"
        summary["wide latent values"] = [labels.get((nt, c), "-") for nt, c, _ in summary.index]
        parts[key] = summary
    if not parts:
        raise ValueError("compare_control_spread: no models")
    return pd.concat(parts, names=list(names) if names is not None else None)


def wide_share_column(config: ControlSpreadConfig) -> str:
    """The :func:`latent_value_spread` column of the share of examples above ``config.wide``."""
    return f"examples > {config.wide:g} (%)"


def _control_names(model: Trajectron, node_type: str) -> tuple[str, str]:
    dynamics = model.cfg.node_type(node_type).dynamics
    names = CONTROL_NAMES.get(dynamics)
    if names is None:
        raise ValueError(f"control_spread: no control names for dynamics {dynamics!r} "
                         f"(expected one of {sorted(CONTROL_NAMES)})")
    return names
