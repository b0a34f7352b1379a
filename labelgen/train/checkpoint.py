"""Training checkpoints: one torch file holding model, optimiser, step, data position, RNG state and config;
checked against the model it is loaded into, naming what differs."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import torch
from torch import nn

from ..errors import ConfigError, InputError
from ..structured import build
from .files import replace_atomically
from .train_recipe import ModelConfig

REQUIRED = ("model", "optimizer", "step", "epoch", "position", "rng", "config")
MAX_NAMED = 4
NOT_ARCHITECTURE = ("sync_bn",)   # model settings a resumed run may change: the weights fit either way


def save_checkpoint(path: Path, state: dict) -> None:
    """Write atomically (a temp file unique to this write, then rename): a crash or a full disk mid-write
    leaves the previous checkpoint intact and no temp file (a full disk: OutputError kind disk_full)."""
    replace_atomically(Path(path), lambda handle: _save(state, handle), f"writing checkpoint {Path(path).name}")


def _save(state: dict, handle) -> None:
    """torch.save; a failed write (a full disk) re-raised as its OSError, which torch's zip writer hides behind
    a RuntimeError of its own when it closes the archive."""
    try:
        torch.save(state, handle)
    except RuntimeError as err:
        if isinstance(err.__context__, OSError):
            raise err.__context__ from None
        raise


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """Read a checkpoint with torch.load(weights_only=True); typed errors for missing or foreign files."""
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint not found", path=path, hint="train first, or point at a run's checkpoints/last.pt",
                         kind="missing_checkpoint")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several unrelated types for corrupt or foreign files
        raise InputError(f"cannot read checkpoint: {err}", path=path, kind="bad_checkpoint") from err
    missing = [k for k in REQUIRED if not isinstance(state, dict) or k not in state]
    if missing:
        raise InputError(f"not a labelgen training checkpoint (missing {', '.join(missing)})", path=path,
                         kind="bad_checkpoint", hint="a checkpoint of another labelgen version or another tool")
    return state


def model_config_of(state: dict, path: Path) -> ModelConfig:
    """The ModelConfig a checkpoint was trained with; InputError naming the key when it is not one this
    labelgen knows (another version's checkpoint)."""
    model = state["config"].get("model") if isinstance(state["config"], dict) else None
    if not isinstance(model, dict):
        raise InputError("the checkpoint's config has no model section", path=path, kind="bad_checkpoint")
    try:
        return build(ModelConfig, model, "model")
    except ConfigError as err:
        raise InputError(f"the checkpoint's model config does not fit this labelgen: {err.message}", path=path,
                         kind="bad_checkpoint", hint=err.hint) from None


def _named(keys: list[str]) -> str:
    return ", ".join(keys[:MAX_NAMED]) + (f" and {len(keys) - MAX_NAMED} more" if len(keys) > MAX_NAMED else "")


def load_weights(model: nn.Module, weights: dict, path: Path) -> None:
    """model.load_state_dict(weights), with an InputError naming the missing, unexpected and mis-shaped
    tensors instead of torch's RuntimeError."""
    own = model.state_dict()
    if not isinstance(weights, dict):
        raise InputError("the checkpoint's model entry is not a state dict", path=path, kind="bad_checkpoint")
    missing = [k for k in own if k not in weights]
    unexpected = [k for k in weights if k not in own]
    shapes = [f"{k} {tuple(weights[k].shape)} vs {tuple(v.shape)}" for k, v in own.items()
              if k in weights and isinstance(weights[k], torch.Tensor) and weights[k].shape != v.shape]
    problems = [f"{len(keys)} {what}: {_named(keys)}" for what, keys in
                (("missing", missing), ("unexpected", unexpected), ("of another shape (checkpoint vs model)", shapes))
                if keys]
    if problems:
        raise InputError(f"the checkpoint's weights do not fit the model ({'; '.join(problems)})", path=path,
                         kind="checkpoint_mismatch", hint="use the checkpoint with the model config it was trained "
                                                          "with (its own config.model)")
    model.load_state_dict(weights)


def model_differences(saved: ModelConfig, current: ModelConfig) -> list[str]:
    """'key: checkpoint value -> current value' for every model setting that differs."""
    return [f"model.{f.name}: {getattr(saved, f.name)!r} -> {getattr(current, f.name)!r}" for f in fields(ModelConfig)
            if f.name not in NOT_ARCHITECTURE and getattr(saved, f.name) != getattr(current, f.name)]
