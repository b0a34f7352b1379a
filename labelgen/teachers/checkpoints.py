"""Teacher checkpoints: a local path, or a Hugging Face hub id found in the local cache (never downloaded
unless teachers.allow_download; HF_HUB_OFFLINE always wins), their sha256, and strict state-dict checks."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

from ..errors import ConfigError
from ..files.digest import file_sha256

MAX_LISTED_KEYS = 6


def resolve_checkpoint(checkpoint: str | None, *, role: str, filename: str | None,
                       allow_download: bool) -> Path | None:
    """The local file or folder of teachers.<role>.checkpoint. An existing path is taken as it is; anything
    else is a hub id: `filename` of it (a whole snapshot when filename is None) from the local cache.
    ConfigError naming the id when it is not there."""
    if checkpoint is None:
        return None
    path = Path(checkpoint).expanduser()
    if path.exists():
        return path.absolute()
    if checkpoint.startswith((".", "/", "~")) or checkpoint.count("/") != 1:
        raise ConfigError(f"teachers.{role}.checkpoint: no such file or folder", path=checkpoint,
                          hint="give a local checkpoint path or a hub id such as Ruicheng/moge-2-vitl-normal")
    try:
        import huggingface_hub
        from huggingface_hub import constants
        from huggingface_hub.errors import LocalEntryNotFoundError
    except ImportError:
        raise ConfigError(f"teachers.{role}.checkpoint={checkpoint!r} is a hub id, which needs huggingface_hub",
                          hint="pip install 'labelgen[teachers]'") from None
    local_only = not allow_download or os.environ.get("HF_HUB_OFFLINE", "0") not in ("", "0", "false", "False")
    try:
        if filename is None:
            return Path(huggingface_hub.snapshot_download(checkpoint, local_files_only=local_only))
        return Path(huggingface_hub.hf_hub_download(checkpoint, filename, local_files_only=local_only))
    except LocalEntryNotFoundError:
        raise ConfigError(f"teachers.{role}.checkpoint={checkpoint!r} is not in the local Hugging Face cache "
                          f"({constants.HF_HUB_CACHE})", kind="checkpoint_not_cached",
                          hint=f"download it once with `hf download {checkpoint}`, give a local path, or pass "
                               f"--set teachers.allow_download=true") from None
    except Exception as err:  # noqa: BLE001 - hub errors have many types; all mean the same to the user
        raise ConfigError(f"teachers.{role}.checkpoint={checkpoint!r} could not be fetched: {err}",
                          kind="checkpoint_not_cached", hint="give a local checkpoint path") from None


def checkpoint_sha256(path: Path | None) -> str | None:
    """sha256 of a checkpoint file, or of a folder's files (relative names and contents, in name order)."""
    if path is None:
        return None
    if path.is_file():
        return file_sha256(path)
    digest = hashlib.sha256()
    for member in sorted(p for p in path.rglob("*") if p.is_file() and ".cache" not in p.parts):
        digest.update(member.relative_to(path).as_posix().encode() + b"\0")
        digest.update(file_sha256(member).encode())
    return digest.hexdigest()


def key_mismatch(missing, unexpected, *, path, what: str, mismatched=()) -> None:
    """ConfigError naming missing, unexpected and mismatched (another shape) state-dict keys, when there are any."""
    if not missing and not unexpected and not mismatched:
        return
    parts = [f"{len(keys)} {label} key(s): {', '.join(list(keys)[:MAX_LISTED_KEYS])}"
             + (", ..." if len(keys) > MAX_LISTED_KEYS else "")
             for label, keys in (("missing", missing), ("unexpected", unexpected),
                                 ("mismatched (another shape)", mismatched)) if keys]
    raise ConfigError(f"the {what} checkpoint does not fit its architecture: {'; '.join(parts)}", path=path,
                      kind="checkpoint_mismatch",
                      hint="the checkpoint belongs to another model or version; use the one made for it")
