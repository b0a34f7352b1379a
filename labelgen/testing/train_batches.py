"""Synthetic pair batches in the PairDataset contract, for tests and benchmarks (no data on disk needed).

Each pair: a textured image of two planar regions (top: normal (0,0,-1), class stable; bottom: normal
(0,-0.6,-0.8), class short_term) and its cyclic shift as view 1, so correspondences are exact.
"""
from __future__ import annotations

import torch

from ..fields import STABILITY_VALID, map_fields
from ..spec import DEFAULT_CLASS_WEIGHTS, IGNORE_CLASS

TOP_NORMAL = (0.0, 0.0, -1.0)
BOTTOM_NORMAL = (0.0, -0.6, -0.8)
NOT_SEARCH_RADIUS = 16.0


def _view(image: torch.Tensor, keypoints: torch.Tensor, shift: tuple[int, int]) -> dict[str, torch.Tensor]:
    """Labels of one view from its (3,H,W) image; `keypoints` (M,2) xy integer pixels of view 0."""
    _, h, w = image.shape
    dy, dx = shift
    rows = torch.arange(h).unsqueeze(1).expand(h, w)
    top = (rows < h // 2).roll(dy, dims=0)
    normal = torch.where(top, torch.tensor(TOP_NORMAL)[:, None, None], torch.tensor(BOTTOM_NORMAL)[:, None, None])
    semantic = torch.where(top, 1, 3).to(torch.int64)
    semantic[:, :2] = IGNORE_CLASS  # an unlabelled strip on the left edge
    sn_valid = semantic != IGNORE_CLASS
    weight = torch.tensor(DEFAULT_CLASS_WEIGHTS)[semantic.clamp_max(3)] * sn_valid
    edge = (rows - h // 2).abs() <= 1
    stability = torch.where(edge.roll(dy, dims=0), 0.2, 1.0)
    heat = torch.zeros(h, w)
    kx, ky = (keypoints[:, 0].long() + dx) % w, (keypoints[:, 1].long() + dy) % h
    heat[ky, kx] = 1.0
    border = torch.zeros(h, w, dtype=torch.bool)
    border[1:-1, 1:-1] = True
    view = {"image": image, "depth": torch.full((h, w), 5.0), "K": torch.tensor(
                [[float(w), 0, w / 2], [0, float(w), h / 2], [0, 0, 1]]),
            "normal": normal, "normal_valid": torch.ones(h, w, dtype=torch.bool), "semantic": semantic,
            "semantic_weight": weight, "stability": stability, STABILITY_VALID: border,
            "sn_vector": normal * weight, "sn_valid": sn_valid, "keypoint_heatmap": heat,
            "keypoint_valid": torch.ones(h, w, dtype=torch.bool)}
    for field in map_fields():  # labels added to the field table: present, at their fill value
        if field.name not in view:
            view[field.name] = _filled(field, (h, w))
    return view


def _filled(field, hw: tuple[int, int]) -> torch.Tensor:
    """A map field in the trainer's tensor form, every pixel at the field's fill value."""
    dtype = {"float": torch.float32, "index": torch.int64, "mask": torch.bool, "image": torch.float32}[field.tensor]
    shape = hw if field.channels is None else (field.channels, *hw)
    return torch.full(shape, field.fill, dtype=dtype)


def synthetic_pair(hw: tuple[int, int] = (32, 32), n_points: int = 16, shift: tuple[int, int] = (2, 3),
                   seed: int = 0) -> dict:
    """One item {"view0", "view1", "corr"} as PairDataset yields it (no batch dimension)."""
    gen = torch.Generator().manual_seed(seed)
    h, w = hw
    rows = torch.arange(h).unsqueeze(1).expand(h, w)
    tint = torch.where(rows < h // 2, torch.tensor([0.8, 0.3, 0.2])[:, None, None],
                       torch.tensor([0.2, 0.4, 0.8])[:, None, None])
    image0 = (0.5 * tint + 0.5 * torch.rand(3, h, w, generator=gen)).clamp(0, 1)
    image1 = image0.roll(shift, dims=(1, 2))
    pts0 = torch.stack([torch.randint(0, w, (n_points,), generator=gen),
                        torch.randint(0, h, (n_points,), generator=gen)], dim=1).float()
    pts1 = torch.stack([(pts0[:, 0] + shift[1]) % w, (pts0[:, 1] + shift[0]) % h], dim=1)
    not_search = torch.cdist(pts1, pts1) < NOT_SEARCH_RADIUS
    corr = {"pts0": pts0, "pts1": pts1, "valid": torch.ones(n_points, dtype=torch.bool), "not_search": not_search}
    return {"view0": _view(image0, pts0, (0, 0)), "view1": _view(image1, pts0, shift), "corr": corr}


def synthetic_batches(n_batches: int, batch_size: int, hw: tuple[int, int] = (32, 32), n_points: int = 16,
                      seed: int = 0) -> list[dict]:
    """`n_batches` default-collated batches of distinct synthetic pairs."""
    from torch.utils.data import default_collate

    return [default_collate([synthetic_pair(hw, n_points, seed=seed + b * batch_size + i)
                             for i in range(batch_size)]) for b in range(n_batches)]
