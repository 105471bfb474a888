"""Future encoder for the posterior q(z | x, y), training only.

A bi-directional LSTM over the standardised future positions ``fut_st``
[B, F, 2]. The forward direction starts from (h, c) = (Linear(s_0),
Linear(s_0)) of the standardised current state s_0; the backward direction
from zeros. The encoding is the final states [h_fwd, h_bwd, c_fwd, c_bwd]
concatenated (4 x 32 = 128), with dropout. Futures shorter than F
(``fut_len``) are packed so that the backward pass starts at their last
valid step.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence


class NodeFutureEncoder(nn.Module):
    """``<type>/node_future_encoder`` with ``/initial_h`` and ``/initial_c``."""

    def __init__(self, state_dim: int, pred_dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.lstm = nn.LSTM(pred_dim, hidden, bidirectional=True, batch_first=True)
        self.initial_h = nn.Linear(state_dim, hidden)
        self.initial_c = nn.Linear(state_dim, hidden)
        self.dropout = dropout

    def forward(self, present_st: torch.Tensor, fut_st: torch.Tensor, fut_len: torch.Tensor) -> torch.Tensor:
        """``present_st`` [B, D], ``fut_st`` [B, F, 2], ``fut_len`` [B] -> [B, 4 * hidden]"""
        h0 = self.initial_h(present_st)
        c0 = self.initial_c(present_st)
        h0 = torch.stack([h0, torch.zeros_like(h0)], dim=0)  # [2 directions, B, hidden]
        c0 = torch.stack([c0, torch.zeros_like(c0)], dim=0)
        F = fut_st.shape[1]
        if bool((fut_len < 1).any()):
            raise ValueError("Batch.fut_len: training examples need at least 1 future step")
        if bool((fut_len < F).any()):
            seq = pack_padded_sequence(fut_st, fut_len.cpu(), batch_first=True, enforce_sorted=False)
        else:
            seq = fut_st
        _, (h, c) = self.lstm(seq, (h0, c0))  # each [2, B, hidden]
        state = torch.cat([h, c], dim=0).permute(1, 0, 2)  # [B, 4, hidden]
        state = state.reshape(state.shape[0], -1)  # [B, 4 * hidden]
        return nn.functional.dropout(state, self.dropout, self.training)
