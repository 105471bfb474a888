"""CNN map encoder (Trajectron++ "me"), for VEHICLE in ``int_ee_me``.

Input: the agent-centric map patch [B, C, 100, 100] with values in [0, 1]
(rotated to the agent's heading by the batch builder), rescaled to [-1, 1].
Convolutions (channels [10, 20, 10, 1], kernels [5, 5, 5, 3], strides
[2, 2, 1, 1], no padding), each followed by leaky ReLU(0.2); flatten
(100 -> 48 -> 22 -> 18 -> 16, so 256 features) and a linear layer to 32.
Dropout 0.5 is applied to the output by the caller, in training only.
"""
from __future__ import annotations

import torch
from torch import nn

from .config import MapEncoderConfig


class CNNMapEncoder(nn.Module):
    def __init__(self, cfg: MapEncoderConfig) -> None:
        super().__init__()
        self.convs = nn.ModuleList()
        channels = cfg.map_channels
        h, w = cfg.patch_hw
        for out, k, s in zip(cfg.hidden_channels, cfg.kernels, cfg.strides):
            self.convs.append(nn.Conv2d(channels, out, k, stride=s))
            channels = out
            h, w = (h - k) // s + 1, (w - k) // s + 1
        if h <= 0 or w <= 0:
            raise ValueError(f"MapEncoderConfig: the convolutions shrink a {cfg.patch_hw} patch to nothing")
        self.fc = nn.Linear(channels * h * w, cfg.output_size)
        self.patch_hw = cfg.patch_hw

    def forward(self, patch: torch.Tensor) -> torch.Tensor:
        """[B, C, H, W] in [0, 1] -> [B, output_size]"""
        if tuple(patch.shape[-2:]) != tuple(self.patch_hw):
            raise ValueError(f"map_patch: expected spatial size {self.patch_hw}, got {tuple(patch.shape[-2:])}")
        # channels-last, the layout oneDNN's convolutions over few channels are
        # fastest in: the same sums up to float rounding; ``flatten`` reads the
        # logical [C, h, w] order in either layout.
        x = (patch * 2.0 - 1.0).contiguous(memory_format=torch.channels_last)
        for conv in self.convs:
            x = nn.functional.leaky_relu(conv(x), 0.2)
        return self.fc(torch.flatten(x, start_dim=1))  # [B, C*h*w] -> [B, out]
