"""Validation while training: the loss terms on held-out pairs and the relative-pose AUC of the current model on
a pose manifest, through `labelgen eval pose`'s protocol (pose_auc is this package's one call into labelgen.eval)."""
from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from .export import extract_images, read_rgb, to_tensor
from .losses import GESSLoss
from .model.heads import split_vector_field
from .train_recipe import Config, ValConfig


class _ModelFeatures:
    """The feature source PoseProtocol.evaluate reads (get(item) -> features, extractor.name): the model's features of
    an image, extracted when first asked for and kept in a small LRU (pairs come grouped by scene; a
    validation set of thousands of images is not held in memory)."""

    def __init__(self, model, long_side: int | None, max_keypoints: int, lru_size: int = 64):
        self.extractor = SimpleNamespace(name="validation")
        self.model, self.long_side, self.max_keypoints, self.lru_size = model, long_side, max_keypoints, lru_size
        self.recent: OrderedDict[str, dict | Exception] = OrderedDict()

    def _extract(self, item) -> dict | Exception:
        native = {}

        def load(item):
            rgb, native["hw"] = read_rgb(item.path, self.long_side)
            return to_tensor(rgb)

        [(_, features)] = extract_images(self.model, [item], load, top_k=self.max_keypoints)
        if not isinstance(features, Exception):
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


def pose_auc(model, val: ValConfig) -> dict[str, float]:
    """{"auc@5", "auc@10", "auc@20"} (percent) of `model` on val.manifest's pairs by labelgen.eval.pose: mutual-NN
    matches, essential-matrix RANSAC (val.ransac_px), the LoFTR / LightGlue error AUC."""
    from ..eval.pose import PoseProtocol

    protocol = PoseProtocol(Path(val.manifest), Path(val.root), Path(val.pairs) if val.pairs else None,
                            ransac_px=val.ransac_px, progress=False)
    protocol.command = "labelgen train"
    result = protocol.evaluate(protocol.load_pairs(), _ModelFeatures(model, val.resize, val.max_keypoints))
    return {key: value for key, value in result.items() if key.startswith("auc@")}


def _gray(x: torch.Tensor) -> torch.Tensor:
    """(H,W) in [0,1] -> (3,H,W) for a tiled image."""
    return x.clamp(0, 1).float().expand(3, *x.shape)


def map_panel(outputs: dict, batch: dict) -> torch.Tensor | None:
    """(3,H,5W) image of the first view of a batch: the image, predicted reliability |V| and its label
    (semantic_weight, black where not sn_valid), predicted stability and its label (black where not
    stability_valid). None for a model without the aux heads."""
    if "sn_vector" not in outputs:
        return None
    view = batch["view0"]
    size = view["image"].shape[-2:]
    _, magnitude = split_vector_field(torch.nn.functional.interpolate(
        outputs["sn_vector"][:1].float(), size=size, mode="bilinear", align_corners=False))
    tiles = [view["image"][0].float(), _gray(magnitude[0, 0]),
             _gray(view["semantic_weight"][0] * view["sn_valid"][0]), _gray(outputs["stability"][0, 0]),
             _gray(view["stability"][0] * view["stability_valid"][0])]
    return torch.cat([tile.cpu() for tile in tiles], dim=2)


class Validator:
    """__call__(model) -> {"loss/<term>": mean over the held-out batches, "pose/auc@T": ...} and the map panel
    of the first held-out batch (or None). The held-out batches are the same every time (epoch 0 crops)."""

    def __init__(self, config: Config, device, loader=None):
        self.config, self.device, self.loader = config, device, loader
        self.loss_fn = GESSLoss(config.loss)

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
            if self.config.train.val.manifest is not None:
                aucs = pose_auc(model, self.config.train.val)
                metrics.update({f"pose/{key}": value for key, value in aucs.items()})
        finally:
            model.train(was_training)
        return metrics, panel
