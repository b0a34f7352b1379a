"""Typed errors. Every error a user can trigger says what was wrong, where, and what to do."""
from __future__ import annotations


class LabelgenError(Exception):
    """Base of every error labelgen raises on purpose.

    kind: a short stable category (e.g. ``"truncated_h5"``) used to group problems in reports.
    path: the offending file, when there is one.
    hint: what the user can do about it.
    """

    default_kind = "error"

    def __init__(self, message: str, *, path=None, hint: str | None = None, kind: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.hint = hint
        self.kind = kind or self.default_kind
        super().__init__(self._render())

    def _render(self) -> str:
        text = self.message
        if self.path:
            text = f"{self.path}: {text}"
        if self.hint:
            text = f"{text} ({self.hint})"
        return text

    def to_record(self) -> dict:
        """JSON-ready form for run reports and problem files."""
        return {"kind": self.kind, "error": type(self).__name__, "message": self.message,
                "path": self.path, "hint": self.hint}


def one_line(err: BaseException) -> str:
    """An exception's message as one line: its first non-empty line (torch's and transformers' run to many)."""
    return next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)


def record_line(record: dict) -> str:
    """A to_record() dict (or a failure record with kind and message) as one line: [kind] path: message (hint)."""
    where = f"{record['path']}: " if record.get("path") else ""
    hint = f" ({record['hint']})" if record.get("hint") else ""
    return f"[{record['kind']}] {where}{record['message']}{hint}"


class InputError(LabelgenError):
    """A user-supplied file or array is missing, unreadable or malformed."""

    default_kind = "bad_input"


class ShapeError(InputError):
    """An array has the wrong shape, dtype or rank."""

    default_kind = "bad_shape"


class SetupError(LabelgenError):
    """This installation lacks what reading an input takes (an HDF5 compression filter): not the input's fault,
    so a rerun after the fix redoes the sample (RETRIED_KINDS)."""

    default_kind = "missing_codec"


class InternalError(LabelgenError):
    """An invariant of labelgen's own computation broke: a labelgen bug, whatever the input (which its
    checks should have refused first)."""

    default_kind = "internal_error"


# failure kinds a rerun redoes (the shard's marker asks for a retry): not the input's fault
RETRIED_KINDS = frozenset({InternalError.default_kind, SetupError.default_kind})


class SchemaError(LabelgenError):
    """A shard or dataset on disk does not match the schema or its checksums."""

    default_kind = "schema"


class ConfigError(LabelgenError):
    """A recipe or command-line setting is unknown or invalid."""

    default_kind = "config"


class TeacherError(ConfigError):
    """A teacher of the run cannot be used at all (its checkpoint does not load, does not fit its architecture,
    changed since the run started; its package is missing): no sample can get its outputs, so the run stops
    with this one line instead of failing every sample with it."""

    default_kind = "teacher_unusable"


class OutputError(LabelgenError):
    """The output folder cannot be written (read-only, full disk) or holds files labelgen cannot read."""

    default_kind = "output"
