"""Tiny randomly initialised teachers with the real architectures, saved as real checkpoints: MoGe-2 with a
2-block, 64-dim DINOv2 backbone registered in MoGe's own backbone table, Mask2Former with a tiny Swin."""
from __future__ import annotations

from functools import partial

import torch

TINY_BACKBONE = "dinov2_tiny14_labelgen_test"
CATEGORY_NAMES = ["person", "sky", "building", "tree", "road", "car", "zebra-crossing-thing"]


def register_tiny_backbone() -> None:
    """Add a 2-block, 64-dim ViT/14 to moge.model.dinov2.hub.backbones, where MoGe's DINOv2Encoder looks
    its backbone up by name."""
    from moge.model.dinov2.hub import backbones
    from moge.model.dinov2.layers import MemEffAttention
    from moge.model.dinov2.models.vision_transformer import Block, DinoVisionTransformer

    def tiny(*, pretrained: bool = False, **kwargs):
        return DinoVisionTransformer(img_size=518, patch_size=14, embed_dim=64, depth=2, num_heads=2, mlp_ratio=2,
                                     init_values=1.0, block_chunks=0,
                                     block_fn=partial(Block, attn_class=MemEffAttention))

    setattr(backbones, TINY_BACKBONE, tiny)


def tiny_moge_config(backbone: str = TINY_BACKBONE) -> dict:
    widths = [32, 16, 16, 8, 8]
    head = {"dim_in": widths, "dim_res_blocks": widths, "resamplers": ["conv_transpose"] * 4, "num_res_blocks": 1,
            "res_block_hidden_norm": "layer_norm"}
    return {
        "encoder": {"backbone": backbone, "intermediate_layers": 2, "dim_out": 32},
        "neck": {"dim_in": [34, 2, 2, 2, 2], "dim_out": [None] * 5, "dim_res_blocks": widths,
                 "resamplers": ["conv_transpose"] * 4, "num_res_blocks": 1, "res_block_hidden_norm": "layer_norm"},
        "points_head": {**head, "dim_out": [None] * 4 + [3]},
        "normal_head": {**head, "dim_out": [None] * 4 + [3]},
        "mask_head": {**head, "dim_out": [None] * 4 + [1]},
        "scale_head": {"dims": [64, 32, 1]},
        "remap_output": "exp",
        "num_tokens_range": [64, 256],
    }


def save_tiny_moge(path, seed: int = 0):
    """A MoGe-2 model.pt as MoGe's from_pretrained reads it ({"model_config", "model"}); returns the model."""
    from moge.model.v2 import MoGeModel

    register_tiny_backbone()
    torch.manual_seed(seed)
    config = tiny_moge_config()
    model = MoGeModel(**config).eval()
    with torch.no_grad():  # a mask head that keeps most pixels, as a trained one does on scenes
        model.mask_head.output_blocks[-1].bias.fill_(3.0)
    torch.save({"model_config": config, "model": model.state_dict()}, path)
    return model


def save_tiny_mask2former(folder, seed: int = 1):
    """A Mask2Former checkpoint folder (save_pretrained of model and image processor); returns the model."""
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, SwinConfig
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil

    torch.manual_seed(seed)
    swin = SwinConfig(embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 2, 2], window_size=4, image_size=64,
                      out_features=["stage1", "stage2", "stage3", "stage4"])
    config = Mask2FormerConfig(backbone_config=swin, hidden_dim=32, mask_feature_size=32, feature_size=32,
                               num_queries=8, encoder_layers=1, decoder_layers=2, encoder_feedforward_dim=64,
                               dim_feedforward=64, num_attention_heads=2, use_pretrained_backbone=False,
                               id2label=dict(enumerate(CATEGORY_NAMES)),
                               label2id={name: k for k, name in enumerate(CATEGORY_NAMES)})
    model = Mask2FormerForUniversalSegmentation(config).eval()
    with torch.no_grad():  # confident queries that claim a class rather than "no object", as trained ones do
        model.class_predictor.weight.mul_(40.0)
        model.class_predictor.bias[-1] = -40.0
    model.save_pretrained(folder)
    Mask2FormerImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 96}).save_pretrained(folder)
    return model
