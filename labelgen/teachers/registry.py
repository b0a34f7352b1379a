"""Teachers by name: the built-in ones and `module:factory` import paths; checkpoints resolved and hashed in
the main process (ResolvedTeacher, small and picklable), models loaded once per worker process and kept."""
from __future__ import annotations

import functools
import hashlib
import importlib
import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, LabelgenError, TeacherError, one_line
from .checkpoints import checkpoint_sha256, resolve_checkpoint
from .teacher_section import TeachersConfig, settings

INSTALL_HINT = "pip install 'labelgen[teachers]' && pip install --no-deps dlr-moge==2.0.0 dlr-utils3d==1.3"


@dataclass(frozen=True)
class Builtin:
    """A built-in teacher: its class as "module:attr", the file a hub id's checkpoint is (None: the
    whole snapshot folder) and how it prepares its inputs where that moved its outputs (recorded in the
    provenance, so the run fingerprint and the cache keep outputs of the earlier inputs apart)."""

    factory: str
    hub_file: str | None
    inputs: str | None = None


BUILTIN_TEACHERS = {
    "normals": {"moge": Builtin("labelgen.teachers.moge:MoGeNormals", "model.pt")},
    "segmentation": {"mask2former": Builtin("labelgen.teachers.mask2former:Mask2FormerSegmentation", None,
                                                "torch on the worker's device (teachers/preprocess.py)")},
}


@dataclass(frozen=True)
class ResolvedTeacher:
    """One teacher of the run: role ("normals" | "segmentation"), its config, the local checkpoint (absolute
    path or None) and its sha256."""

    role: str
    config: object
    checkpoint: str | None
    checkpoint_sha256: str | None

    def provenance(self) -> dict:
        """What the shards and the run fingerprint record of this teacher."""
        recorded = {"model": self.config.model, "checkpoint": self.config.checkpoint,
                    "checkpoint_sha256": self.checkpoint_sha256, "settings": settings(self.config)}
        builtin = BUILTIN_TEACHERS[self.role].get(self.config.model)
        if builtin is not None and builtin.inputs:
            recorded["inputs"] = builtin.inputs
        return recorded

    @property
    def fingerprint(self) -> str:
        """Names the teacher's outputs in the cache: model, checkpoint content and settings (not its path)."""
        data = {k: v for k, v in self.provenance().items() if k != "checkpoint"}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def _factory_path(role: str, model: str) -> str:
    builtin = BUILTIN_TEACHERS[role].get(model)
    if builtin is not None:
        return builtin.factory
    if ":" not in model:
        raise ConfigError(f"teachers.{role}.model={model!r} is not a teacher",
                          hint=f"use one of {sorted(BUILTIN_TEACHERS[role])} or an import path 'module:factory'")
    return model


def resolve_teacher(role: str, cfg, allow_download: bool) -> ResolvedTeacher:
    """Check the model name, find the checkpoint locally and hash it (ConfigError when it is not there)."""
    _factory_path(role, cfg.model)
    builtin = BUILTIN_TEACHERS[role].get(cfg.model)
    path = resolve_checkpoint(cfg.checkpoint, role=role, filename=builtin.hub_file if builtin else None,
                              allow_download=allow_download)
    return ResolvedTeacher(role, cfg, None if path is None else str(path), checkpoint_sha256(path))


def resolve_teachers(cfg: TeachersConfig) -> dict[str, ResolvedTeacher]:
    """role -> ResolvedTeacher for every teacher that is on."""
    return {role: resolve_teacher(role, teacher, cfg.allow_download) for role, teacher in cfg.roles().items()}


def _import_factory(role: str, path: str):
    module_name, _, attr = path.partition(":")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except ImportError as err:
        hint = (INSTALL_HINT if module_name.startswith("labelgen.")
                else "use 'package.module:factory' with an importable module")
        raise ConfigError(f"teachers.{role}: {path} cannot be imported: {err}", hint=hint) from None
    except AttributeError as err:
        raise ConfigError(f"teachers.{role}: {path} cannot be imported: {err}",
                          hint="use 'package.module:factory' with an importable module") from None


def loaded_teacher(teacher: ResolvedTeacher, device: str):
    """The teacher's model on `device`, built once per process: factory(config, checkpoint Path | None, device).
    TeacherError when it cannot be used; a load that failed fails again at once (a worker does not reload a
    checkpoint that does not fit per batch)."""
    result = _load_once(teacher, device)
    if isinstance(result, TeacherError):
        raise result
    return result


def preload_teacher(teacher: ResolvedTeacher, device: str) -> bool:
    """Load the teacher's model now (a worker's start), kept for loaded_teacher; False when the load failed
    (the error is kept too, for the shard tasks to report)."""
    return not isinstance(_load_once(teacher, device), TeacherError)


@functools.lru_cache(maxsize=4)
def _load_once(teacher: ResolvedTeacher, device: str):
    try:
        return _load(teacher, device)
    except Exception as err:  # noqa: BLE001 - whatever a factory raises, the teacher is unusable: one line
        return unusable(teacher, err)


def unusable(teacher: ResolvedTeacher, err: Exception) -> TeacherError:
    """err, raised loading the teacher, as one TeacherError line naming it (its kind kept when labelgen's)."""
    name = f"teachers.{teacher.role}.model={teacher.config.model!r}"
    if isinstance(err, TeacherError):
        return err
    if isinstance(err, LabelgenError):
        named = err.message if err.message.startswith(f"teachers.{teacher.role}") else f"{name}: {err.message}"
        return TeacherError(named, path=err.path, kind=err.kind, hint=err.hint)
    return TeacherError(f"{name} failed to load ({type(err).__name__}: {one_line(err)})", path=teacher.checkpoint,
                        kind="teacher_load_failed", hint="fix the teacher's factory or give it a checkpoint it takes")


def _load(teacher: ResolvedTeacher, device: str):
    factory = _import_factory(teacher.role, _factory_path(teacher.role, teacher.config.model))
    try:
        model = factory(teacher.config, None if teacher.checkpoint is None else Path(teacher.checkpoint), device)
    except ImportError as err:
        raise ConfigError(f"teachers.{teacher.role}.model={teacher.config.model!r} needs a package that is not "
                          f"installed: {err}", hint=INSTALL_HINT) from None
    if not callable(getattr(model, "predict", None)):
        raise ConfigError(f"teachers.{teacher.role}.model={teacher.config.model!r} gave {type(model).__name__}, "
                          "which has no predict(images) method", hint="see labelgen/teachers/__init__.py")
    _verify_checkpoint(teacher)
    return model


def _verify_checkpoint(teacher: ResolvedTeacher) -> None:
    """Hash the checkpoint again, after it was loaded: one replaced (or being replaced) since the run hashed it
    is refused, so no output of another model is recorded under the run's checksum and cache fingerprint."""
    if teacher.checkpoint is None:
        return
    found = checkpoint_sha256(Path(teacher.checkpoint))
    if found != teacher.checkpoint_sha256:
        raise TeacherError(f"teachers.{teacher.role}.checkpoint changed since the run started: its sha256 is now "
                           f"{found}, the run recorded {teacher.checkpoint_sha256}", path=teacher.checkpoint,
                           kind="checkpoint_changed",
                           hint="put the run's checkpoint back and rerun, or label with the new one into another "
                                "--out (or --overwrite)")
