r"""Trajectron++ (Salzmann et al., ECCV 2020): a CVAE per node type.

Encoder x = [edge influence (attention over edge types), node history,
map encoding (VEHICLE)]. Latent z: one categorical of K=25 values, prior
p(z|x) and posterior q(z|x,y) (y = the bi-LSTM future encoding). Decoder: a
GRU emitting a Gaussian over controls per step, integrated by the node
type's dynamics into a Gaussian over positions.

Training loss (per batch of one node type), with per-example weights w_b
(``batch.weight``, ones when None) on the log-likelihood only:

.. math::
    \mathcal L = -\Big[\frac{1}{Z}\sum_b w_b \sum_{t} \min(\log p(y_{bt} | x_b), 6)
        - \beta\, KL_{free}(q\|p) + I_p\Big]

with :math:`p(y_{bt}|x_b) = \sum_z q(z|x_b,y_b)\, p(y_{bt}|x_b,z)` (all K
values enumerated, as eccv2020), Z = batch size (``loss_normalisation``
"batch") or :math:`\sum_b w_b` ("weights"), :math:`\beta` the annealed KL
weight, :math:`KL_{free}` and :math:`I_p` as in ``latent.py``.

Prediction modes (named explicitly in every output, see the book's method chapter):

* ``"most_likely_z"``: the arg-max latent of p(z|x), decoder fed its means,
  output the mean trajectory (the nuScenes "most likely").
* ``"samples"``: z sampled from p(z|x), decoder fed samples, output one more
  sample of the control Gaussians per step (as the original), integrated.
* ``"full_dist_mode"``: every latent value decoded with mean feedback, the
  mode of the 25-component control mixture per step (the original's 0.01
  grid, see ``gmm.py``), integrated (the ETH/UCY "most likely").

``predict_modes`` gives one trajectory per latent value instead: each of the
K^N = 25 values decoded as ``"most_likely_z"`` decodes the arg-max one (mean
feedback, the mode of its one-component control GMM, integrated), with its
prior probability p(z|x); the most probable is ``"most_likely_z"``'s trajectory
(the multi-modal output of the nuScenes prediction challenge).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import nn

from ..data.batch import Batch
from .config import STATE_DIMS, ModelConfig
from .decoder import Decoder
from .dynamics import make_dynamics
from .edges import AdditiveAttention, EdgeEncoder
from .future import NodeFutureEncoder
from .gmm import GMM2D
from .history import NodeHistoryEncoder
from .latent import (
    all_one_hot,
    batch_mean,
    gumbel_softmax_sample,
    kl_free_bits,
    latent_logits,
    most_likely,
    mutual_information,
    sample_one_hot,
)
from .map_encoder import CNNMapEncoder
from .schedules import Annealed

PREDICTION_MODES = ("most_likely_z", "samples", "full_dist_mode")
SAMPLE_ROWS_PER_CHUNK = 131072  # decoder rows (samples x examples) per chunk in "samples" mode


def _state_dim(cfg: ModelConfig, node_type: str) -> int:
    for nt in cfg.node_types:
        if nt.name == node_type:
            return nt.state_dim
    if node_type not in STATE_DIMS:
        raise ValueError(f"ModelConfig.scene_node_types: unknown node type {node_type!r}, "
                         f"expected one of {list(STATE_DIMS)}")
    return STATE_DIMS[node_type]


def future_targets(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """The future positions the likelihood is read at, [B, F, 2] (scene frame,
    metres; steps past an example's ``fut_len`` set to 0, as their padding may
    be NaN), and which steps are real, [B, F]."""
    F = batch.fut.shape[1]
    valid = torch.arange(F, device=batch.fut.device)[None, :] < batch.fut_len[:, None]  # [B, F]
    return torch.where(valid[..., None], batch.fut, torch.zeros_like(batch.fut)), valid


@dataclass
class Encoded:
    x: torch.Tensor  # [B, X] condition encoding
    present_st: torch.Tensor  # [B, D] standardised current state
    pos: torch.Tensor  # [B, 2] current position, scene frame (m)
    vel: torch.Tensor  # [B, 2] current velocity (m/s)


class NodeCVAE(nn.Module):
    """The modules of one node type (the original's ``MultimodalGenerativeCVAE``)."""

    def __init__(self, cfg: ModelConfig, node_type: str) -> None:
        super().__init__()
        self.cfg = cfg
        self.node_type = node_type
        nt = cfg.node_type(node_type)
        self.state_dim = nt.state_dim
        p_rnn = 1.0 - cfg.rnn_dropout_keep_prob
        self.history_encoder = NodeHistoryEncoder(nt.state_dim, cfg.enc_rnn_dim_history, p_rnn)
        self.future_encoder = NodeFutureEncoder(nt.state_dim, nt.pred_state_dim, cfg.enc_rnn_dim_future, p_rnn)
        self.edge_types = cfg.edge_types(node_type)
        self.edge_encoders = nn.ModuleDict()
        for edge in self.edge_types:
            nb_dim = _state_dim(cfg, edge.split("->")[1])
            self.edge_encoders[edge] = EdgeEncoder(nb_dim, nt.state_dim, cfg.enc_rnn_dim_edge, p_rnn,
                                                   cfg.dynamic_edges)
        x_size = cfg.enc_rnn_dim_history
        self.edge_influence_encoder = None
        if self.edge_types:
            self.edge_influence_encoder = AdditiveAttention(cfg.enc_rnn_dim_edge_influence, cfg.enc_rnn_dim_history)
            x_size += cfg.enc_rnn_dim_edge_influence
        self.map_encoder = None
        if cfg.has_map(node_type):
            self.map_encoder = CNNMapEncoder(nt.map_encoder)
            self.map_dropout = nt.map_encoder.dropout
            x_size += nt.map_encoder.output_size
        self.x_size = x_size
        z = cfg.z_dim
        self.p_z_x = nn.Linear(x_size, cfg.p_z_x_mlp_dims) if cfg.p_z_x_mlp_dims else None
        self.hx_to_z = nn.Linear(cfg.p_z_x_mlp_dims or x_size, z)
        y_size = 4 * cfg.enc_rnn_dim_future
        self.q_z_xy = nn.Linear(x_size + y_size, cfg.q_z_xy_mlp_dims) if cfg.q_z_xy_mlp_dims else None
        self.hxy_to_z = nn.Linear(cfg.q_z_xy_mlp_dims or (x_size + y_size), z)
        self.decoder = Decoder(nt.state_dim, nt.pred_state_dim, x_size, z, cfg.dec_rnn_dim, cfg.gmm_components)
        self.dynamics = make_dynamics(nt.dynamics, cfg.dt, x_size)
        self.register_buffer("annealer_step", torch.zeros((), dtype=torch.long))

    # ------------------------------------------------------------- encoding
    def _check(self, batch: Batch) -> None:
        if batch.node_type != self.node_type:
            raise ValueError(f"Batch.node_type: expected {self.node_type!r}, got {batch.node_type!r}")
        if batch.hist_st.ndim != 3 or batch.hist_st.shape[-1] != self.state_dim:
            raise ValueError(
                f"Batch.hist_st: expected [B, H+1, {self.state_dim}] for {self.node_type}, "
                f"got {tuple(batch.hist_st.shape)}"
            )
        for edge in self.edge_types:
            if edge not in batch.neigh_hist_st or edge not in batch.neigh_mask or edge not in batch.neigh_edge_value:
                raise ValueError(f"Batch.neigh_hist_st/neigh_mask/neigh_edge_value: missing edge type {edge!r}")
        if self.map_encoder is not None and batch.map_patch is None:
            raise ValueError(f"Batch.map_patch: required for {self.node_type} (map encoding on), got None")

    def encode(self, batch: Batch) -> Encoded:
        self._check(batch)
        fhi = batch.first_history_index.long()
        hist_st = batch.hist_st
        h_hist = self.history_encoder(hist_st, fhi)  # [B, 32]
        parts = []
        if self.edge_types:
            edges = [
                self.edge_encoders[e](hist_st, fhi, batch.neigh_hist_st[e], batch.neigh_mask[e],
                                      batch.neigh_edge_value[e])
                for e in self.edge_types
            ]  # E x [B, 32]
            ctx, _ = self.edge_influence_encoder(torch.stack(edges, dim=1), h_hist)  # [B, E, 32] -> [B, 32]
            parts.append(nn.functional.dropout(ctx, 1.0 - self.cfg.rnn_dropout_keep_prob, self.training))
        parts.append(h_hist)
        if self.map_encoder is not None:
            m = self.map_encoder(batch.map_patch)
            parts.append(nn.functional.dropout(m, self.map_dropout, self.training))
        x = torch.cat(parts, dim=1)  # [B, X]
        return Encoded(x, hist_st[:, -1], batch.hist[:, -1, 0:2], batch.hist[:, -1, 2:4])

    def prior_logits(self, x: torch.Tensor, clip: float | None) -> torch.Tensor:
        """log p(z|x) [B, N, K]"""
        h = x
        if self.p_z_x is not None:
            h = nn.functional.dropout(torch.relu(self.p_z_x(x)), 1.0 - self.cfg.mlp_dropout_keep_prob, self.training)
        return latent_logits(self.hx_to_z(h), self.cfg.N, self.cfg.K, clip)

    def posterior_logits(self, x: torch.Tensor, y_e: torch.Tensor, clip: float | None) -> torch.Tensor:
        """log q(z|x,y) [B, N, K]"""
        h = torch.cat([x, y_e], dim=1)
        if self.q_z_xy is not None:
            h = nn.functional.dropout(torch.relu(self.q_z_xy(h)), 1.0 - self.cfg.mlp_dropout_keep_prob, self.training)
        return latent_logits(self.hxy_to_z(h), self.cfg.N, self.cfg.K, clip)

    def control_gmm(self, enc: Encoded, z: torch.Tensor, log_pis: torch.Tensor | None, horizon: int,
                    gmm_mode: bool, components: int) -> GMM2D:
        """Decode ``z`` [S * C, B, Z] (C latent values per sample, slowest) into
        a control GMM [S, B, T, C]; ``log_pis`` [B, C] (None: one component)."""
        steps = self.decoder(enc.x, z, enc.present_st, horizon, gmm_mode)
        B = enc.x.shape[0]
        S = z.shape[0] // components

        def arrange(t: torch.Tensor) -> torch.Tensor:  # [S*C*B, T, ...] -> [S, B, T, C, ...]
            t = t.reshape(S, components, B, *t.shape[1:])
            return t.movedim(1, 3)

        if log_pis is None:
            lp = torch.zeros(S, B, horizon, components, device=z.device, dtype=z.dtype)
        else:
            lp = log_pis[None, :, None, :].expand(S, B, horizon, components)
        return GMM2D.from_params(lp, arrange(steps.mus), arrange(steps.log_sigmas), arrange(steps.corrs))

    # ----------------------------------------------------------------- loss
    def loss(self, batch: Batch, mean: Callable[[torch.Tensor], torch.Tensor] = batch_mean
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Negative weighted ELBO of ``batch``. ``mean`` takes the batch means of
        the KL and mutual-information terms (data-parallel training passes a
        mean over every rank's examples)."""
        cfg = self.cfg
        ann = Annealed.at(cfg, int(self.annealer_step))
        clip = ann.z_logit_clip if self.training else None
        enc = self.encode(batch)
        y_e = self.future_encoder(enc.present_st, batch.fut_st, batch.fut_len.long())  # [B, 128]
        log_q = self.posterior_logits(enc.x, y_e, clip)  # [B, N, K]
        log_p = self.prior_logits(enc.x, clip)
        B = batch.size
        pos = self.future_position_gmm(batch, enc, log_q, ann.temperature)
        y, valid = future_targets(batch)
        ll_t = torch.clamp(pos.log_prob(y[None]), max=cfg.log_p_yt_xz_max)  # [S, B, F]
        ll = (ll_t * valid).sum(-1).mean(0)  # sum over F, mean over S -> [B]
        w = batch.weight if batch.weight is not None else torch.ones_like(ll)
        w = w.to(ll.dtype)
        denom = B if cfg.loss_normalisation == "batch" else w.sum().clamp(min=1e-12)
        log_lik = (w * ll).sum() / denom
        kl = kl_free_bits(log_q, log_p, cfg.kl_min, mean)
        mi = mutual_information(log_p, mean)
        loss = -(log_lik - ann.kl_weight * kl + mi)
        parts = {
            "loss": loss.detach(),
            "log_likelihood": log_lik.detach(),
            "kl": kl.detach(),
            "mutual_info_p": mi.detach(),
            "kl_weight": torch.tensor(ann.kl_weight),
            "per_example_log_likelihood": ll.detach(),
        }
        return loss, parts

    def future_position_gmm(self, batch: Batch, enc: Encoded, log_q: torch.Tensor, temperature: float) -> GMM2D:
        """The position GMM [S, B, F, C] (scene frame, metres) over the
        example's F future steps that the training likelihood reads, decoded
        with drawn controls fed back. ``"enumerate"`` (eccv2020): S = 1 and one
        component per latent value, weighted by q(z|x,y) (``log_q`` [B, N, K]),
        so each step's likelihood is a mixture over all C = K^N values;
        ``"gumbel_softmax"``: S = k relaxed draws at ``temperature``, C = 1."""
        cfg = self.cfg
        F = batch.fut.shape[1]
        B = enc.x.shape[0]
        if cfg.latent_train_mode == "enumerate":
            z_all = all_one_hot(cfg.N, cfg.K, device=enc.x.device, dtype=enc.x.dtype)  # [C, Z]
            z = z_all[:, None].expand(-1, B, -1)  # [C, B, Z]
            log_qz = log_q.reshape(B, -1) @ z_all.T  # log q of every latent value [B, C]
            ctrl = self.control_gmm(enc, z, log_qz, F, False, z_all.shape[0])  # [1, B, T, C]
        else:
            z = gumbel_softmax_sample(log_q, temperature, cfg.k)  # [k, B, Z]
            ctrl = self.control_gmm(enc, z, None, F, False, 1)  # [k, B, T, 1]
        return self.dynamics.integrate_distribution(ctrl, enc.pos, enc.vel, enc.x)

    # ------------------------------------------------------------ predict
    def predict(self, batch: Batch, horizon: int, num_samples: int = 1, mode: str = "most_likely_z") -> torch.Tensor:
        """Predicted positions [S, B, horizon, 2] in the scene frame (metres);
        S = ``num_samples`` for "samples", else 1. Runs without dropout and
        without gradients."""
        if mode not in PREDICTION_MODES:
            raise ValueError(f"predict mode: expected one of {PREDICTION_MODES}, got {mode!r}")
        if horizon < 1 or num_samples < 1:
            raise ValueError(f"predict: horizon and num_samples must be >= 1, got {horizon}, {num_samples}")
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                return self._predict(batch, horizon, num_samples, mode)
        finally:
            self.train(was_training)

    def predict_modes(self, batch: Batch, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        """One trajectory per latent value: positions [C, B, horizon, 2] in the
        scene frame (metres) and their prior probabilities p(z|x) [B, C] (rows
        sum to 1), C = K^N latent values in ``all_one_hot``'s order. Value c is
        decoded as ``"most_likely_z"`` decodes the arg-max value (mean feedback,
        the mode of its one-component control GMM, integrated). Runs without
        dropout and without gradients."""
        if horizon < 1:
            raise ValueError(f"predict_modes: horizon must be >= 1, got {horizon}")
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                enc = self.encode(batch)
                log_p = self.prior_logits(enc.x, None)  # [B, N, K]
                B = enc.x.shape[0]
                z_all = all_one_hot(self.cfg.N, self.cfg.K, device=enc.x.device, dtype=enc.x.dtype)  # [C, Z]
                log_pz = log_p.reshape(B, -1) @ z_all.T  # log p of every latent value [B, C]
                ctrl = self.control_gmm(enc, z_all[:, None].expand(-1, B, -1), None, horizon, True, 1)
                u = ctrl.mode()  # [C, B, T, 2]: each value's own one-component GMM
                return self.dynamics.integrate_samples(u, enc.pos, enc.vel, enc.x), log_pz.exp()
        finally:
            self.train(was_training)

    def _predict(self, batch: Batch, horizon: int, num_samples: int, mode: str) -> torch.Tensor:
        enc = self.encode(batch)
        log_p = self.prior_logits(enc.x, None)  # [B, N, K]
        B = enc.x.shape[0]
        if mode == "most_likely_z":
            ctrl = self.control_gmm(enc, most_likely(log_p)[None], None, horizon, True, 1)
            u = ctrl.mode()  # [1, B, T, 2]
        elif mode == "samples":
            # chunks of samples bound the decoder's memory (S * B rows); the draws stay i.i.d.
            per_chunk = max(1, SAMPLE_ROWS_PER_CHUNK // max(B, 1))
            out = []
            for start in range(0, num_samples, per_chunk):
                n = min(per_chunk, num_samples - start)
                ctrl = self.control_gmm(enc, sample_one_hot(log_p, n), None, horizon, False, 1)
                out.append(self.dynamics.integrate_samples(ctrl.rsample(), enc.pos, enc.vel, enc.x))  # [n, B, T, 2]
            return torch.cat(out, dim=0)  # [S, B, T, 2]
        else:
            z_all = all_one_hot(self.cfg.N, self.cfg.K, device=enc.x.device, dtype=enc.x.dtype)
            z = z_all[:, None].expand(-1, B, -1)  # [C, B, Z]
            log_pz = log_p.reshape(B, -1) @ z_all.T  # log p of every latent value [B, C]
            ctrl = self.control_gmm(enc, z, log_pz, horizon, True, z_all.shape[0])
            u = ctrl.mode(resolution=self.cfg.mode_grid_resolution)  # [1, B, T, 2]
        return self.dynamics.integrate_samples(u, enc.pos, enc.vel, enc.x)


class Trajectron(nn.Module):
    """All node types' CVAEs. ``loss`` and ``predict`` dispatch on
    ``batch.node_type``; the annealers advance per node type, as the original."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.node_models = nn.ModuleDict({nt.name: NodeCVAE(cfg, nt.name) for nt in cfg.node_types})

    def node_model(self, node_type: str) -> NodeCVAE:
        if node_type not in self.node_models:
            raise ValueError(f"node type {node_type!r} is not modelled; expected one of {list(self.node_models)}")
        return self.node_models[node_type]

    def loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Scalar loss (negative weighted ELBO) and its parts (detached)."""
        return self.node_model(batch.node_type).loss(batch)

    def predict(self, batch: Batch, horizon: int | None = None, num_samples: int = 1,
                mode: str = "most_likely_z") -> torch.Tensor:
        """Positions [S, B, horizon, 2]; ``horizon`` defaults to the training one."""
        return self.node_model(batch.node_type).predict(batch, horizon or self.cfg.prediction_horizon,
                                                        num_samples, mode)

    def predict_modes(self, batch: Batch, horizon: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions [C, B, horizon, 2] (scene frame, m) of every latent value and
        their probabilities p(z|x) [B, C] (``NodeCVAE.predict_modes``)."""
        return self.node_model(batch.node_type).predict_modes(batch, horizon or self.cfg.prediction_horizon)

    def step_annealers(self, node_type: str) -> None:
        """Advance ``node_type``'s annealers by one step (call before each loss)."""
        self.node_model(node_type).annealer_step += 1

    def annealed(self, node_type: str) -> Annealed:
        return Annealed.at(self.cfg, int(self.node_model(node_type).annealer_step))
