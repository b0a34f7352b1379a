"""teachers.segmentation: mask2former, a panoptic Mask2Former through `transformers` (stands in for ODISE).

Its post_process_panoptic_segmentation gives a segment-id map and segments_info entries whose `label_id`
is the contiguous index into the checkpoint's config.id2label (not a COCO category id); an entry can repeat
for fused stuff classes, so entries are de-duplicated by segment id.
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .checkpoints import key_mismatch
from .teacher_section import SegmentationTeacherConfig

AUTOCAST_DTYPES = {"fp16": "float16", "bf16": "bfloat16"}


def segments_from_panoptic(segmentation: np.ndarray, segments_info: list[dict], id2label: dict) -> dict:
    """transformers' panoptic result -> {"ids": int32 (H, W), 0 = void, "names": {segment id: category name}}.
    Pixels whose id no segment names (transformers marks them -1 or 0) become void."""
    names = {}
    for segment in segments_info:
        names.setdefault(int(segment["id"]), str(id2label[int(segment["label_id"])]))
    ids = np.asarray(segmentation).astype(np.int32)
    known = np.isin(ids, np.fromiter(names, np.int32, len(names)))
    return {"ids": np.where(known, ids, 0).astype(np.int32), "names": names}


def load_mask2former(checkpoint: Path, device: str):
    """(model, image processor) from a save_pretrained folder; missing or unexpected weights are a
    ConfigError naming them. The processor is transformers' PIL one: its default backend needs torchvision."""
    from transformers import Mask2FormerForUniversalSegmentation
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil
    from transformers.utils import logging as transformers_logging

    transformers_logging.disable_progress_bar()  # a "Loading weights" bar per worker would garble the run's
    try:
        model, info = Mask2FormerForUniversalSegmentation.from_pretrained(
            checkpoint, output_loading_info=True, local_files_only=True)
        processor = Mask2FormerImageProcessorPil.from_pretrained(checkpoint, local_files_only=True)
    except (OSError, ValueError, RuntimeError) as err:
        raise ConfigError(f"not a Mask2Former checkpoint folder ({type(err).__name__}: {err})", path=checkpoint,
                          kind="bad_checkpoint", hint="give a folder written by save_pretrained (config.json, "
                          "model.safetensors, preprocessor_config.json) or a cached hub id") from None
    key_mismatch(info.get("missing_keys", ()), [*info.get("unexpected_keys", ()), *info.get("mismatched_keys", ())],
                 path=checkpoint, what="Mask2Former")
    return model.to(device).eval(), processor


class Mask2FormerSegmentation:
    """A panoptic Mask2Former on one device; predict() takes same-size uint8 RGB images (B, H, W, 3)."""

    def __init__(self, cfg: SegmentationTeacherConfig, checkpoint: Path | None, device: str):
        if checkpoint is None:
            raise ConfigError("teachers.segmentation.model=mask2former needs teachers.segmentation.checkpoint",
                              hint="e.g. --set teachers.segmentation.checkpoint="
                                   "facebook/mask2former-swin-large-coco-panoptic")
        self.cfg, self.device = cfg, device
        self.model, self.processor = load_mask2former(checkpoint, device)
        self.id2label = {int(k): v for k, v in self.model.config.id2label.items()}

    def panoptic(self, images: np.ndarray) -> list[dict]:
        """transformers' post_process_panoptic_segmentation results at the images' size."""
        import torch

        inputs = self.processor(images=list(images), return_tensors="pt").to(self.device)
        autocast = (torch.autocast("cuda", dtype=getattr(torch, AUTOCAST_DTYPES[self.cfg.precision]))
                    if self.device.startswith("cuda") and self.cfg.precision in AUTOCAST_DTYPES
                    else contextlib.nullcontext())
        with torch.inference_mode(), autocast:
            outputs = self.model(**inputs)
        outputs.class_queries_logits = outputs.class_queries_logits.float()
        outputs.masks_queries_logits = outputs.masks_queries_logits.float()
        return self.processor.post_process_panoptic_segmentation(
            outputs, threshold=self.cfg.threshold, mask_threshold=self.cfg.mask_threshold,
            overlap_mask_area_threshold=self.cfg.overlap_mask_area_threshold, label_ids_to_fuse=set(),
            target_sizes=[images.shape[1:3]] * len(images))

    def predict(self, images: np.ndarray) -> list[dict]:
        return [segments_from_panoptic(result["segmentation"].cpu().numpy(), result["segments_info"], self.id2label)
                for result in self.panoptic(images)]
