"""JSON from files a user hands in, every failure a typed error naming the file: bad syntax, bad UTF-8,
nesting deep enough to exhaust the parser's recursion limit, integers too long to convert."""
from __future__ import annotations

import json

from ..errors import InputError
from .policy import input_file


def parse_json(text: str, *, path, kind: str, where: str | None = None, error: type = InputError,
               hint: str | None = None):
    """json.loads(text); on failure `error` (InputError or ConfigError) of `kind` naming `path` and, when
    given, `where` in it ("line 3")."""
    try:
        return json.loads(text)
    except RecursionError:  # the C parser guards its recursion: a document 200k levels deep lands here
        problem = "nested too deeply to parse"
    except ValueError as err:  # JSONDecodeError, or an integer with more digits than Python converts
        problem = f"not valid JSON ({err.msg if isinstance(err, json.JSONDecodeError) else err})"
    raise error(f"{where}: {problem}" if where else problem, path=path, kind=kind, hint=hint)


def read_json(path, *, what: str, kind: str, missing_kind: str, error: type = InputError, hint: str | None = None):
    """The JSON document in the regular file `path` (inside the data root in force, see labelgen.io.policy);
    errors as parse_json, plus `missing_kind` when it is absent and "not_a_file" for FIFOs and devices."""
    path = input_file(path, what=what, missing_kind=missing_kind)
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a BOM (Windows editors) is not JSON
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"cannot read {what}: {err}", path=path, kind=kind, hint=hint) from None
    return parse_json(text, path=path, kind=kind, error=error, hint=hint)
