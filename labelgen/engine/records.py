"""What a shard task records and returns, as typed records. A record's JSON form is written and read here and
nowhere else (engine/stages/markers.py puts markers on disk; the report takes failures and timings as JSON).

- StageTimings: seconds of a shard's stages (load, teachers, label, write), summed over its batches and parts.
- Failure: a sample (or a whole shard) that failed: its error's record, the sample's name, the shard.
- Labelled: what labelling some of a shard's samples gave: names written, failures, statistics, timings,
  teacher counts, depth scales. The body of a part's result and of a marker.
- PartResult: a part task's result (stages/pack.py pack_part): Labelled and its detached file.
- Marker: OUT/shards/shard-N.json, the record that vouches for a written shard; a task returns it.
- FinalError: a task's result for an error no retry can fix (returned, not raised: dask would retry it).
"""
from __future__ import annotations

import logging
import traceback
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ..errors import RETRIED_KINDS, LabelgenError
from ..output_layout import LOG_FILE

log = logging.getLogger("labelgen.engine")


@dataclass(frozen=True)
class StageTimings:
    """Worker seconds of each stage of a shard (the report's load_s, teacher_s, label_s, write_s)."""

    load_s: float = 0.0
    teacher_s: float = 0.0
    label_s: float = 0.0
    write_s: float = 0.0

    def __add__(self, other: StageTimings) -> StageTimings:
        return StageTimings(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    def writing(self, seconds: float) -> StageTimings:
        """These timings with `seconds` more of writing."""
        return self + StageTimings(write_s=seconds)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> StageTimings:
        """A stage a marker does not time (an older labelgen's) counts 0 s."""
        return cls(**{f.name: data.get(f.name, 0.0) for f in fields(cls)})


@dataclass(frozen=True)
class Failure:
    """One failed sample (name set) or shard (name None): LabelgenError.to_record()'s fields plus where."""

    kind: str
    error: str          # the exception's class name
    message: str
    path: str | None
    hint: str | None
    name: str | None
    shard: int

    @classmethod
    def of(cls, error: Exception, name: str, image: str, shard: int) -> Failure:
        """The failure of sample `name` (its image at `image`) by `error`; an error that is not a LabelgenError
        is a labelgen bug or an unforeseen input: internal_error, its traceback logged (call in its except)."""
        if isinstance(error, LabelgenError):
            entry = error.to_record()
        else:
            log.error("unexpected error on %s:\n%s", name, traceback.format_exc())
            entry = {"kind": "internal_error", "error": type(error).__name__, "message": str(error), "path": None,
                     "hint": f"a labelgen bug or an unforeseen input; see {LOG_FILE} for the traceback"}
        if entry["path"] is None:
            entry["path"] = str(Path(image))
        return cls(**entry, name=name, shard=shard)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> Failure:
        return cls(**{f.name: data[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class Labelled:
    """What labelling some of a shard's samples gave. samples: names written, in order; class_pixels,
    unmapped, stability_counts: engine.stats.ShardStats.to_marker(); teachers: TeacherReport.counts;
    depth_scale: name -> MoGe-2's depth scale against the COLMAP points (io.sfm_scale), of written samples."""

    samples: tuple[str, ...] = ()
    failures: tuple[Failure, ...] = ()
    class_pixels: dict = field(default_factory=dict)
    unmapped: dict = field(default_factory=dict)
    stability_counts: tuple[int, ...] = ()
    timings: StageTimings = field(default_factory=StageTimings)
    teachers: dict = field(default_factory=dict)
    depth_scale: dict = field(default_factory=dict)

    @property
    def retry(self) -> bool:
        """Whether a sample failed for a reason other than its input (OOM, I/O, a bug), which may pass: a rerun
        then redoes the shard."""
        return any(failure.kind in RETRIED_KINDS for failure in self.failures)


@dataclass(frozen=True)
class PartResult:
    """A part task's result: the samples it labelled into `file` (a detached temp file beside the shard, for
    the merge); resumed: it found the shard complete and labelled nothing."""

    labelled: Labelled = field(default_factory=Labelled)
    file: str | None = None
    resumed: bool = False


@dataclass(frozen=True)
class Marker:
    """A written shard: its file (relative to OUT), checksum and size, the task's sample names and
    configuration fingerprint, what labelling it gave, how many parts it was labelled in, the semantic pixels
    it holds, its device. resumed (not on disk): this run found it complete rather than wrote it."""

    shard: int
    file: str
    sha256: str
    bytes: int
    names: tuple[str, ...]
    fingerprint: str
    labelled: Labelled
    parts: int
    semantic_pixels: int | None
    device: str
    resumed: bool = False

    def to_json(self) -> dict:
        """The marker file's document (the key order labelgen has always written: a shard labelled whole has
        its parts after depth_scale, a merged one before)."""
        body = self.labelled
        parts_and_scales = {"depth_scale": body.depth_scale, "parts": self.parts}
        if self.parts > 1:
            parts_and_scales = {"parts": self.parts, "depth_scale": body.depth_scale}
        return {"shard": self.shard, "file": self.file, "sha256": self.sha256, "bytes": self.bytes,
                "names": list(self.names), "fingerprint": self.fingerprint, "samples": list(body.samples),
                "failures": [failure.to_json() for failure in body.failures], "class_pixels": body.class_pixels,
                "unmapped": body.unmapped, "stability_counts": list(body.stability_counts),
                "timings": body.timings.to_json(), "teachers": body.teachers, **parts_and_scales,
                "semantic_pixels": self.semantic_pixels, "device": self.device, "retry": body.retry}

    def index_entry(self) -> dict:
        """The shard's entry in index.json (shards.index.write_index)."""
        return {"file": self.file, "sha256": self.sha256, "bytes": self.bytes, "samples": list(self.labelled.samples),
                "semantic_pixels": self.semantic_pixels}

    @classmethod
    def from_json(cls, data) -> Marker:
        """The marker of a marker file's document; ValueError when it is not one (damaged, hand-edited)."""
        try:
            labelled = Labelled(samples=tuple(data["samples"]),
                                failures=tuple(Failure.from_json(failure) for failure in data["failures"]),
                                class_pixels=data["class_pixels"], unmapped=data["unmapped"],
                                stability_counts=tuple(data["stability_counts"]),
                                timings=StageTimings.from_json(data["timings"]), teachers=data["teachers"],
                                depth_scale=data["depth_scale"])
            return cls(shard=data["shard"], file=data["file"], sha256=data["sha256"], bytes=data["bytes"],
                       names=tuple(data["names"]), fingerprint=data["fingerprint"], labelled=labelled,
                       parts=data["parts"], semantic_pixels=data["semantic_pixels"], device=data["device"])
        except (KeyError, TypeError, AttributeError) as err:
            raise ValueError(f"not a shard marker ({type(err).__name__}: {err})") from None


@dataclass(frozen=True)
class FinalError:
    """A task's result for an error no retry can fix (a full disk, OUT not writable or not visible, a teacher
    that cannot load, the run superseded): the run stops with it at once. LabelgenError.to_record()'s fields."""

    kind: str
    error: str
    message: str
    path: str | None
    hint: str | None

    @classmethod
    def of(cls, error: LabelgenError) -> FinalError:
        return cls(**error.to_record())
