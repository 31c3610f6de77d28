"""Feature pyramid encoder with the optional semantic branch."""

from __future__ import annotations

import torch
from torch import nn

from .config import IMAGE_CHANNELS, NUM_SEMANTIC_CLASSES, SEMANTIC_CHANNELS
from .layers import conv_block


def _layer_group(in_ch: int, out_ch: int) -> nn.Sequential:
    """One pyramid level: a stride-2 block then a stride-1 block."""
    return nn.Sequential(conv_block(in_ch, out_ch, stride=2), conv_block(out_ch, out_ch))


class FeatureEncoder(nn.Module):
    """Image (+ semantic) feature pyramid.

    In: image B x 3 x H x W in [0, 1]; semantics B x 19 x H x W one-hot (when
    `sem_layers > 0`). Out: 6 feature maps, coarsest first (level 6 at H/64 ... level 1
    at H/2). At levels 1..k the feature is concat(image feature, semantic feature); layer
    group k+1 takes that concatenation, and the branches are merged from there on.
    """

    def __init__(self, sem_layers: int = 0) -> None:
        super().__init__()
        self.sem_layers = sem_layers
        in_chs = (3, *IMAGE_CHANNELS[:-1])
        sem_chs = (NUM_SEMANTIC_CLASSES, *SEMANTIC_CHANNELS)
        self.convs = nn.ModuleList()
        for i, (cin, cout) in enumerate(zip(in_chs, IMAGE_CHANNELS)):
            extra = SEMANTIC_CHANNELS[i - 1] if sem_layers and i == sem_layers else 0
            self.convs.append(_layer_group(cin + extra, cout))
        if sem_layers:
            self.sem_convs = nn.ModuleList(
                _layer_group(sem_chs[i], sem_chs[i + 1]) for i in range(sem_layers)
            )
        #: channels of each pyramid level, level 1 first
        self.out_channels = tuple(
            c + (SEMANTIC_CHANNELS[i] if i < sem_layers else 0)
            for i, c in enumerate(IMAGE_CHANNELS)
        )

    def forward(self, image: torch.Tensor, sem: torch.Tensor | None = None) -> list[torch.Tensor]:
        pyramid = []
        x = image
        for i, group in enumerate(self.convs):
            if self.sem_layers and i == self.sem_layers:
                x = torch.cat((x, sem), dim=1)  # merge the branches
            x = group(x)
            if i < self.sem_layers:
                sem = self.sem_convs[i](sem)
                pyramid.append(torch.cat((x, sem), dim=1))
            else:
                pyramid.append(x)
        return pyramid[::-1]
