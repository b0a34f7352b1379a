"""The training loop: Adam with linear LR decay over any source of pair batches, resumable from checkpoints."""
from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from ..errors import ConfigError, InputError, LabelgenError
from .checkpoint import load_checkpoint, save_checkpoint
from .config import Config
from .log import LossLog
from .losses import GESSLoss

# batches of one epoch, from batch `start` on: (epoch, start) -> iterable of pair batches
EpochSource = Callable[[int, int], Iterable[dict]]


def checkpoint_path(run_dir: Path) -> Path:
    return Path(run_dir) / "checkpoints" / "last.pt"


def linear_decay(total_steps: int, final_factor: float) -> Callable[[int], float]:
    """LR multiplier falling linearly from 1 at step 0 to `final_factor` at `total_steps`."""
    return lambda step: 1.0 - (1.0 - final_factor) * min(step, total_steps) / total_steps


def epoch_batches(dataset, batch_size: int, *, num_workers: int = 0, seed: int = 0) -> tuple[EpochSource, int]:
    """An EpochSource over a map-style dataset: a seeded permutation per epoch, full batches only,
    resumable at any batch without loading the skipped ones; calls dataset.set_epoch(epoch) when it has
    one (PairDataset draws new crops per epoch). Returns (source, batches per epoch)."""
    from torch.utils.data import DataLoader, Subset

    from .data.loader import collate, seed_worker

    per_epoch = len(dataset) // batch_size

    def source(epoch: int, start: int) -> Iterable[dict]:
        if hasattr(dataset, "set_epoch"):
            dataset.set_epoch(epoch)
        order = torch.randperm(len(dataset), generator=torch.Generator().manual_seed(seed + epoch))
        indices = order[start * batch_size: per_epoch * batch_size].tolist()
        return DataLoader(Subset(dataset, indices), batch_size=batch_size, shuffle=False, drop_last=True,
                          num_workers=num_workers, collate_fn=collate, worker_init_fn=seed_worker,
                          generator=torch.Generator().manual_seed(seed + epoch),
                          pin_memory=torch.cuda.is_available())

    return source, per_epoch


def _named_data_errors(batches: Iterable[dict]):
    """The batches; a labelgen error while loading one (a corrupt shard) stops training with one line naming
    the shard and sample. A DataLoader worker's error arrives as its formatted traceback: keep its last line.
    Stopping, not skipping, keeps every epoch on the same data; rerunning `labelgen run` repairs the shard."""
    iterator = iter(batches)
    while True:
        try:
            batch = next(iterator)
        except StopIteration:
            return
        except LabelgenError as err:
            if "Original Traceback" not in str(err):
                raise
            last = str(err).strip().splitlines()[-1]
            raise type(err)(f"in a DataLoader worker: {last.split(': ', 1)[-1]}", kind=err.kind) from None
        yield batch


def seed_everything(seed: int) -> None:
    """Seed torch's CPU and CUDA generators, numpy's and Python's global ones. torch picks a random seed at
    import, so without this a model built before training starts from different weights on every run."""
    import random

    import numpy as np

    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def _to_device(batch, device):
    if isinstance(batch, dict):
        return {k: _to_device(v, device) for k, v in batch.items()}
    return batch.to(device, non_blocking=True) if isinstance(batch, torch.Tensor) else batch


def _rng_state() -> dict:
    state = {"cpu": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["cpu"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def train(model: nn.Module, batches: Iterable[dict] | EpochSource, config: Config, run_dir: str | Path, *,
          device: str | torch.device = "cpu", steps_per_epoch: int | None = None, resume: bool = False,
          progress: bool = True) -> LossLog:
    """Train `model` on pair batches (the PairDataset contract, collated) for config.train.steps steps, or
    config.train.epochs epochs of `steps_per_epoch` (default len(batches)). `batches` is a re-iterable
    (one pass = one epoch) or an EpochSource. Writes run_dir/checkpoints/last.pt every
    train.checkpoint_every steps and at the end, and the loss log (CSV, JSON, PNG). Returns the log.
    """
    run_dir = Path(run_dir)
    source = batches if callable(batches) else (lambda epoch, start: itertools.islice(batches, start, None))
    if config.train.steps is None and steps_per_epoch is None:
        if callable(batches):
            raise ConfigError("training by epochs over an EpochSource needs steps_per_epoch",
                              hint="pass steps_per_epoch, or set train.steps")
        steps_per_epoch = len(batches)
    total = config.train.steps or config.train.epochs * steps_per_epoch
    if total < 1:
        raise InputError("no training batches: the dataset is smaller than one batch",
                         hint=f"add pairs or lower train.batch_size (now {config.train.batch_size})",
                         kind="empty_dataset")
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.optim.lr, weight_decay=config.optim.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, linear_decay(total, config.optim.final_lr_factor))
    loss_fn = GESSLoss(config.loss)
    log = LossLog(run_dir)
    step = epoch = position = 0
    if resume:
        state = load_checkpoint(checkpoint_path(run_dir))  # on CPU: RNG states must stay CPU tensors
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step, epoch, position = state["step"], state["epoch"], state["position"]
        _set_rng_state(state["rng"])
        log.load(step)
    else:
        seed_everything(config.train.seed)

    def save() -> None:
        save_checkpoint(checkpoint_path(run_dir), {
            "model": model.state_dict(), "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
            "step": step, "epoch": epoch, "position": position, "rng": _rng_state(), "config": config.to_dict()})
        log.write()

    model.train()
    bar = tqdm(total=total, initial=step, disable=not progress, desc="train", dynamic_ncols=True)
    while step < total:
        yielded = False
        for batch in _named_data_errors(source(epoch, position)):
            yielded = True
            batch = _to_device(batch, device)
            images = torch.cat([batch["view0"]["image"], batch["view1"]["image"]], dim=0)
            terms = loss_fn(model(images), batch)
            if not torch.isfinite(terms["total"]):
                raise LabelgenError(f"non-finite loss at step {step + 1}: "
                                    f"{ {k: v.item() for k, v in terms.items()} }",
                                    hint="lower optim.lr or check the labels", kind="non_finite_loss")
            lr = optimizer.param_groups[0]["lr"]
            optimizer.zero_grad(set_to_none=True)
            terms["total"].backward()
            optimizer.step()
            scheduler.step()
            step += 1
            position += 1
            row = {"step": step, "epoch": epoch, "lr": lr, **{k: v.item() for k, v in terms.items()}}
            log.append(row)
            bar.update(1)
            bar.set_postfix({k: f"{v:.3g}" for k, v in row.items() if k not in ("step", "epoch", "lr")})
            if step % config.train.checkpoint_every == 0 or step == total:
                save()
            if step >= total:
                break
        else:
            if not yielded and position == 0:
                raise InputError(f"epoch {epoch} produced no batches", kind="empty_dataset",
                                 hint="check the dataset and train.batch_size")
            epoch, position = epoch + 1, 0
    bar.close()
    return log
