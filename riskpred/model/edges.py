"""Edge encoders and additive attention over edge types (Trajectron++ "ee").

Per edge type (``"<agent type>-><neighbour type>"``): the standardised
histories of all real neighbours are summed (``edge_state_combine_method``
"sum"), concatenated with the agent's own standardised history, and encoded
by that edge type's LSTM over the agent's valid history. With dynamic edges
the encoding is multiplied by ``min(1, sum of the neighbours' edge values)``
(0 when the type has no neighbour). The per-type encodings are then combined
by additive (Bahdanau) attention, queried with the node-history encoding;
every edge type takes part in the softmax, with or without neighbours, as in
the original.
"""
from __future__ import annotations

import torch
from torch import nn

from .history import run_lstm_last


class AdditiveAttention(nn.Module):
    """score_j = v . tanh(W1 e_j + W2 q); context = sum_j softmax(score)_j e_j.
    Parameter names ``w1``, ``w2``, ``v`` (no biases) as the original's."""

    def __init__(self, encoder_dim: int, query_dim: int, internal_dim: int | None = None) -> None:
        super().__init__()
        internal_dim = internal_dim or (encoder_dim + query_dim) // 2
        self.w1 = nn.Linear(encoder_dim, internal_dim, bias=False)
        self.w2 = nn.Linear(query_dim, internal_dim, bias=False)
        self.v = nn.Linear(internal_dim, 1, bias=False)

    def forward(self, encoded: torch.Tensor, query: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``encoded`` [B, E, C], ``query`` [B, Cq] -> context [B, C], weights [B, E]."""
        score = self.v(torch.tanh(self.w1(encoded) + self.w2(query)[:, None])).squeeze(-1)  # [B, E]
        attn = torch.softmax(score, dim=-1)
        return (attn[..., None] * encoded).sum(1), attn  # sum over E -> [B, C]


def combine_neighbours(
    neigh_hist_st: torch.Tensor, neigh_mask: torch.Tensor, edge_value: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum of real neighbours' histories and the dynamic-edge mask.

    ``neigh_hist_st`` [B, N, H+1, D_nb], ``neigh_mask`` [B, N] bool,
    ``edge_value`` [B, N] -> summed [B, H+1, D_nb], mask [B, 1] in [0, 1]."""
    m = neigh_mask.to(neigh_hist_st.dtype)
    summed = (neigh_hist_st * m[:, :, None, None]).sum(1)  # sum over N -> [B, H+1, D_nb]
    edge_mask = torch.clamp((edge_value.to(neigh_hist_st.dtype) * m).sum(1, keepdim=True), max=1.0)  # [B, 1]
    return summed, edge_mask


class EdgeEncoder(nn.Module):
    """``<edge>/edge_encoder``: LSTM(D_nb + D -> enc_rnn_dim_edge)."""

    def __init__(self, neighbour_dim: int, state_dim: int, hidden: int, dropout: float, dynamic_edges: bool) -> None:
        super().__init__()
        self.lstm = nn.LSTM(neighbour_dim + state_dim, hidden, batch_first=True)
        self.dropout = dropout
        self.dynamic_edges = dynamic_edges

    def forward(
        self,
        hist_st: torch.Tensor,
        first_index: torch.Tensor,
        neigh_hist_st: torch.Tensor,
        neigh_mask: torch.Tensor,
        edge_value: torch.Tensor,
    ) -> torch.Tensor:
        """-> [B, hidden]"""
        summed, edge_mask = combine_neighbours(neigh_hist_st, neigh_mask, edge_value)
        joint = torch.cat([summed, hist_st], dim=-1)  # [B, H+1, D_nb + D]
        h = run_lstm_last(self.lstm, joint, first_index)
        h = nn.functional.dropout(h, self.dropout, self.training)
        return h * edge_mask if self.dynamic_edges else h
