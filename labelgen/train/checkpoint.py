"""Training checkpoints: one torch file holding model, optimiser, step, data position, RNG state and config,
and a SHA-256 of that content (state_digest) checked on every load; checked against the model it is loaded
into, naming what differs."""
from __future__ import annotations

import hashlib
import sys
from dataclasses import fields
from pathlib import Path

import torch
from torch import nn

from ..errors import ConfigError, InputError
from ..structured import build
from .files import replace_atomically
from .train_recipe import ModelConfig

REQUIRED = ("model", "optimizer", "step", "epoch", "position", "rng", "config")
CHECKSUM = "checksum"  # the state's entry holding {"sha256": state_digest of the other entries}
MAX_NAMED = 4
NOT_ARCHITECTURE = ("sync_bn",)   # model settings a resumed run may change: the weights fit either way


def _feed(digest, value) -> None:
    """Hash `value` (nested dicts, lists, tuples, tensors, scalars) with its types, shapes and order, so two
    states hash equal only when torch.load would give equal values."""
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous()
        digest.update(f"T{tensor.dtype}{tuple(tensor.shape)};".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    elif isinstance(value, dict):
        digest.update(f"D{len(value)};".encode())
        for key in sorted(value, key=repr):
            _feed(digest, key)
            _feed(digest, value[key])
    elif isinstance(value, (list, tuple)):
        digest.update(f"{type(value).__name__[0]}{len(value)};".encode())
        for item in value:
            _feed(digest, item)
    else:
        digest.update(f"{type(value).__name__}:{value!r};".encode())


def state_digest(state: dict) -> str:
    """SHA-256 hex of a checkpoint's content: every entry but the checksum itself."""
    digest = hashlib.sha256()
    _feed(digest, {key: value for key, value in state.items() if key != CHECKSUM})
    return digest.hexdigest()


def save_checkpoint(path: Path, state: dict) -> None:
    """Write `state` with its checksum (state_digest), atomically (a temp file unique to this write, then
    rename): a crash or a full disk mid-write leaves the previous checkpoint intact and no temp file (a full
    disk: OutputError kind disk_full)."""
    state = {**state, CHECKSUM: {"sha256": state_digest(state)}}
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
    """Read a checkpoint with torch.load(weights_only=True) and verify its checksum; typed errors for missing,
    foreign or damaged files (kind bad_checkpoint). One without a checksum (written before labelgen had them)
    is loaded with a warning: it cannot be verified."""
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
    verify_checksum(state, path)
    return state


def verify_checksum(state: dict, path: Path) -> None:
    """InputError kind bad_checkpoint naming `path` when the state's content is not what was saved (flipped
    bytes, a file changed after it was written); a warning line when it has no checksum to check."""
    recorded = state.get(CHECKSUM)
    if recorded is None:
        print(f"labelgen: warning: {path}: checkpoint without a checksum (written by an earlier labelgen): "
              "loaded unverified; every checkpoint labelgen writes now has one (--resume writes the next)", file=sys.stderr)
        return
    expected = recorded.get("sha256") if isinstance(recorded, dict) else None
    if expected != state_digest(state):
        raise InputError("checkpoint damaged: its content does not match the checksum written with it",
                         path=path, kind="bad_checkpoint",
                         hint="use another checkpoint (an earlier step-NNNNNNN.pt, or best.pt), or copy it again "
                              "from where it was written")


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
