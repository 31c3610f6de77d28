"""The shared decoder of PWC-lite: flow estimator ("reduce" dense) and context network."""

from __future__ import annotations

import torch
from torch import nn

from .layers import conv_block


class FlowEstimatorReduce(nn.Module):
    """Flow residual from [correlation, 1x1 feature, flow].

    In: B x 115 x h x w (81 + 32 + 2). Out: (feature B x 32 x h x w, flow residual
    B x 2 x h x w). Each layer takes the concatenation of the previous two outputs.
    """

    def __init__(self, in_ch: int = 115) -> None:
        super().__init__()
        self.conv1 = conv_block(in_ch, 128)
        self.conv2 = conv_block(128, 128)
        self.conv3 = conv_block(128 + 128, 96)
        self.conv4 = conv_block(128 + 96, 64)
        self.conv5 = conv_block(96 + 64, 32)
        self.predict_flow = conv_block(64 + 32, 2, relu=False)
        self.feat_dim = 32

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x1 = self.conv1(x)
        x2 = self.conv2(x1)
        x3 = self.conv3(torch.cat((x1, x2), dim=1))
        x4 = self.conv4(torch.cat((x2, x3), dim=1))
        x5 = self.conv5(torch.cat((x3, x4), dim=1))
        return x5, self.predict_flow(torch.cat((x4, x5), dim=1))


class ContextNetwork(nn.Module):
    """Dilated refinement: In B x 34 x h x w ([estimator feature, flow]).

    Out: (flow residual B x 2 x h x w, feature B x 96 x h x w for the output upsampler).
    Dilations 1, 2, 4, 8 (feature), then 16, 1, 1 (flow head).
    """

    def __init__(self, in_ch: int = 34) -> None:
        super().__init__()
        self.convs = nn.Sequential(
            conv_block(in_ch, 128, dilation=1),
            conv_block(128, 128, dilation=2),
            conv_block(128, 128, dilation=4),
            conv_block(128, 96, dilation=8),
        )
        self.flow_head = nn.Sequential(
            conv_block(96, 64, dilation=16),
            conv_block(64, 32, dilation=1),
            conv_block(32, 2, relu=False),
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        feat = self.convs(x)
        return self.flow_head(feat), feat
