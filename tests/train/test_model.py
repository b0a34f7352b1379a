import pytest
import torch

from labelgen.train.model import GESS
from labelgen.train.model.backbone import MLSNet, PlainBackbone, ScaleFusion
from labelgen.train.model.blocks import LSBlock, LSConv, RepVGGDW
from labelgen.train.model.heads import (
    AttentionHead,
    DescriptorHead,
    KeypointHead,
    SemanticNormalHead,
    StabilityHead,
)
from labelgen.train.model.sdak import SDAK
from labelgen.train.model.utcf import UTCF, ChannelAttention
from labelgen.train.train_recipe import ModelConfig

WIDTHS = [8, 16, 16, 32]


def tiny(**changes) -> ModelConfig:
    return ModelConfig(widths=WIDTHS, depths=[2, 1, 1], fused=16, descriptor_dim=16, **changes)


def test_mixers_keep_shape():
    x = torch.rand(2, 16, 6, 10)
    for module in (RepVGGDW(16), LSConv(16), LSBlock(16, "ls"), LSBlock(16, "repvgg"), ChannelAttention(16)):
        assert module(x).shape == x.shape


def test_ls_conv_aggregates_a_3x3_neighbourhood_with_per_pixel_weights():
    conv = LSConv(8, groups=2).eval()
    x = torch.zeros(1, 8, 9, 9)
    x[0, :, 4, 4] = 1.0  # one impulse: only its 3x3 neighbourhood can respond
    with torch.no_grad():
        response = conv(x) - conv(torch.zeros_like(x))
    touched = response.abs().sum(dim=(0, 1)) > 1e-7
    assert touched[3:6, 3:6].any() and not touched[:2].any() and not touched[:, 7:].any()


@pytest.mark.parametrize("backbone", [MLSNet, PlainBackbone])
def test_backbones_return_four_levels(backbone):
    features = backbone(WIDTHS, [2, 1, 1])(torch.rand(2, 3, 32, 48))
    assert [tuple(f.shape) for f in features] == [(2, 8, 32, 48), (2, 16, 16, 24), (2, 16, 8, 12), (2, 32, 4, 6)]
    assert ScaleFusion(WIDTHS, 16)(features).shape == (2, 16, 8, 12)


def test_mlsnet_alternates_ls_and_repvgg_blocks():
    net = MLSNet(WIDTHS, [2, 2, 1])
    mixers = [type(m.mixer) for m in net.modules() if isinstance(m, LSBlock)]
    assert mixers == [LSConv, RepVGGDW, LSConv, RepVGGDW, LSConv]


def test_head_shapes_and_ranges():
    features = PlainBackbone(WIDTHS, [1, 1, 1])(torch.rand(2, 3, 16, 24))
    fused = torch.rand(2, 16, 4, 6)
    assert KeypointHead(WIDTHS)(features).shape == (2, 1, 16, 24)
    assert DescriptorHead(16, 128)(fused).shape == (2, 128, 4, 6)
    attention = AttentionHead(16)(fused)
    assert attention.shape == (2, 1, 4, 6) and (attention >= 0).all()
    sn = SemanticNormalHead(16)(fused)
    assert sn["sn_vector"].shape == sn["normal"].shape == (2, 3, 4, 6)
    assert sn["semantic_logits"].shape == (2, 4, 4, 6)
    torch.testing.assert_close(sn["normal"].norm(dim=1), torch.ones(2, 4, 6))
    stability = StabilityHead(8)(features[0])
    assert stability.shape == (2, 1, 16, 24) and ((stability > 0) & (stability < 1)).all()


def test_utcf_and_sdak_shapes():
    out, gate = UTCF(16)(torch.rand(2, 16, 4, 6), torch.rand(2, 3, 4, 6), torch.rand(2, 4, 4, 6),
                         torch.rand(2, 1, 4, 6))
    assert out.shape == (2, 16, 4, 6) and gate.shape == (2, 1, 4, 6) and ((gate >= 0) & (gate <= 1)).all()
    sdak = SDAK()
    heat = torch.rand(2, 1, 16, 24)
    final = sdak(heat, torch.rand(2, 4, 4, 6), torch.rand(2, 1, 16, 24))
    assert final.shape == heat.shape
    with torch.no_grad():
        sdak.alpha.zero_()
        sdak.beta.zero_()
    torch.testing.assert_close(sdak(heat, torch.rand(2, 4, 4, 6), torch.rand(2, 1, 8, 12)), heat)


def test_sdak_follows_eq_14():
    sdak = SDAK()
    with torch.no_grad():
        sdak.alpha.fill_(0.5)
        sdak.beta.fill_(2.0)
    heat, semantic, reliability = torch.rand(1, 1, 8, 8), torch.rand(1, 4, 8, 8), torch.rand(1, 1, 8, 8)
    s_mask = torch.sigmoid(sdak.mask(semantic))
    torch.testing.assert_close(sdak(heat, semantic, reliability), heat * (1 + 0.5 * s_mask + 2.0 * reliability))


def test_gess_output_shapes():
    out = GESS(tiny())(torch.rand(2, 3, 32, 48))
    shapes = {k: tuple(v.shape) for k, v in out.items()}
    assert shapes == {"heatmap_logits": (2, 1, 32, 48), "heatmap": (2, 1, 32, 48), "descriptors": (2, 16, 8, 12),
                      "attention": (2, 1, 8, 12), "sn_vector": (2, 3, 8, 12), "normal": (2, 3, 8, 12),
                      "semantic_logits": (2, 4, 8, 12), "stability": (2, 1, 32, 48), "gate": (2, 1, 8, 12)}


ABLATIONS = {  # the paper's ablation rows
    "baseline": {"backbone": "plain", "utcf": False, "sdak": False},
    "+MLSNet": {"backbone": "mlsnet", "utcf": False, "sdak": False},
    "+UTCF": {"backbone": "mlsnet", "utcf": True, "sdak": False},
    "+SDAK": {"backbone": "mlsnet", "utcf": True, "sdak": True},
}


def _module_types(model) -> set[str]:
    return {type(m).__name__ for m in model.modules()}


def test_ablation_switches_change_the_module_set():
    kinds = {name: _module_types(GESS(tiny(**switches))) for name, switches in ABLATIONS.items()}
    assert "MLSNet" not in kinds["baseline"] and "PlainBackbone" in kinds["baseline"]
    assert "MLSNet" in kinds["+MLSNet"] and "LSConv" in kinds["+MLSNet"] and "UTCF" not in kinds["+MLSNet"]
    assert "UTCF" in kinds["+UTCF"] and "SDAK" not in kinds["+UTCF"]
    assert {"UTCF", "SDAK", "MLSNet"} <= kinds["+SDAK"]
    no_aux = GESS(tiny(aux_heads=False, utcf=False, sdak=False))
    assert not {"SemanticNormalHead", "StabilityHead"} & _module_types(no_aux)
    assert set(no_aux(torch.rand(1, 3, 16, 16))) == {"heatmap_logits", "heatmap", "descriptors", "attention"}
