"""Panoptic post-processing of a Mask2Former's query outputs, vectorised over the queries on the model's device:
the algorithm of transformers' `post_process_panoptic_segmentation` (5.x), which loops over the queries in Python
and resizes every query's mask, dropped or not.

Per image: class scores and labels from the softmax; queries of the no-object class or with a score <= threshold
are dropped before any mask is resized (interpolation is per channel, so this changes nothing); the kept masks
are resized as transformers resizes them (logits to 384 x 384, sigmoid, then probabilities to the target size,
bilinear), weighted by their score; each pixel goes to the query of highest weighted probability; a query keeps
its segment when its pixel area over its area of weighted probability >= mask_threshold is >
overlap_mask_area_threshold; segment ids count the kept queries in query order, the queries of one class in
`label_ids_to_fuse` sharing the first one's id.

Where this differs from transformers (tests/teachers/test_panoptic.py shows each):
  - a query fused into an earlier segment does not reset the id counter (transformers then gives the next new
    segment an id already in use, so two segments share it) and gives no repeated segments entry;
  - an image without a kept segment is all 0 (void), not -1.
Otherwise the segment map and segments are the same: identical ops in the same order, on CPU bit for bit; on
CUDA a pixel whose two best weighted probabilities are equal to float precision may go to the other query.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# transformers resizes the mask logits to this size before the target size, for every checkpoint
TRANSFORMERS_MASK_SIZE = (384, 384)


@dataclass(frozen=True)
class PanopticSettings:
    threshold: float = 0.8
    mask_threshold: float = 0.5
    overlap_mask_area_threshold: float = 0.8
    label_ids_to_fuse: frozenset[int] = frozenset()


@dataclass(frozen=True)
class Panoptic:
    """One image's result: ids int32 (H, W) numpy, 0 = void; segments {segment id: label id} (the contiguous
    index into the checkpoint's id2label)."""

    ids: np.ndarray
    segments: dict[int, int]


def panoptic_segments(class_logits, mask_logits, target_hw: tuple[int, int],
                      settings: PanopticSettings) -> list[Panoptic]:
    """class_logits float (B, Q, C + 1), the last class being "no object"; mask_logits float (B, Q, h, w),
    both torch tensors on the model's device -> one Panoptic per image at target_hw (H, W)."""
    import torch

    with torch.inference_mode():
        scores, labels = torch.softmax(class_logits.float(), dim=-1).max(-1)              # (B, Q)
        keep = (labels != class_logits.shape[-1] - 1) & (scores > settings.threshold)
        return [_one_image(mask_logits[i][keep[i]].float(), scores[i][keep[i]], labels[i][keep[i]], target_hw,
                           settings) for i in range(len(class_logits))]


def _one_image(mask_logits, scores, labels, target_hw, settings: PanopticSettings) -> Panoptic:
    """mask_logits (K, h, w), scores (K,), labels (K,) of the kept queries."""
    import torch
    from torch.nn.functional import interpolate

    if len(labels) == 0:
        return Panoptic(np.zeros(target_hw, np.int32), {})
    probs = interpolate(mask_logits[None], size=TRANSFORMERS_MASK_SIZE, mode="bilinear", align_corners=False).sigmoid()
    probs = interpolate(probs, size=tuple(target_hw), mode="bilinear", align_corners=False)[0]
    probs *= scores.view(-1, 1, 1)                                                       # (K, H, W)
    owner = probs.argmax(0)                                                              # (H, W)
    area = torch.bincount(owner.flatten(), minlength=len(labels))
    original = (probs >= settings.mask_threshold).sum((1, 2))
    kept = (area > 0) & (original > 0)
    kept &= area / original.clamp(min=1) > settings.overlap_mask_area_threshold
    segment_of_query, segments = _segment_ids(kept.tolist(), labels.tolist(), settings.label_ids_to_fuse)
    lookup = torch.tensor(segment_of_query, dtype=torch.int32, device=owner.device)
    return Panoptic(lookup[owner].cpu().numpy(), segments)


def _segment_ids(kept: list[bool], labels: list[int], fuse: frozenset[int]) -> tuple[list[int], dict[int, int]]:
    """(segment id of each query, 0 where dropped; {segment id: label id})."""
    of_query, segments, fused, last = [], {}, {}, 0
    for keep, label in zip(kept, labels):
        if not keep:
            of_query.append(0)
            continue
        if label in fused:
            of_query.append(fused[label])
            continue
        last += 1
        of_query.append(last)
        segments[last] = label
        if label in fuse:
            fused[label] = last
    return of_query, segments
