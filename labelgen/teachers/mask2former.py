"""teachers.segmentation: mask2former, a panoptic Mask2Former through `transformers` (stands in for ODISE).

The inputs are prepared on the model's device in torch (preprocess.py), as the checkpoint's image processor
config says and equal to transformers' PIL processor within 1/255 per pixel; the panoptic post-processing is
labelgen's (panoptic.py: transformers' algorithm, vectorised on the model's device). Its segments' label ids are the
contiguous index into the checkpoint's config.id2label (not COCO category ids).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ConfigError, one_line
from .checkpoints import key_mismatch
from .device import autocast
from .panoptic import Panoptic, PanopticSettings, panoptic_segments
from .preprocess import image_preprocess
from .teacher_section import SegmentationTeacherConfig


def load_mask2former(checkpoint: Path, device: str):
    """(model, image processor) from a save_pretrained folder; missing or unexpected weights are a
    ConfigError naming them. The processor is transformers' PIL one (its config read; its post-processing
    serves benchmarks/teachers.py): its default backend needs torchvision."""
    from transformers import Mask2FormerForUniversalSegmentation
    from transformers.models.mask2former.image_processing_pil_mask2former import Mask2FormerImageProcessorPil
    from transformers.utils import logging as transformers_logging

    transformers_logging.disable_progress_bar()  # a "Loading weights" bar per worker would garble the run's
    verbosity = transformers_logging.get_verbosity()
    # its load report (a table per worker) is silenced: key_mismatch names what does not fit, in one line
    transformers_logging.set_verbosity_error()
    try:
        model, info = Mask2FormerForUniversalSegmentation.from_pretrained(
            checkpoint, output_loading_info=True, local_files_only=True, ignore_mismatched_sizes=True)
        processor = Mask2FormerImageProcessorPil.from_pretrained(checkpoint, local_files_only=True)
    except (OSError, ValueError, RuntimeError) as err:
        raise ConfigError(f"not a Mask2Former checkpoint folder ({type(err).__name__}: {one_line(err)})", path=checkpoint,
                          kind="bad_checkpoint", hint="give a folder written by save_pretrained (config.json, "
                          "model.safetensors, preprocessor_config.json) or a cached hub id") from None
    finally:
        transformers_logging.set_verbosity(verbosity)
    key_mismatch(info.get("missing_keys", ()), info.get("unexpected_keys", ()), path=checkpoint, what="Mask2Former",
                 mismatched=[entry[0] if isinstance(entry, tuple) else entry for entry in info.get("mismatched_keys", ())])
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
        self.preprocess = image_preprocess(self.processor, checkpoint)
        self.id2label = {int(k): v for k, v in self.model.config.id2label.items()}
        self.settings = PanopticSettings(cfg.threshold, cfg.mask_threshold, cfg.overlap_mask_area_threshold)

    def prepare_inputs(self, images: np.ndarray) -> dict:
        """The model's inputs (pixel_values, pixel_mask) on its device of same-size images (B, H, W, 3); the
        teacher stage prepares the next forward's in a background thread while this one runs (stage.py)."""
        import torch

        with torch.inference_mode():
            return self.preprocess(images, self.device)

    def panoptic(self, images: np.ndarray, inputs: dict | None = None) -> list[Panoptic]:
        """The panoptic results (segment ids, their label ids) of same-size images (B, H, W, 3) at their size;
        inputs: prepare_inputs(images), when already made."""
        import torch

        inputs = self.prepare_inputs(images) if inputs is None else inputs
        with torch.inference_mode(), autocast(self.device, self.cfg.precision):
            outputs = self.model(**inputs)
        return panoptic_segments(outputs.class_queries_logits, outputs.masks_queries_logits, images.shape[1:3],
                                 self.settings)

    def predict(self, images: np.ndarray, inputs: dict | None = None) -> list[dict]:
        return [{"ids": result.ids, "names": {k: str(self.id2label[label]) for k, label in result.segments.items()}}
                for result in self.panoptic(images, inputs)]
