"""Node-history encoder: an LSTM over the variable-length history.

Histories are right-aligned in ``[B, H+1, D]`` (the current state is the last
row); rows before ``first_history_index`` are padding and are never read. As
in Trajectron++ the LSTM starts from a zero state at the first valid row and
the encoding is its output at the current step. Vectorised by left-aligning
every sequence with one gather and reading the output at ``length - 1``: the
LSTM is causal, so trailing padding never influences that output.
"""
from __future__ import annotations

import torch
from torch import nn


def left_align(seqs: torch.Tensor, first_index: torch.Tensor) -> torch.Tensor:
    """Shift each row so that its first valid step is at 0: [B, T, D] -> [B, T, D]
    (trailing rows repeat the last step and must not be read)."""
    B, T, D = seqs.shape
    idx = torch.arange(T, device=seqs.device)[None, :] + first_index[:, None]  # [B, T]
    idx = idx.clamp(max=T - 1)
    return torch.gather(seqs, 1, idx[:, :, None].expand(B, T, D))


def run_lstm_last(lstm: nn.LSTM, seqs: torch.Tensor, first_index: torch.Tensor) -> torch.Tensor:
    """Output of a unidirectional batch-first ``lstm`` at the last step of each
    right-aligned sequence starting at ``first_index``: [B, T, D] -> [B, hidden]."""
    T = seqs.shape[1]
    out, _ = lstm(left_align(seqs, first_index))  # [B, T, hidden]
    last = (T - 1 - first_index).long()  # [B] index of the current step after alignment
    return out[torch.arange(seqs.shape[0], device=seqs.device), last]


class NodeHistoryEncoder(nn.Module):
    """``<type>/node_history_encoder``: LSTM(D -> enc_rnn_dim_history)."""

    def __init__(self, state_dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.lstm = nn.LSTM(state_dim, hidden, batch_first=True)
        self.dropout = dropout

    def forward(self, hist_st: torch.Tensor, first_index: torch.Tensor) -> torch.Tensor:
        """[B, H+1, D] -> [B, hidden]"""
        h = run_lstm_last(self.lstm, hist_st, first_index)
        return nn.functional.dropout(h, self.dropout, self.training)
