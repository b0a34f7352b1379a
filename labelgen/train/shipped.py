"""GESS with its keypoint selection in one module, written so that torch.export (ONNX) and torch.jit.trace keep
the batch and image size dynamic: what `labelgen export-model` ships, and the selection export-features uses."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

PADDING_SCORE = -1.0  # the score of an output row that is no keypoint (fewer local maxima than top_k)


def pad_to_8(images: torch.Tensor) -> torch.Tensor:
    """(B,3,H,W) -> (B,3,H8,W8), H8 and W8 the next multiples of 8, edge pixels repeated (the backbone's
    strides need them; keypoints are never detected in the padding)."""
    h, w = images.shape[-2], images.shape[-1]
    return F.pad(images, (0, (w + 7) // 8 * 8 - w, 0, (h + 7) // 8 * 8 - h), mode="replicate")


def select_keypoints(heatmap: torch.Tensor, height: int, width: int, radius: int,
                     top_k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Local maxima (> 0) of the (B,H8,W8) score map of a padded image within (2 radius + 1)^2 windows, only
    inside its first `height` rows and `width` columns (as if the map were cropped there), best first.
    -> keypoints (B,top_k,2) f32 xy pixels (integer centres: no subpixel refinement), scores (B,top_k); rows
    past an image's last maximum have score PADDING_SCORE."""
    b, hp, wp = heatmap.shape
    rows = torch.arange(hp, device=heatmap.device)[:, None]
    columns = torch.arange(wp, device=heatmap.device)[None, :]
    heat = torch.where((rows < height) & (columns < width), heatmap, PADDING_SCORE)
    pooled = F.max_pool2d(heat[:, None], 2 * radius + 1, stride=1, padding=radius)[:, 0]
    candidates = torch.where((heat == pooled) & (heat > 0), heat, PADDING_SCORE).flatten(1)
    # top_k padding entries make topk valid on an image of fewer than top_k pixels, at any traced size
    candidates = torch.cat([candidates, candidates.new_full((b, top_k), PADDING_SCORE)], dim=1)
    scores, index = torch.topk(candidates, top_k, dim=1)
    y = torch.div(index, wp, rounding_mode="floor")
    return torch.stack([index - y * wp, y], dim=-1).float(), scores


def sample_descriptors(descriptors: torch.Tensor, keypoints: torch.Tensor, padded_hw) -> torch.Tensor:
    """Unit-norm bilinear samples of the (B,D,h,w) descriptor map at keypoints (B,N,2) xy pixels of the padded
    (H8,W8) image -> (B,N,D); losses.sample_at's sampling, its scale computed in the graph (export-friendly)."""
    size = torch.stack([keypoints.new_ones(()) * padded_hw[1], keypoints.new_ones(()) * padded_hw[0]])
    grid = ((keypoints + 0.5) * 2.0 / size - 1.0).unsqueeze(2)
    sampled = F.grid_sample(descriptors, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return F.normalize(sampled[..., 0].transpose(1, 2), dim=-1)


class ShippedGESS(nn.Module):
    """forward(images (B,3,H,W) f32 RGB in [0,1], any H, W) -> keypoints (B,top_k,2) f32 xy pixels, scores
    (B,top_k) f32 (PADDING_SCORE: no keypoint), descriptors (B,top_k,D) f32 unit-norm: export-features'
    extraction (a model in eval mode gives its features)."""

    def __init__(self, model: nn.Module, top_k: int = 2048, nms: int = 4):
        super().__init__()
        self.model, self.top_k, self.nms = model, top_k, nms

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        padded = pad_to_8(images)
        out = self.model(padded)
        keypoints, scores = select_keypoints(out["heatmap"][:, 0], images.shape[-2], images.shape[-1],
                                             self.nms, self.top_k)
        descriptors = sample_descriptors(out["descriptors"], keypoints, padded.shape[-2:])
        return keypoints, scores, descriptors
