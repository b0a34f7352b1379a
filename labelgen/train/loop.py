"""The training loop: Adam with a warmup + decay schedule (labelgen.train.schedule), AMP on CUDA, gradient
clipping, validation and TensorBoard, over any source of pair batches; resumable from checkpoints (bit-exact
on CPU in fp32)."""
from __future__ import annotations

import contextlib
import itertools
import math
import resource
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from ..errors import ConfigError, InputError, LabelgenError, ShapeError
from ..progress import progress_bar
from .board import TB_DIR, open_board, write_scalars
from .checkpoint import load_checkpoint, load_weights, model_config_of, model_differences, save_checkpoint
from .distributed import World, check_sync_bn, raise_if_rank_lost
from .log import PNG, RowLog, plot_run
from .losses import GESSLoss
from .schedule import lr_factor
from .segments import record_settings
from .stopping import StopRequest, TrainingStopped, stop_requests
from .train_recipe import Config, micro_batch

# batches of one epoch, from batch `start` on: (epoch, start) -> iterable of pair batches
EpochSource = Callable[[int, int], Iterable[dict]]
CHECKPOINTS = "checkpoints"


def checkpoint_path(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINTS / "last.pt"


def best_path(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINTS / "best.pt"


def epoch_batches(dataset, batch_size: int, *, num_workers: int = 0, seed: int = 0,
                  pin_memory: bool = False, rank: int = 0, world: int = 1) -> tuple[EpochSource, int]:
    """An EpochSource over a map-style dataset through make_loader (persistent workers across epochs): a seeded
    permutation per epoch, full batches only, resumable at any batch without loading the skipped ones.
    Data-parallel: batch_size is the global batch and each batch is this rank's 1/world of it.
    Returns (source, batches per epoch)."""
    from .data.loader import make_loader

    loader = make_loader(dataset, batch_size, num_workers, seed, pin_memory=pin_memory, rank=rank, world=world)

    def source(epoch: int, start: int) -> Iterable[dict]:
        loader.batch_sampler.set_position(epoch, start)
        return loader

    return source, loader.batch_sampler.batches_per_epoch()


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


def micro_batches(batch, parts: int) -> list:
    """`batch` (nested dicts of (B, ...) tensors and lists of B names) cut into `parts` equal consecutive
    batches along B."""
    if parts == 1:
        return [batch]
    if isinstance(batch, dict):
        cut = {key: micro_batches(value, parts) for key, value in batch.items()}
        return [{key: pieces[k] for key, pieces in cut.items()} for k in range(parts)]
    if len(batch) % parts:
        raise ShapeError(f"a batch of {len(batch)} does not cut into train.grad_accum={parts} equal micro-batches",
                         hint="give batches of a multiple of train.grad_accum pairs")
    size = len(batch) // parts
    return [batch[k * size:(k + 1) * size] for k in range(parts)]


def to_device(batch, device):
    if isinstance(batch, dict):
        return {k: to_device(v, device) for k, v in batch.items()}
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


def autocast_for(precision: str, device: torch.device) -> Callable[[], contextlib.AbstractContextManager]:
    """A factory of the forward pass's autocast context: none for fp32, CUDA autocast for bf16 / fp16."""
    if precision == "fp32":
        return contextlib.nullcontext
    if device.type != "cuda":
        raise ConfigError(f"train.precision={precision} needs a CUDA device, not {device.type}",
                          hint="train with train.precision=fp32 on the CPU", kind="bad_value")
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return lambda: torch.autocast("cuda", dtype=dtype)


def peak_memory_bytes(device: torch.device) -> int:
    """The most memory this process has held: CUDA allocations on a GPU, else the peak resident set."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def _duration(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.0f} min" if seconds < 7200 \
        else f"{seconds / 3600:.1f} h"


def data_parallel(model: nn.Module, config: Config, device: torch.device, world: World) -> nn.Module:
    """`model` on `device`, wrapped in DistributedDataParallel when `world` has several ranks (its BatchNorm
    layers made SyncBatchNorm first when model.sync_bn, which torch runs on CUDA only)."""
    model = model.to(device)
    check_sync_bn(config, device)
    if world.size == 1:
        return model
    if config.model.sync_bn:
        model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


class _Trainer:
    """The state of one training run; run() trains to the last step. In a data-parallel run every rank has
    one, and rank 0's alone writes files (checkpoints, logs, TensorBoard, validation)."""

    def __init__(self, model: nn.Module, config: Config, run_dir: Path, device: torch.device, total: int,
                 validator, progress: bool, world: World):
        self.config, self.run_dir, self.device, self.world = config, run_dir, device, world
        self.model = data_parallel(model, config, device, world)
        self.module = self.model.module if world.size > 1 else self.model  # the GESS itself, as checkpointed
        self.total, self.validator, self.progress = total, validator, progress and world.is_main
        self.accum = config.train.grad_accum
        micro_batch(config.train, world.size)
        self.optimizer = torch.optim.Adam(self.module.parameters(), lr=config.optim.lr,
                                          weight_decay=config.optim.weight_decay)
        self.lr_at = lr_factor(config.optim, total)
        self.autocast = autocast_for(config.train.precision, device)
        self.scaler = torch.amp.GradScaler(device.type, enabled=config.train.precision == "fp16")
        self.loss_fn = GESSLoss(config.loss)
        self.log, self.val_log = RowLog(run_dir), RowLog(run_dir, "val")
        self.step = self.epoch = self.position = 0
        self.best: float | None = None
        self.checkpoint_config: dict | None = None  # the config of the checkpoint resumed from
        self.pending: list[tuple[int, int, float, torch.Tensor]] = []  # rows not yet synced from the device
        self.terms: list[str] = []
        self.board = None
        self.flushed_at = time.perf_counter()
        self.agreed_stop: int | None = None  # data-parallel: the signal every rank knows of, at a step's end
        self.saved_at = 0

    def resume(self) -> None:
        path = checkpoint_path(self.run_dir)
        if not path.is_file():
            raise InputError("checkpoint not found: nothing to resume", path=path, kind="missing_checkpoint",
                             hint="start without --resume (a run killed before its first checkpoint left none)")
        state = load_checkpoint(path)  # on CPU: RNG states must stay CPU tensors
        self.checkpoint_config = state["config"]
        differences = model_differences(model_config_of(state, path), self.config.model)
        if differences:
            raise ConfigError(f"--resume with another model than the checkpoint's ({'; '.join(differences)})",
                              path=path, kind="checkpoint_mismatch",
                              hint="resume without --set model.*, or train the new model into a new --run-dir")
        load_weights(self.module, state["model"], path)
        self.optimizer.load_state_dict(state["optimizer"])
        if "scaler" in state:
            self.scaler.load_state_dict(state["scaler"])
        self.step, self.epoch, self.position = state["step"], state["epoch"], state["position"]
        self.saved_at = self.step
        if self.step > self.total:
            raise ConfigError(f"the checkpoint is at step {self.step}, past the {self.total} steps asked for",
                              path=path, kind="bad_value", hint=f"resume with --steps {self.step} or more")
        self.best = state.get("best")
        _set_rng_state(state["rng"])

    def _state(self) -> dict:
        state = {"model": self.module.state_dict(), "optimizer": self.optimizer.state_dict(), "step": self.step,
                 "epoch": self.epoch, "position": self.position, "rng": _rng_state(),
                 "config": self.config.to_dict(), "best": self.best, "ranks": self.world.size}
        if self.scaler.is_enabled():
            state["scaler"] = self.scaler.state_dict()
        return state

    def _forward_backward(self, batch: dict, sync: bool) -> dict[str, torch.Tensor]:
        """The loss terms of one micro-batch; its gradient / grad_accum added to the parameters' (all-reduced
        over the ranks when `sync`, on the step's last micro-batch)."""
        batch = to_device(batch, self.device)
        images = torch.cat([batch["view0"]["image"], batch["view1"]["image"]], dim=0)
        keep_local = self.model.no_sync if self.world.size > 1 and not sync else contextlib.nullcontext
        with keep_local():
            with self.autocast():
                outputs = self.model(images)
            terms = self.loss_fn({key: value.float() for key, value in outputs.items()}, batch)
            total = terms["total"] / self.accum if self.accum > 1 else terms["total"]
            self.scaler.scale(total).backward()
        return terms

    def train_step(self, batch: dict) -> None:
        """One optimiser step on this rank's share of a global batch, in grad_accum micro-batches."""
        lr = self.config.optim.lr * self.lr_at(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.optimizer.zero_grad(set_to_none=True)
        parts = micro_batches(batch, self.accum)
        summed = None
        for k, part in enumerate(parts):
            terms = self._forward_backward(part, sync=k == len(parts) - 1)
            values = torch.stack(list(terms.values())).detach()
            summed = values if summed is None else summed + values
        means = self.world.mean(summed / self.accum if self.accum > 1 else summed)
        self.scaler.unscale_(self.optimizer)
        parameters = [p for p in self.module.parameters() if p.grad is not None]
        clip = self.config.optim.grad_clip
        norm = (torch.nn.utils.clip_grad_norm_(parameters, clip) if clip > 0
                else torch.nn.utils.get_total_norm([p.grad for p in parameters]))
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.step += 1
        self.position += 1
        self.terms = list(terms)
        # kept on the device: one sync per flush, not one per term and step
        self.pending.append((self.step, self.epoch, lr, torch.cat([means, norm.detach()[None]])))

    def flush(self, bar) -> None:
        """Sync the pending rows from the device, check them, append them to the log and TensorBoard."""
        if not self.pending:
            return
        values = torch.stack([values for *_, values in self.pending]).cpu().tolist()
        rows = [{"step": step, "epoch": epoch, "lr": lr, "grad_norm": row[-1], **dict(zip(self.terms, row))}
                for (step, epoch, lr, _), row in zip(self.pending, values)]
        now = time.perf_counter()
        samples_per_s = len(rows) * self.config.train.batch_size / max(now - self.flushed_at, 1e-9)
        self.pending, self.flushed_at = [], now
        bad = next((row for row in rows if not math.isfinite(row["total"])), None)
        if bad is not None:
            raise LabelgenError(f"non-finite loss at step {bad['step']}: "
                                f"{ {k: v for k, v in bad.items() if k in self.terms} }",
                                hint="lower optim.lr, set optim.grad_clip, or check the labels", kind="non_finite_loss")
        if not self.world.is_main:  # the rows are every rank's means: rank 0 logs them
            return
        self.log.append(rows)
        last = rows[-1]
        bar.set_postfix({k: f"{last[k]:.3g}" for k in self.terms})
        if self.board is not None:
            for row in rows:
                write_scalars(self.board, row["step"], {f"train/loss/{k}": row[k] for k in self.terms} |
                              {"train/lr": row["lr"], "train/grad_norm": row["grad_norm"]})
            write_scalars(self.board, last["step"], {"train/samples_per_s": samples_per_s})

    def save(self) -> None:
        self.saved_at = self.step
        if not self.world.is_main:
            return
        save_checkpoint(checkpoint_path(self.run_dir), self._state())
        keep = self.config.train.keep_last
        if keep and self.step % self.config.train.checkpoint_every == 0:
            folder = checkpoint_path(self.run_dir).parent
            save_checkpoint(folder / f"step-{self.step:07d}.pt", self._state())
            for old in sorted(folder.glob("step-*.pt"))[:-keep]:
                old.unlink()

    def validate(self) -> None:
        metrics, panel = self.validator(self.module, self.autocast)
        self.val_log.append([{"step": self.step, **metrics}])
        if self.board is not None:
            write_scalars(self.board, self.step, {f"val/{k}": v for k, v in metrics.items()})
            if panel is not None:
                self.board.add_image("val/maps", panel, self.step)
        best = self.config.train.val.best
        key = "loss/total" if best == "loss" else f"pose/{best}"
        if key not in metrics:
            return
        value = metrics[key] if best == "loss" else -metrics[key]  # lower is better
        if self.best is None or value < self.best:
            self.best = value
            save_checkpoint(best_path(self.run_dir), self._state())

    def stopping(self, stop: StopRequest) -> int | None:
        """The signal that stops training: the one received, or in a data-parallel run the one agreed on at
        the last step's end (a rank that stopped on its own would leave the others waiting for it)."""
        return stop.signum if self.world.size == 1 else self.agreed_stop

    def run(self, source: EpochSource, resumed: bool, stop: StopRequest) -> None:
        if self.world.is_main:
            self.log.start(self.step if resumed else 0)
            if self.validator is not None:
                self.val_log.start(self.step if resumed else 0)
            self.board = open_board(self.run_dir, self.config.train.tensorboard, self.step if resumed else None)
        self.model.train()
        bar = progress_bar(total=self.total, initial=self.step, disable=not self.progress, desc="train", unit="step",
                           dynamic_ncols=True)
        try:
            self._steps(source, bar, stop)
            if self.stopping(stop) is not None and self.step < self.total:
                self.flush(bar)
                self.save()
                raise TrainingStopped(self.stopping(stop), self.step)
        finally:
            bar.close()
            if self.board is not None:
                self.board.close()
        if self.world.is_main:
            plot_run(self.run_dir)

    def _steps(self, source: EpochSource, bar, stop: StopRequest) -> None:
        """Train to the last step, or to the end of the step under way once a stop is requested."""
        first, started = self.step + 1, time.perf_counter()
        stepping = False
        try:
            while self.step < self.total and self.stopping(stop) is None:
                yielded = False
                for batch in _named_data_errors(source(self.epoch, self.position)):
                    if self.stopping(stop) is not None:
                        return
                    yielded = stepping = True
                    self.train_step(batch)
                    self.agreed_stop = self.world.max(stop.signum or 0) or None
                    bar.update(1)
                    self._after_step(bar, first, started)
                    stepping = False
                    if self.step >= self.total or self.stopping(stop) is not None:
                        return
                if not yielded and self.position == 0:
                    raise InputError(f"epoch {self.epoch} produced no batches", kind="empty_dataset",
                                     hint="check the dataset and train.batch_size")
                self.epoch, self.position = self.epoch + 1, 0
        except Exception as err:
            raise_if_rank_lost(self.world, err, f"step {self.step + 1}", self.saved_at)
            if stop.signum is None:
                raise
            # the signal's side effects (a DataLoader worker gone) cut the step short: not saved. Data-parallel,
            # the other ranks may be inside this step's collectives already: no checkpoint without them either
            if stepping or self.world.size > 1:
                raise TrainingStopped(stop.signum) from None
            # else the signal stopped the DataLoader's workers while the next batch was awaited: the steps are whole

    def _after_step(self, bar, first: int, started: float) -> None:
        t = self.config.train
        at_end = self.step == self.total
        if self.step % t.log_every == 0 or self.step == first or at_end:
            self.flush(bar)
        if self.step == first and self.world.is_main:
            seconds = time.perf_counter() - started
            left = f"; about {_duration(seconds * (self.total - self.step))} for the {self.total - self.step} " \
                   "steps left" if self.step < self.total else ""
            tqdm.write(f"labelgen train: step {self.step} took {seconds:.1f} s (its data loading included) and "
                       f"{peak_memory_bytes(self.device) / 2**30:.1f} GiB peak memory on {self.device}{left}",
                       file=sys.stderr)
        if self.validator is not None and (self.step % t.val_every == 0 or at_end):
            self.flush(bar)
            self.validate()
        if self.step % t.checkpoint_every == 0 or at_end:
            self.flush(bar)
            self.save()


def train(model: nn.Module, batches: Iterable[dict] | EpochSource, config: Config, run_dir: str | Path, *,
          device: str | torch.device = "cpu", steps_per_epoch: int | None = None, resume: bool = False,
          progress: bool = True, validator=None, stop: StopRequest | None = None, world: World | None = None,
          data: Path | None = None) -> RowLog:
    """Train `model` on pair batches (the PairDataset contract, collated) for config.train.steps steps, or
    config.train.epochs epochs of `steps_per_epoch` (default len(batches)). `batches` is a re-iterable
    (one pass = one epoch) or an EpochSource. Writes RUN/config.yaml (and RUN/configs/, the settings of each
    segment of steps), RUN/checkpoints/last.pt every
    train.checkpoint_every steps and at the end, the loss log (RUN/losses.jsonl, .csv, .png at the end) and
    RUN/tb. validator (labelgen.train.validation.Validator): run every train.val_every steps and at the end
    into RUN/val.jsonl, keeping RUN/checkpoints/best.pt. A SIGINT or SIGTERM (stopping.stop_requests; `stop`:
    the caller's, else one for this call) ends the step under way, checkpoints it and raises TrainingStopped.
    world (distributed.join): a data-parallel run, `batches` being this rank's share of every global batch
    (epoch_batches' rank and world); rank 0 alone writes files, and a rank gone raises RankLost on the others.
    data: the --data folder, recorded with the settings of each segment of steps (segments.py). Returns the
    loss log.
    """
    run_dir, device = Path(run_dir), torch.device(device)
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
    trainer = _Trainer(model, config, run_dir, device, total, validator, progress, world or World())
    if resume:
        trainer.resume()
    else:
        seed_everything(config.train.seed)
    if trainer.world.is_main:
        record_settings(run_dir, trainer.step, config.to_dict(), data, trainer.checkpoint_config)
    with contextlib.nullcontext(stop) if stop is not None else stop_requests() as request:
        trainer.run(source, resume, request)
    return trainer.log


def run_files(run_dir: Path) -> dict[str, Path]:
    """What a run left where, for its last lines: {what: path} of those that exist."""
    run_dir = Path(run_dir)
    files = {"last checkpoint": checkpoint_path(run_dir), "best checkpoint": best_path(run_dir),
             "loss curves": run_dir / PNG, "loss log": run_dir / "losses.csv", "validation log": run_dir / "val.csv",
             "TensorBoard logs": run_dir / TB_DIR}
    return {what: path for what, path in files.items() if path.exists()}
