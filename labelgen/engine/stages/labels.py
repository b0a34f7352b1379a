"""Stage 2, labels: raw samples on their native grid -> every label on the stored grid (+ keypoints)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from itertools import groupby

from ...fields import stored_label_names
from ...io.sample import RawSample
from ...labels import compute_labels_batch
from ...ops.keypoint_config import KeypointConfig
from ...ops.keypoint_responses import get_response
from ...ops.keypoints import detect_keypoints
from ...ops.resize import resize_sample_arrays, stored_size
from ...ops.stacking import stack_maps
from ...spec import LabelSpec


@dataclass(frozen=True)
class LabelStageConfig:
    spec: LabelSpec = field(default_factory=LabelSpec)
    long_side: int | None = 1024
    keypoints: KeypointConfig = field(default_factory=KeypointConfig)
    device: str = "cpu"          # a resolved torch device name
    batch_size: int = 8          # images per labelling call (on_device: 1 on the CPU)

    def on_device(self, device: str) -> LabelStageConfig:
        """This stage on a resolved device, labelling as many images per call as the device takes."""
        return replace(self, device=device, batch_size=images_per_call(self.batch_size, gpu=device != "cpu"))


def images_per_call(batch_size: int, *, gpu: bool) -> int:
    """How many images one labelling call takes: batch_size on a GPU; one on the CPU, whose kernels loop over
    a batch's images anyway (stacking them would only copy every map)."""
    return batch_size if gpu else 1


def _on_stored_grid(raw: RawSample, long_side: int | None) -> dict:
    native = raw.image.shape[:2]
    stored = stored_size(native, long_side)
    arrays = resize_sample_arrays(raw.image, raw.depth, raw.K, hw=stored, normals=raw.normals, classes=raw.classes)
    arrays.update(name=raw.name, pose=raw.pose, native_hw=native, sources=raw.sources, unmapped=raw.unmapped,
                  normal_source="depth" if raw.normals is None else "given",
                  # at native size the source JPEG is stored as it is: no re-encoding loss, no encoding time
                  image_jpeg=raw.image_jpeg if stored == native else None)
    return arrays


def _stored_keys(sample: dict) -> tuple[str, ...]:
    """Normals computed from depth are not stored (the reader recomputes them), so only their mask is made."""
    return tuple(key for key in stored_label_names() if key != "normal" or sample["normal_source"] != "depth")


def _batch_key(sample: dict):
    return sample["depth"].shape, sample["normals"] is None, sample["classes"] is None


def _batches(samples: list[dict], key, size: int):
    """Lists of at most ``size`` samples with equal key(sample)."""
    order = sorted(range(len(samples)), key=lambda i: key(samples[i]))
    for _, group in groupby(order, key=lambda i: key(samples[i])):
        members = list(group)
        for start in range(0, len(members), size):
            yield [samples[i] for i in members[start:start + size]]


def label_samples(raws: list[RawSample], cfg: LabelStageConfig) -> list[dict]:
    """Samples ready for the shard writer, in input order. Same-size samples with the same inputs are
    labelled together, cfg.batch_size at a time (LabelStageConfig.on_device: one at a time on the CPU)."""
    samples = [_on_stored_grid(raw, cfg.long_side) for raw in raws]
    for batch in _batches(samples, _batch_key, cfg.batch_size):
        first = batch[0]
        labels = compute_labels_batch(
            stack_maps([s["depth"] for s in batch]), stack_maps([s["K"] for s in batch]),
            classes=None if first["classes"] is None else stack_maps([s["classes"] for s in batch]),
            normals=None if first["normals"] is None else stack_maps([s["normals"] for s in batch]),
            spec=cfg.spec, device=cfg.device, keys=_stored_keys(first))
        for k, sample in enumerate(batch):
            sample.update({key: value[k] for key, value in labels.items()})
    if cfg.keypoints.enabled:
        _add_keypoints(samples, cfg)
    return samples


def _add_keypoints(samples: list[dict], cfg: LabelStageConfig) -> None:
    """Keypoint targets of every sample: batched by image size on a CUDA device when the detector has a torch
    response, else one image at a time on the CPU (OpenCV-only detectors such as FAST)."""
    if cfg.device.startswith("cuda"):  # keypoints_torch imports torch: only where the device is a GPU
        from ...ops.keypoints_torch import detect_keypoints_batch, has_torch_response

        if has_torch_response(get_response(cfg.keypoints.detector)):
            for batch in _batches(samples, lambda sample: sample["image"].shape, cfg.batch_size):
                found = detect_keypoints_batch([sample["image"] for sample in batch], cfg.keypoints, cfg.device)
                for sample, (xy, scores) in zip(batch, found):
                    sample["keypoints"], sample["keypoint_scores"] = xy, scores
            return
    for sample in samples:
        sample["keypoints"], sample["keypoint_scores"] = detect_keypoints(sample["image"], cfg.keypoints)
