"""The GESS network: backbone + fusion + heads, with UTCF and SDAK switchable for the paper's ablations."""
from __future__ import annotations

import torch
from torch import nn

from ..train_recipe import ModelConfig
from .backbone import BACKBONES, ScaleFusion
from .heads import AttentionHead, DescriptorHead, KeypointHead, SemanticNormalHead, StabilityHead
from .sdak import SDAK
from .utcf import UTCF


class GESS(nn.Module):
    """forward(image (B,3,H,W) in [0,1], H and W multiples of 8) -> dict of

    heatmap (B,1,H,W) keypoint probability (after SDAK when on), heatmap_logits (B,1,H,W),
    descriptors (B,D,H/4,W/4) raw (L2-normalise after sampling), attention (B,1,H/4,W/4);
    with aux heads also sn_vector and normal (B,3,H/4,W/4), semantic_logits (B,4,H/4,W/4), stability (B,1,H,W);
    with UTCF also gate (B,1,H/4,W/4).
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        widths = config.widths
        self.backbone = BACKBONES[config.backbone](widths, config.depths)
        self.fusion = ScaleFusion(widths, config.fused)
        self.keypoints = KeypointHead(widths)
        self.descriptor = DescriptorHead(config.fused, config.descriptor_dim)
        self.attention = AttentionHead(config.fused)
        if config.aux_heads:
            self.semantic_normal = SemanticNormalHead(config.fused)
            self.stability = StabilityHead(widths[0])
        if config.utcf:
            self.utcf = UTCF(config.descriptor_dim)
        if config.sdak:
            self.sdak = SDAK()

    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        features = self.backbone(image)
        fused = self.fusion(features)
        logits = self.keypoints(features)
        out = {"heatmap_logits": logits, "heatmap": torch.sigmoid(logits),
               "descriptors": self.descriptor(fused), "attention": self.attention(fused)}
        if not self.config.aux_heads:
            return out
        out.update(self.semantic_normal(fused))
        out["stability"] = self.stability(features[0])
        semantic_prob = torch.softmax(out["semantic_logits"], dim=1)
        if self.config.utcf:
            out["descriptors"], out["gate"] = self.utcf(out["descriptors"], out["normal"], semantic_prob,
                                                        out["attention"])
        if self.config.sdak:
            out["heatmap"] = self.sdak(out["heatmap"], semantic_prob, out["stability"])
        return out


def build_model(config: ModelConfig) -> GESS:
    return GESS(config)
