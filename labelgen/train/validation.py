"""Validation while training: the loss terms on held-out pairs, the map panel, and the relative-pose AUC of the
current model on a pose manifest by the pose scorer the trainer's command passes in (labelgen.eval.pose_validation:
the trainer itself imports nothing of labelgen.eval)."""
from __future__ import annotations

from collections.abc import Callable

import torch

from ..fields import STABILITY_VALID
from .losses import GESSLoss
from .model.heads import split_vector_field
from .train_recipe import Config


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
    of the first held-out batch (or None). The held-out batches are the same every time (epoch 0 crops).
    pose: model -> {"pose/...": value} (eval.pose_validation.PoseValidation), or None for no pose AUC."""

    def __init__(self, config: Config, device, loader=None,
                 pose: Callable[[object], dict[str, float]] | None = None):
        self.config, self.device, self.loader, self.pose = config, device, loader, pose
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
            if self.pose is not None:
                metrics.update(self.pose(model))
        finally:
            model.train(was_training)
        return metrics, panel
