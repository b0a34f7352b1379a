"""The teacher stage of a shard task: raw samples (decoded once) -> teacher outputs, from the cache or from
the model in same-size batches on the worker's device -> RawSample.normals / .classes (and .depth where MoGe-2's
depth is taken, teachers.depth), which the label stage then uses exactly like the maps read from files.

Each role's output passes through its cache form (normals float16, segment ids int32 + names) on both
paths, so a sample labelled from the cache is bit for bit the one labelled from a fresh forward.
"""
from __future__ import annotations

import hashlib
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import groupby
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LabelgenError, one_line
from ..io.depth import sanitize_depth
from ..io.manifest import SampleRecord
from ..io.moge import MIN_NORMAL_NORM, unit_normals
from ..io.sample import RawSample
from ..output_layout import TEACHER_CACHE_DIR
from .cache import CacheRead, TeacherCache, image_digest
from .device import peak_memory
from .prefetch import Prefetch, stacked
from .registry import BUILTIN_TEACHERS, ResolvedTeacher, loaded_teacher, resolve_teachers
from .teacher_section import TeachersConfig

log = logging.getLogger("labelgen.teachers")
INT32 = np.iinfo(np.int32)


@dataclass(frozen=True)
class TeacherStage:
    """The run's teachers (in role order) and where their cache is; empty = no teacher stage."""

    teachers: tuple[ResolvedTeacher, ...] = ()
    cache_dir: str | None = None
    depth: str | None = None     # the normals teacher's depth for: "every" image, those "missing" a depth file

    @property
    def batch_size(self) -> int:
        return max([t.config.batch_size for t in self.teachers], default=1)

    def without_teacher_inputs(self, record: SampleRecord) -> SampleRecord:
        """The record without the file inputs a teacher replaces (they are not read)."""
        replaced = {t.role: None for t in self.teachers}
        if self.depth == "every":
            replaced.update(depth=None, depth_format=None)
        return replace(record, **replaced) if replaced else record

    def wants_depth(self, teacher: ResolvedTeacher, raw: RawSample) -> bool:
        """Whether the teacher gives this sample's depth (raw.depth is None: the sample has no depth file)."""
        return teacher.role == "normals" and (self.depth == "every" or (self.depth == "missing" and raw.depth is None))

    def provenance(self) -> dict:
        roles = {t.role: t.provenance() for t in self.teachers}
        if self.depth:
            roles["depth"] = {"teacher": "normals", "for": DEPTH_FOR[self.depth]}
        return roles


DEPTH_FOR = {"every": "every image", "missing": "images without a depth file"}


def _bad_output(teacher: ResolvedTeacher, message: str, did: str = "returned") -> ConfigError:
    return ConfigError(f"teachers.{teacher.role}.model={teacher.config.model!r} {did} {message}",
                       kind="bad_teacher_output", hint="see the teacher interface in labelgen/teachers/__init__.py")


def _encode_normals(teacher, output: dict, hw) -> dict[str, np.ndarray]:
    """The normals' cache form (float16 (H, W, 3)); bad_teacher_output when they are not float (H, W, 3), or
    when that form leaves a pixel unusable (NaN, inf: above float16's range, or a non-zero vector too short to
    be a direction) or no pixel with a normal: the sample would silently have none."""
    normals = np.asarray(output.get("normals"))
    if normals.shape != (*hw, 3) or normals.dtype.kind != "f":
        raise _bad_output(teacher, f"normals {normals.dtype} {normals.shape}, not float ({hw[0]}, {hw[1]}, 3)")
    with np.errstate(over="ignore", invalid="ignore"):
        stored = normals.astype(np.float16)
        norm = np.linalg.norm(stored.astype(np.float32), axis=-1)
    none = ~stored.any(axis=-1)
    unusable = ~none & ~(np.isfinite(norm) & (norm >= MIN_NORMAL_NORM))
    if unusable.any():
        raise _bad_output(teacher, f"normals with {int(unusable.sum())} unusable pixel(s) of {none.size} (NaN, "
                                   f"beyond float16's range or shorter than {MIN_NORMAL_NORM}): give unit normals, "
                                   "(0, 0, 0) where there is none")
    if none.all():
        raise _bad_output(teacher, "no normal on any pixel (all (0, 0, 0)): the sample would have none")
    return {"normals": stored}


def _encode_depth(teacher, output: dict, hw) -> dict[str, np.ndarray]:
    depth = np.asarray(output.get("depth"))
    if depth.shape != tuple(hw) or depth.dtype.kind != "f":
        raise _bad_output(teacher, f"depth {depth.dtype} {depth.shape}, not float ({hw[0]}, {hw[1]})")
    return {"depth": depth.astype(np.float32)}


def _apply_normals(raw: RawSample, arrays: dict, context: dict) -> None:
    raw.normals = unit_normals(arrays["normals"].astype(np.float32))
    if "depth" in arrays:  # through the depth files' validity rule (0 = invalid; none valid: no_valid_depth)
        raw.depth = sanitize_depth(arrays["depth"], path=raw.sources.get("image"))


def _in_int32(values) -> bool:
    return len(values) == 0 or (INT32.min <= min(values) and max(values) <= INT32.max)


def _encode_segments(teacher, output: dict, hw) -> dict[str, np.ndarray]:
    """The segmentation's cache form: ids int32 (H, W), segment_ids int32 (S,), segment_names str (S,);
    bad_teacher_output when ids are not integer (H, W), names not a dict of integer ids, or an id does not fit
    int32 (it would alias another)."""
    ids, names = np.asarray(output.get("ids")), output.get("names")
    if ids.shape != tuple(hw) or ids.dtype.kind not in "iu" or not isinstance(names, dict):
        raise _bad_output(teacher, f"ids {ids.dtype} {ids.shape} and names {type(names).__name__}, not integer "
                                   f"({hw[0]}, {hw[1]}) and a dict")
    if not all(isinstance(k, (int, np.integer)) and not isinstance(k, bool) for k in names):
        raise _bad_output(teacher, "names whose keys are not all integer segment ids")
    keys = sorted(int(k) for k in names)
    if not (_in_int32(keys) and _in_int32([int(ids.min()), int(ids.max())] if ids.size else [])):
        raise _bad_output(teacher, f"segment ids outside int32 ({INT32.min}..{INT32.max}), which would alias "
                                   "other segments: number the segments within int32")
    names = {int(k): v for k, v in names.items()}
    return {"ids": ids.astype(np.int32), "segment_ids": np.array(keys, np.int32).reshape(-1),
            "segment_names": np.array([str(names[k]) for k in keys], dtype=str).reshape(-1)}


def _apply_segments(raw: RawSample, arrays: dict, context: dict) -> None:
    from ..io.segmentation import classify_label_map

    names = dict(zip(arrays["segment_ids"].tolist(), arrays["segment_names"].tolist()))
    result = classify_label_map(arrays["ids"], names, raw.image.shape[:2], context["taxonomy"],
                                context["unknown_class"], path=raw.sources.get("image"))
    raw.classes, raw.unmapped = result.classes, dict(result.unmapped)


@dataclass(frozen=True)
class Role:
    """How one role's teacher output is checked and stored (encode) and put into a RawSample (apply)."""

    encode: Callable[[ResolvedTeacher, dict, tuple], dict[str, np.ndarray]]
    apply: Callable[[RawSample, dict, dict], None]


PEAK = "peak_gpu_mib"
REDONE = "entries_redone"   # [{"path", "problem"}]: the damaged or misfiled cache entries recomputed
MAX_NAMED = 20              # of them named in a report (all are counted, and logged in run.log)
ROLES = {"normals": Role(_encode_normals, _apply_normals), "segmentation": Role(_encode_segments, _apply_segments)}


@dataclass
class TeacherReport:
    """Per role: outputs computed, read from the cache, and cache entries found damaged (or misfiled: written
    for another key), the first of them named (entries_redone); on CUDA also peak_gpu_mib, the highest peak GPU
    memory of one of its batches (torch.cuda.max_memory_allocated during it); seconds spent."""

    counts: dict = field(default_factory=dict)
    seconds: float = 0.0

    def _role(self, role: str) -> dict:
        return self.counts.setdefault(role, {"computed": 0, "cached": 0, "damaged": 0})

    def count(self, role: str, what: str, n: int = 1) -> None:
        """Add n to one count: computed, cached, damaged, misfiled (cache entries written for another key), or
        depth (samples given the teacher's depth)."""
        role_counts = self._role(role)
        role_counts[what] = role_counts.get(what, 0) + n

    def peak(self, role: str, mib: float | None) -> None:
        if mib is not None:
            role_counts = self._role(role)
            role_counts[PEAK] = max(role_counts.get(PEAK, 0.0), round(mib, 1))

    def name_entries(self, role: str, entries: list[dict]) -> None:
        named = self._role(role).setdefault(REDONE, [])
        named.extend(entries[:max(0, MAX_NAMED - len(named))])

    def redone(self, role: str, status: str, path, problem: str) -> None:
        """A cache entry found damaged or misfiled (status), recomputed: counted, and named (the first
        MAX_NAMED of a run) in the report and in run.log."""
        log.warning("teacher cache entry %s %s; recomputed", path, problem)
        self.count(role, status)
        self.name_entries(role, [{"path": str(path), "problem": f"{status}: {problem}"}])

    def merge(self, other: TeacherReport) -> None:
        for role, counts in other.counts.items():
            for what, n in counts.items():
                if what == PEAK:
                    self.peak(role, n)
                elif what == REDONE:
                    self.name_entries(role, n)
                else:
                    self.count(role, what, n)
        self.seconds += other.seconds


def _batches(raws: list[RawSample], size: int, with_depth: dict[int, bool]):
    """(with depth, batch): batches of at most `size` samples of one image size, all with or all without depth
    (with_depth: id(raw) -> bool)."""
    def key(i):
        return raws[i].image.shape, with_depth[id(raws[i])]

    for (_, depth), group in groupby(sorted(range(len(raws)), key=key), key=key):
        members = list(group)
        for start in range(0, len(members), size):
            yield depth, [raws[i] for i in members[start:start + size]]


def _call(model, teacher: ResolvedTeacher, images: np.ndarray, K: np.ndarray | None, inputs=None) -> list[dict]:
    """model.predict(images[, K]) checked to be one dict per image (inputs: a built-in's prepared inputs of
    them, passed on); a user teacher that raises or anything that returns something else is bad_teacher_output
    naming it (its traceback in run.log). A built-in's raise (labelgen's bug) and running out of memory (a
    rerun may have the memory) propagate: internal_error, retried."""
    try:
        if inputs is not None:
            outputs = model.predict(images, inputs=inputs)
        else:
            outputs = model.predict(images) if K is None else model.predict(images, K=K)
    except Exception as err:  # a user teacher's own failure, recorded for its samples
        torch = sys.modules.get("torch")
        if (isinstance(err, MemoryError) or (torch is not None and isinstance(err, torch.cuda.OutOfMemoryError))
                or teacher.config.model in BUILTIN_TEACHERS[teacher.role]):
            raise
        log.info("teachers.%s.model=%r raised on %d image(s)", teacher.role, teacher.config.model, len(images),
                 exc_info=True)
        raise _bad_output(teacher, f"{type(err).__name__}: {one_line(err)}", did="raised") from None
    if not isinstance(outputs, (list, tuple)):
        raise _bad_output(teacher, f"{type(outputs).__name__} from predict(), not a list of one dict per image")
    if len(outputs) != len(images):
        raise _bad_output(teacher, f"{len(outputs)} outputs for {len(images)} images")
    for output in outputs:
        if not isinstance(output, dict):
            raise _bad_output(teacher, f"a {type(output).__name__} for an image, not a dict")
    return list(outputs)


def _chunks(model, batch: list[RawSample]) -> list[list[RawSample]]:
    """The samples of each forward of a batch: one per image unless the model declares batch_invariant: a
    forward's float reductions depend on how many images it holds, and an image's outputs must not depend on
    the batch it fell into (batch_size, a shard's last batch, a cache entry redone alone)."""
    return [batch] if getattr(model, "batch_invariant", False) else [[raw] for raw in batch]


def _predict(model, teacher: ResolvedTeacher, batch: list[RawSample], K: np.ndarray | None,
             prefetch: Prefetch | None) -> list[dict]:
    """The outputs of a same-size batch, forward by forward (_chunks); a built-in's inputs from the prefetch."""
    outputs, start = [], 0
    for chunk in _chunks(model, batch):
        # a user teacher gets a copy it may write into; a built-in's (prefetched) reads the samples' own images
        images = stacked(chunk) if prefetch else np.stack([raw.image for raw in chunk])
        inputs = prefetch.take(chunk) if prefetch else None
        outputs += _call(model, teacher, images, None if K is None else K[start:start + len(chunk)], inputs)
        start += len(chunk)
    return outputs


def _forward(model, teacher: ResolvedTeacher, batch: list[RawSample], device: str, report: TeacherReport,
             with_depth: bool, prefetch: Prefetch | None = None) -> list[dict]:
    """The teacher's encoded outputs of one same-size batch (with depth: predict(images, K) and its "depth");
    its peak GPU memory into the report."""
    with peak_memory(device) as peak:
        outputs = _predict(model, teacher, batch, np.stack([raw.K for raw in batch]) if with_depth else None,
                           prefetch)
    report.peak(teacher.role, peak["mib"])
    encoded = []
    for raw, output in zip(batch, outputs):
        arrays = ROLES[teacher.role].encode(teacher, output, raw.image.shape[:2])
        encoded.append({**arrays, **_encode_depth(teacher, output, raw.image.shape[:2])} if with_depth else arrays)
    return encoded


def _forward_isolating(model, teacher, batch, device, fail, report, with_depth,
                       prefetch: Prefetch | None) -> list[tuple[RawSample, dict]]:
    """(sample, encoded output) of a batch; if the batch fails as a whole, one by one, failing only the bad
    (their inputs prepared anew, in this thread)."""
    try:
        return list(zip(batch, _forward(model, teacher, batch, device, report, with_depth, prefetch)))
    except Exception as err:  # noqa: BLE001 - narrowed below, sample by sample
        if len(batch) == 1:
            fail(err, batch[0])
            return []
    done = []
    for raw in batch:
        try:
            done.append((raw, _forward(model, teacher, [raw], device, report, with_depth)[0]))
        except Exception as err:  # noqa: BLE001 - recorded in the report
            fail(err, raw)
    return done


def _cache_key(teacher: ResolvedTeacher, digest: str, raw: RawSample, with_depth: bool) -> tuple[str, str]:
    """(fingerprint, digest) of a sample's cache entry. With depth, MoGe was given the FoV from K, which
    changes its outputs: the entry is the teacher's "-depth" one, keyed by the image and K's fx and width."""
    if not with_depth:
        return teacher.fingerprint, digest
    camera = f"{digest}|fx={float(raw.K[0, 0])!r}|width={raw.image.shape[1]}"
    return f"{teacher.fingerprint}-depth", hashlib.sha256(camera.encode()).hexdigest()


def run_teachers(raws: list[RawSample], stage: TeacherStage, device: str, *, taxonomy, unknown_class: int,
                 fail: Callable[[Exception, RawSample], None]) -> tuple[list[RawSample], TeacherReport]:
    """Fill every raw sample's teacher inputs; returns the samples that got all of them and the counts.
    fail(error, raw) records a sample that is dropped."""
    start, report = time.perf_counter(), TeacherReport()
    cache = TeacherCache(stage.cache_dir) if stage.cache_dir else None
    context = {"taxonomy": taxonomy, "unknown_class": unknown_class}
    digests = {id(raw): image_digest(raw.image) for raw in raws} if cache else {}
    failed: set[int] = set()

    def failing(err: Exception, raw: RawSample) -> None:
        failed.add(id(raw))
        fail(err, raw)

    for teacher in stage.teachers:
        role = ROLES[teacher.role]
        wants = {id(raw): stage.wants_depth(teacher, raw) for raw in raws}
        keys = {id(raw): _cache_key(teacher, digests[id(raw)], raw, wants[id(raw)]) for raw in raws} if cache else {}
        todo = []
        for raw in raws:
            if id(raw) in failed:
                continue
            found = cache.get(*keys[id(raw)]) if cache else CacheRead(None, "miss")
            if found.problem:
                report.redone(teacher.role, found.status, cache.path(*keys[id(raw)]), found.problem)
            if found.arrays is None:
                todo.append(raw)
                continue
            _apply(role, raw, found.arrays, context, teacher, failing, report)
            report.count(teacher.role, "cached")
        # a teacher that cannot load (TeacherError) stops here, not sample by sample
        model = loaded_teacher(teacher, device) if todo else None
        batches = list(_batches(todo, teacher.config.batch_size, wants))
        plan = [chunk for _, batch in batches for chunk in _chunks(model, batch)]
        with Prefetch.of(model, teacher, plan, device) as prefetch:
            for with_depth, batch in batches:
                for raw, arrays in _forward_isolating(model, teacher, batch, device, failing, report, with_depth,
                                                      prefetch):
                    if cache:
                        cache.put(*keys[id(raw)], arrays)
                    _apply(role, raw, arrays, context, teacher, failing, report)
                    report.count(teacher.role, "computed")
    report.seconds = time.perf_counter() - start
    return [raw for raw in raws if id(raw) not in failed], report


def _apply(role: Role, raw: RawSample, arrays: dict, context: dict, teacher: ResolvedTeacher, fail,
           report: TeacherReport) -> None:
    try:
        role.apply(raw, arrays, context)
    except LabelgenError as err:
        fail(err, raw)
        return
    source = f"teacher {teacher.config.model} (checkpoint sha256 {teacher.checkpoint_sha256})"
    raw.sources[teacher.role] = source
    if "depth" in arrays:   # the sample's depth provenance: this teacher, not a file
        raw.sources["depth"] = f"{source}, metric depth with the FoV of K"
        report.count(teacher.role, "depth")


def teacher_stage(cfg: TeachersConfig, out_dir) -> TeacherStage:
    """The run's TeacherStage from teachers.*: checkpoints found locally and hashed here, in the main process,
    so a missing one fails the run before any worker starts."""
    teachers = tuple(resolve_teachers(cfg).values())
    if not teachers:
        return TeacherStage()
    cache_dir = Path(cfg.cache).expanduser() if cfg.cache else Path(out_dir) / TEACHER_CACHE_DIR
    depth = None
    if cfg.normals.model == "moge":
        depth = "every" if cfg.depth == "moge" else "missing"
    return TeacherStage(teachers, str(cache_dir.absolute()), depth)
