"""Vocabulary files: one category a line, in the index order a model predicts them.

A line may list synonyms separated by commas ("building, edifice") and may carry an ODISE-style
"<index>:" prefix, which is dropped: the entry's index is always its line number counted from 0.
Trailing blank lines are ignored; a blank line between entries is an error (it would shift indices).
"""
from __future__ import annotations

from ..errors import InputError
from ..files.regular import regular_file
from .names import strip_id_prefix


def read_vocabulary(path) -> list[str]:
    """Entries of the vocabulary file at `path` (index = position); InputError if missing or malformed."""
    path = regular_file(path, what="vocabulary file", missing_kind="missing_file")  # a FIFO would block the read
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a BOM (Windows editors) is not part of line 0
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"unreadable vocabulary: {err}", path=path, kind="bad_vocabulary",
                         hint="a UTF-8 text file, one category a line") from None
    entries = [strip_id_prefix(line).strip() for line in text.splitlines()]
    while entries and not entries[-1]:
        entries.pop()
    if not entries:
        raise InputError("vocabulary is empty", path=path, kind="bad_vocabulary",
                         hint="one category a line, in the model's class order")
    blank = [i + 1 for i, entry in enumerate(entries) if not entry]
    if blank:
        raise InputError(f"blank line(s) {blank[:5]} between entries", path=path, kind="bad_vocabulary",
                         hint="remove them: an entry's index is its line number, blank lines shift it")
    return entries
