"""Which input files labelgen opens: regular files (no FIFOs or devices) inside the data root, whose pixel
count, read from the header, is within a limit.

Every reader calls `input_file` before it opens a path and `check_pixels` with the size from the file's
header before it decodes pixels. The policy in force and the data root are set by `applied(policy, root)`
around the reads of one run (load_sample, the indexers); outside it the default applies: no data root
(paths are not confined) and the default pixel limit.
"""
from __future__ import annotations

import contextlib
import contextvars
import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, InputError
from ..files.regular import regular_file

DEFAULT_MAX_PIXELS = 64_000_000    # 64 MP: MegaDepth's largest images are about 1600 x 1600
OUTSIDE_ROOT_HINT = ("labelgen reads only files inside the data root; for data symlinked in on purpose: "
                     "labelgen run: --set input.allow_outside_root=true; labelgen index: --allow-outside-root")


@dataclass(frozen=True)
class InputPolicy:
    """allow_outside_root: read files that resolve outside the data root too (data symlinked in on purpose);
    max_pixels: the largest H x W any reader decodes."""

    allow_outside_root: bool = False
    max_pixels: int = DEFAULT_MAX_PIXELS


_ACTIVE: contextvars.ContextVar[tuple[InputPolicy, Path | None]] = contextvars.ContextVar(
    "labelgen_input_policy", default=(InputPolicy(), None))


@contextlib.contextmanager
def applied(policy: InputPolicy | None, root=None):
    """Make `policy`, with `root` as the data root every input must resolve into (None: no confinement),
    the one in force for the reads inside the block (this thread only). policy None: the default policy."""
    token = _ACTIVE.set((policy or InputPolicy(), None if root is None else Path(root).resolve()))
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def active_policy() -> InputPolicy:
    return _ACTIVE.get()[0]


def check_inside_root(path) -> None:
    """InputError kind "outside_root" when `path`, symlinks followed, leaves the data root in force."""
    policy, root = _ACTIVE.get()
    if root is None or policy.allow_outside_root:
        return
    resolved = Path(os.path.realpath(path))
    if not resolved.is_relative_to(root):
        raise InputError(f"resolves to {resolved}, outside the data root {root}", path=path, kind="outside_root",
                         hint=OUTSIDE_ROOT_HINT)


def input_file(path, *, what: str, missing_kind: str, hint: str | None = None, folder: bool = False) -> Path:
    """regular_file(path, ...) that also lies inside the data root in force (check_inside_root)."""
    check_inside_root(path)
    return regular_file(path, what=what, missing_kind=missing_kind, hint=hint, folder=folder)


def optional_input_file(path, *, what: str, missing_kind: str) -> Path | None:
    """Like input_file for a file that may be absent: None when nothing (not even a broken link) is there."""
    path = Path(path)
    if not os.path.lexists(path):
        return None
    return input_file(path, what=what, missing_kind=missing_kind)


def check_pixels(shape, *, path, what: str) -> None:
    """InputError kind "too_many_pixels" when a grid of `shape` ((H, W), or an array's pixel axes) read from
    a header exceeds the limit in force, before anything decodes it."""
    limit = active_policy().max_pixels
    dims = [int(v) for v in shape]
    pixels = math.prod(dims)
    if pixels > limit:
        raise InputError(f"{what} is {' x '.join(map(str, dims))} = {pixels / 1e6:.1f} MP, above the limit of "
                         f"{limit / 1e6:g} MP", path=path, kind="too_many_pixels",
                         hint="a damaged or hostile header, or a genuinely huge file: raise input.max_pixels "
                              "(labelgen index: --max-pixels) if it is genuine")


def folder_flags(command: str, key: str) -> str:
    """Where input.<key> is set, for a hint: the flag of `labelgen index <command>` and the run's key."""
    return f"labelgen index {command}: --{key}; labelgen run: --set input.{key}=..."


def folder_in_root(root: Path, folder, key: str, command: str) -> Path | None:
    """input.<key> (`labelgen index <command>`'s --<key>), a folder relative to root or absolute, as a path
    under root (records hold paths relative to root); ConfigError when it lies outside. None stays None."""
    if folder is None:
        return None
    path = Path(folder) if Path(folder).is_absolute() else root / folder
    if not path.is_relative_to(root):
        raise ConfigError(f"the {key} folder {path} lies outside the data root {root}",
                          hint=f"give a folder inside the data root, relative to it ({folder_flags(command, key)})")
    return path
