"""Validation while training: the loss terms on held-out pairs and the relative-pose AUC of the current model on
a pose manifest, through `labelgen eval pose`'s protocol (PoseValidation is this package's one use of
labelgen.eval)."""
from __future__ import annotations

import sys
from collections import OrderedDict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
from tqdm import tqdm

from ..errors import InputError, record_line
from ..fields import STABILITY_VALID
from .export import extract_images, read_rgb, to_tensor
from .losses import GESSLoss
from .model.heads import split_vector_field
from .train_recipe import Config, ValConfig

ROOT_HINT = "set train.val.root to the folder the manifest's image paths are relative to"


class _ModelFeatures:
    """The feature source PoseProtocol.evaluate reads (get(item) -> features, extractor.name): the model's features of
    an image, extracted when first asked for and kept in a small LRU (pairs come grouped by scene; a
    validation set of thousands of images is not held in memory). `failures`: key -> the error of each image
    that could not be described."""

    def __init__(self, model, long_side: int | None, max_keypoints: int, lru_size: int = 64):
        self.extractor = SimpleNamespace(name="validation")
        self.model, self.long_side, self.max_keypoints, self.lru_size = model, long_side, max_keypoints, lru_size
        self.recent: OrderedDict[str, dict | Exception] = OrderedDict()
        self.failures: dict[str, Exception] = {}

    def _extract(self, item) -> dict | Exception:
        native = {}

        def load(item):
            rgb, native["hw"] = read_rgb(item.path, self.long_side)
            return to_tensor(rgb)

        [(_, features)] = extract_images(self.model, [item], load, top_k=self.max_keypoints)
        if isinstance(features, Exception):
            self.failures[item.key] = features
        else:
            h, w = native["hw"]
            features["native_size"] = np.array([w, h], dtype=np.int64)
        return features

    def get(self, item) -> dict:
        if item.key not in self.recent:
            self.recent[item.key] = self._extract(item)
            if len(self.recent) > self.lru_size:
                self.recent.popitem(last=False)
        self.recent.move_to_end(item.key)
        features = self.recent[item.key]
        if isinstance(features, Exception):
            raise features
        return features


def _failure_line(error: Exception) -> str:
    return record_line(error.to_record()) if isinstance(error, InputError) else f"{type(error).__name__}: {error}"


class PoseValidation:
    """The pairs of train.val.manifest, read and checked when training starts (a missing or unparsable manifest,
    a pair that can never be evaluated or an image not under train.val.root fails then, not at the first
    validation); __call__(model) -> {"pose/auc@5", "pose/auc@10", "pose/auc@20" (percent), "pose/pairs_evaluated"}
    by labelgen.eval.pose: mutual-NN matches, essential-matrix RANSAC (val.ransac_px), the LoFTR / LightGlue
    error AUC. A validation in which no pair could be evaluated (every image gone) warns naming the first
    failure and gives no AUC, so best.pt is never chosen from it."""

    def __init__(self, val: ValConfig):
        from ..eval.pose import PoseProtocol

        self.val = val
        manifest, root = Path(val.manifest), Path(val.root)
        if not manifest.is_file():
            raise InputError("train.val.manifest not found", path=manifest, kind="missing_manifest",
                             hint="write it with `labelgen index megadepth`, or fix train.val.manifest")
        if not root.is_dir():
            raise InputError("train.val.root is not a folder", path=root, kind="missing_input", hint=ROOT_HINT)
        self.protocol = PoseProtocol(manifest, root, Path(val.pairs) if val.pairs else None,
                                     ransac_px=val.ransac_px, progress=False)
        self.protocol.command = "labelgen train: validation"  # the protocol's failed-pairs line names the trainer
        self.pairs = self.protocol.load_pairs()
        self._check()

    def _check(self) -> None:
        failed = [pair for pair in self.pairs if pair.failure is not None]
        if failed:
            raise InputError(f"{len(failed)} of {len(self.pairs)} pairs of train.val.manifest can never be "
                             f"evaluated; the first: {record_line(failed[0].failure)}", path=self.val.manifest,
                             kind="bad_manifest", hint="fix the manifest or its pairs file (train.val.pairs)")
        images = {item.path for pair in self.pairs for item in pair.items}
        missing = sorted(path for path in images if not path.is_file())
        if missing:
            raise InputError(f"{len(missing)} of {len(images)} images of train.val.manifest are not under "
                             f"train.val.root (the first: {missing[0]})", path=self.val.root, kind="missing_image",
                             hint=ROOT_HINT)

    def __call__(self, model) -> dict[str, float]:
        source = _ModelFeatures(model, self.val.resize, self.val.max_keypoints)
        result = self.protocol.evaluate(self.pairs, source)
        evaluated = [pair for pair in self.pairs if not any(item.key in source.failures for item in pair.items)]
        if len(evaluated) < len(self.pairs):
            first = _failure_line(next(iter(source.failures.values())))
            if evaluated:
                tqdm.write(f"labelgen train: warning: validation: {len(self.pairs) - len(evaluated)} of "
                           f"{len(self.pairs)} pose pairs not evaluated (they count as failed); the first "
                           f"failure: {first}", file=sys.stderr)
            else:
                tqdm.write(f"labelgen train: warning: validation evaluated none of the {len(self.pairs)} pose "
                           f"pairs, so no pose AUC is logged and best.pt is not chosen from it; the first "
                           f"failure: {first}", file=sys.stderr)
                return {"pose/pairs_evaluated": 0.0}
        return {**{f"pose/{key}": value for key, value in result.items() if key.startswith("auc@")},
                "pose/pairs_evaluated": float(len(evaluated))}


def _gray(x: torch.Tensor) -> torch.Tensor:
    """(H,W) in [0,1] -> (3,H,W) for a tiled image."""
    return x.clamp(0, 1).float().expand(3, *x.shape)


def map_panel(outputs: dict, batch: dict) -> torch.Tensor | None:
    """(3,H,5W) image of the first view of a batch: the image, predicted reliability |V| and its label
    (semantic_weight, black where not sn_valid), predicted stability and its label (black where it is not
    valid). None for a model without the aux heads."""
    if "sn_vector" not in outputs:
        return None
    view = batch["view0"]
    size = view["image"].shape[-2:]
    _, magnitude = split_vector_field(torch.nn.functional.interpolate(
        outputs["sn_vector"][:1].float(), size=size, mode="bilinear", align_corners=False))
    tiles = [view["image"][0].float(), _gray(magnitude[0, 0]),
             _gray(view["semantic_weight"][0] * view["sn_valid"][0]), _gray(outputs["stability"][0, 0]),
             _gray(view["stability"][0] * view[STABILITY_VALID][0])]
    return torch.cat([tile.cpu() for tile in tiles], dim=2)


class Validator:
    """__call__(model) -> {"loss/<term>": mean over the held-out batches, "pose/auc@T": ...} and the map panel
    of the first held-out batch (or None). The held-out batches are the same every time (epoch 0 crops)."""

    def __init__(self, config: Config, device, loader=None):
        self.config, self.device, self.loader = config, device, loader
        self.loss_fn = GESSLoss(config.loss)
        self.pose = PoseValidation(config.train.val) if config.train.val.manifest is not None else None

    @torch.no_grad()
    def __call__(self, model, autocast) -> tuple[dict[str, float], torch.Tensor | None]:
        from .loop import to_device

        was_training = model.training
        model.eval()
        metrics, panel = {}, None
        try:
            if self.loader is not None:
                sums, count = {}, 0
                self.loader.batch_sampler.set_position(0, 0)
                for k, batch in enumerate(self.loader):
                    if k >= self.config.train.val.batches:
                        break
                    batch = to_device(batch, self.device)
                    images = torch.cat([batch["view0"]["image"], batch["view1"]["image"]], dim=0)
                    with autocast():
                        outputs = model(images)
                    terms = self.loss_fn({key: value.float() for key, value in outputs.items()}, batch)
                    for key, value in terms.items():
                        sums[key] = sums.get(key, 0.0) + value
                    count += 1
                    if panel is None:
                        panel = map_panel(outputs, batch)
                metrics.update({f"loss/{key}": float(value) / count for key, value in sums.items()} if count else {})
            if self.pose is not None:
                metrics.update(self.pose(model))
        finally:
            model.train(was_training)
        return metrics, panel
