"""SemARFlow: PWC-lite two-frame flow network with semantic encoder and learned upsampler."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from semarflow_core.errors import InputError

from .config import NUM_SEMANTIC_CLASSES, ModelConfig
from .correlation import RADIUS, correlation
from .decoder import ContextNetwork, FlowEstimatorReduce
from .encoder import FeatureEncoder
from .layers import conv_block
from .refiner import HalfResRefiner
from .upsampler import ConvexUpsampler, bilinear_upsample
from .warp import flow_warp

NUM_OUTPUTS = 5  # decoder levels 6..2
SIZE_MULTIPLE = 64


class SemARFlow(nn.Module):
    """Two-frame flow network (state-dict layout identical to the released checkpoints).

    In: img1, img2 B x 3 x H x W in [0, 1] RGB; sem1, sem2 B x 19 x H x W one-hot (iff
    `config.uses_semantics`); H, W multiples of 64. Out: {"flows_fw": 5 tensors B x 2 x h x w
    finest first (index 0 at H x W, in pixels), "flows_bw": likewise if `with_backward`}.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.feature_pyramid_extractor = FeatureEncoder(config.sem_enc_layers)
        dim_corr = (2 * RADIUS + 1) ** 2
        self.flow_estimators = FlowEstimatorReduce(32 + dim_corr + 2)
        self.context_networks = ContextNetwork(self.flow_estimators.feat_dim + 2)
        if config.learned_upsampler:
            self.output_flow_upsampler = ConvexUpsampler(96)
        chs = self.feature_pyramid_extractor.out_channels  # level 1 first
        if config.half_res_refiner:
            self.half_res_refiner = HalfResRefiner(chs[0])
        self.conv_1x1 = nn.ModuleList(
            conv_block(chs[-1 - i], 32, kernel=1) for i in range(NUM_OUTPUTS)
        )
        self.leaky_relu = nn.LeakyReLU(0.1)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _upsample_output(self, flow: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        if self.config.learned_upsampler:
            return self.output_flow_upsampler(flow, feat)
        return bilinear_upsample(flow)

    def decode(self, pyr1: list[torch.Tensor], pyr2: list[torch.Tensor],
               finest_only: bool = False) -> list[torch.Tensor]:
        """Flow from pyramid 1 to pyramid 2 (coarsest first); outputs finest first.

        finest_only: upsample only the last level (inference); returns a 1-element list.
        """
        b, _, h, w = pyr1[0].shape
        flow = torch.zeros(b, 2, h, w, device=pyr1[0].device, dtype=torch.float32)
        flows = []
        for lvl in range(NUM_OUTPUTS):
            x1, x2 = pyr1[lvl], pyr2[lvl]
            if lvl > 0:
                flow = F.interpolate(flow * 2, scale_factor=2, mode="bilinear",
                                     align_corners=True)
                x2 = flow_warp(x2, flow)
            corr = self.leaky_relu(correlation(x1, x2))
            feat, res = self.flow_estimators(
                torch.cat((corr, self.conv_1x1[lvl](x1), flow.to(corr.dtype)), dim=1))
            flow = flow + res
            res, up_feat = self.context_networks(torch.cat((feat, flow.to(feat.dtype)), dim=1))
            flow = flow + res
            if not finest_only or lvl == NUM_OUTPUTS - 1:
                flows.append(self._upsample_output(flow, up_feat))
        if self.config.half_res_refiner:  # level 1 (1/2 resolution) is pyramid[-1]
            flows[-1] = self.half_res_refiner(flows[-1], pyr1[-1], pyr2[-1])
        return flows[::-1]

    def forward(self, img1: torch.Tensor, img2: torch.Tensor, sem1: torch.Tensor | None = None,
                sem2: torch.Tensor | None = None, with_backward: bool = False,
                finest_only: bool = False) -> dict[str, list[torch.Tensor]]:
        self._check_inputs(img1, img2, sem1, sem2)
        if not self.config.uses_semantics:
            sem1 = sem2 = None
        pyr1 = self.feature_pyramid_extractor(img1, sem1)
        pyr2 = self.feature_pyramid_extractor(img2, sem2)
        out = {"flows_fw": self.decode(pyr1, pyr2, finest_only)}
        if with_backward:
            out["flows_bw"] = self.decode(pyr2, pyr1, finest_only)
        return out

    def _check_inputs(self, img1, img2, sem1, sem2) -> None:
        if torch.jit.is_tracing() or torch.compiler.is_compiling():
            return
        if img1.dim() != 4 or img1.shape[1] != 3 or img1.shape != img2.shape:
            raise InputError(f"images must both be B x 3 x H x W, got {tuple(img1.shape)} "
                             f"and {tuple(img2.shape)}")
        h, w = img1.shape[-2:]
        if h % SIZE_MULTIPLE or w % SIZE_MULTIPLE or h == 0 or w == 0:
            raise InputError(f"network input size must be a multiple of 64, got {h}x{w}")
        if self.config.uses_semantics:
            want = (img1.shape[0], NUM_SEMANTIC_CLASSES, h, w)
            for s in (sem1, sem2):
                if s is None:
                    raise InputError("this model needs semantic maps (sem1, sem2)")
                if tuple(s.shape) != want:
                    raise InputError(f"semantic maps must be {want}, got {tuple(s.shape)}")


def build_model(config: ModelConfig | None = None) -> SemARFlow:
    """Build (random-init, Kaiming normal as released) SemARFlow for `config` (default final)."""
    model = SemARFlow(config or ModelConfig.final())
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight)
            nn.init.zeros_(m.bias)
    if model.config.half_res_refiner:
        model.half_res_refiner.reset_output()
    return model


def one_hot_labels(labels: torch.Tensor, num_classes: int = NUM_SEMANTIC_CLASSES) -> torch.Tensor:
    """B x H x W trainIds (255 = ignore) -> B x 19 x H x W float one-hot.

    Any value outside 0..num_classes-1 (the ignore label) becomes an all-zero vector.
    """
    classes = torch.arange(num_classes, device=labels.device).view(1, num_classes, 1, 1)
    return (labels.long().unsqueeze(1) == classes).float()
