"""The five GESS loss terms (paper eq. 15) and their weighted sum over the two views of a pair."""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..spec import IGNORE_CLASS
from .model.heads import split_vector_field
from .train_recipe import LossConfig

_FAR = 1e4  # distance given to excluded negatives (finite, so min/relu stay NaN-free)


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of `values` where `mask`; 0 (still differentiable) when the mask is empty."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


def detection_loss(heatmap: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
                   pos_weight: float = 200.0) -> torch.Tensor:
    """Weighted BCE (MTLDesc): -(w y log(p + 1e-4) + (1 - y) log(1 - p + 1e-4)), mean over `valid`.

    heatmap (B,H,W) probabilities (clamped to [0, 1], SDAK can push them above 1), target (B,H,W) in {0,1}.
    """
    p = heatmap.clamp(0.0, 1.0)
    bce = -(pos_weight * target * torch.log(p + 1e-4) + (1 - target) * torch.log(1 - p + 1e-4))
    return _masked_mean(bce, valid)


def sample_at(feature_map: torch.Tensor, points: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """Bilinear samples of a (B,C,h,w) map at pixel points (B,N,2) xy of the (H,W) image -> (B,N,C).

    Pixel centres are integer coordinates; the map may be any resolution covering the same image extent.
    """
    h, w = image_hw
    scale = points.new_tensor([2.0 / w, 2.0 / h])
    grid = ((points + 0.5) * scale - 1.0).unsqueeze(2)  # (B,N,1,2)
    sampled = F.grid_sample(feature_map, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return sampled[..., 0].transpose(1, 2)


def descriptor_loss(desc0: torch.Tensor, desc1: torch.Tensor, att0: torch.Tensor, att1: torch.Tensor,
                    valid: torch.Tensor, not_search: torch.Tensor, margin: float = 1.0,
                    temperature: float = 15.0) -> torch.Tensor:
    """Attention-weighted triplet loss (MTLDesc).

    desc0, desc1 (B,N,D) L2-normalised descriptors at corresponding points; att0, att1 (B,N) attention;
    valid (B,N) bool; not_search (B,N,N) bool, true where view-1 point j is too near i's match to be a
    negative. Distances are between attention-scaled descriptors; the hardest negative of anchor i is the
    nearest valid view-1 point outside not_search; triplet_i = relu(margin + d_ii - d_neg). Anchors are
    weighted by softmax over valid points of att0 / temperature; the result is the batch mean of the sums.
    """
    x0 = desc0 * att0.unsqueeze(-1)
    x1 = desc1 * att1.unsqueeze(-1)
    squared = (x0 * x0).sum(-1).unsqueeze(2) + (x1 * x1).sum(-1).unsqueeze(1) - 2 * x0 @ x1.transpose(1, 2)
    dist = torch.sqrt(squared.clamp_min(1e-5))  # the floor keeps sqrt's gradient finite at 0
    positive = torch.diagonal(dist, dim1=1, dim2=2)
    excluded = not_search | ~valid.unsqueeze(1)
    hardest_negative = dist.masked_fill(excluded, _FAR).min(dim=2).values
    triplet = F.relu(margin + positive - hardest_negative)
    weight = torch.exp(att0 / temperature) * valid.to(att0.dtype)
    weight = weight / weight.sum(dim=1, keepdim=True).clamp_min(1e-5)
    return (triplet * weight).sum(dim=1).mean()


def normal_loss(normal: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Mean angle (radians) arccos(n . n*) over `valid`; n, n* (B,3,H,W) unit; the dot is clamped to
    [-1 + eps, 1 - eps] so arccos' gradient stays finite."""
    cosine = (normal * target).sum(dim=1).clamp(-1 + eps, 1 - eps)
    return _masked_mean(torch.arccos(cosine), valid)


def segmentation_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """4-class cross-entropy, logits (B,4,H,W), target (B,H,W) int64 with 255 ignored; 0 if all ignored."""
    labelled = target != IGNORE_CLASS
    per_pixel = F.cross_entropy(logits, target.masked_fill(~labelled, 0), reduction="none")
    return _masked_mean(per_pixel, labelled)


def stability_loss(prediction: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """L1 between the stability head (B,H,W) and s* over `valid` (paper eq. 6)."""
    return _masked_mean((prediction - target).abs(), valid)


TERMS = ("det", "des", "normal", "seg", "sta")


def _both_views(batch: dict, key: str) -> torch.Tensor:
    return torch.cat([batch["view0"][key], batch["view1"][key]], dim=0)


def _to_label_grid(x: torch.Tensor, size) -> torch.Tensor:
    return x if x.shape[-2:] == size else F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class GESSLoss:
    """Weighted sum of the five terms over a pair batch (paper eq. 15, all weights 1 by default).

    __call__(outputs of the model on cat([view0 images, view1 images]) (2B,...), the pair batch) ->
    dict with one scalar per term in TERMS (aux terms only when the model has aux heads) and "total".
    Coarse predictions are upsampled (bilinear) to the label grid; the normal is V/|V| of the upsampled V.
    """

    def __init__(self, config: LossConfig):
        self.config = config

    def __call__(self, outputs: dict, batch: dict) -> dict[str, torch.Tensor]:
        c = self.config
        size = batch["view0"]["image"].shape[-2:]
        terms = {"det": detection_loss(outputs["heatmap"][:, 0], _both_views(batch, "keypoint_heatmap"),
                                       _both_views(batch, "keypoint_valid"), c.det_pos_weight),
                 "des": self._descriptor_term(outputs, batch["corr"], tuple(size))}
        if "sn_vector" in outputs:
            normal, _ = split_vector_field(_to_label_grid(outputs["sn_vector"], size))
            # spec v2: over normal_valid, so data without segmentation still supervises normals
            terms["normal"] = normal_loss(normal, _both_views(batch, "normal"), _both_views(batch, "normal_valid"))
            terms["seg"] = segmentation_loss(_to_label_grid(outputs["semantic_logits"], size),
                                             _both_views(batch, "semantic"))
            terms["sta"] = stability_loss(_to_label_grid(outputs["stability"], size)[:, 0],
                                          _both_views(batch, "stability"), _both_views(batch, "stability_valid"))
        terms["total"] = sum(getattr(c, name) * value for name, value in terms.items())
        return terms

    def _descriptor_term(self, outputs: dict, corr: dict, image_hw: tuple[int, int]) -> torch.Tensor:
        desc0, desc1 = outputs["descriptors"].chunk(2)
        att0, att1 = outputs["attention"].chunk(2)
        d0 = F.normalize(sample_at(desc0, corr["pts0"], image_hw), dim=-1)
        d1 = F.normalize(sample_at(desc1, corr["pts1"], image_hw), dim=-1)
        a0 = sample_at(att0, corr["pts0"], image_hw)[..., 0]
        a1 = sample_at(att1, corr["pts1"], image_hw)[..., 0]
        return descriptor_loss(d0, d1, a0, a1, corr["valid"], corr["not_search"],
                               self.config.des_margin, self.config.des_temperature)
