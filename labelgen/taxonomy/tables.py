"""Reading category tables (name -> class CSVs) and the keyword rules, packaged or user-supplied.

Table CSV columns: `name` (required), `category` (0..3 or a class name) and/or `category_name`
(a class name; must agree with `category` when both are given), `synonyms` (optional, '|'-separated).
Other columns (ids, reasons) are kept in the file for people and ignored here.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..errors import InputError
from ..files.regular import regular_file
from ..spec import CLASS_NAMES

PACKAGE_TABLES = ("ade20k150", "coco_panoptic133")   # lower priority last
KEYWORDS_TABLE = "keywords"


@dataclass(frozen=True)
class TableEntry:
    name: str
    synonyms: tuple[str, ...]
    category: int


@dataclass(frozen=True)
class CategoryTable:
    """One table: `label` names it in reports ("ade20k150", "user:my_table.csv"); row order matters."""

    label: str
    entries: tuple[TableEntry, ...]


def package_table_path(stem: str) -> Path:
    return Path(str(resources.files("labelgen.taxonomy") / "tables" / f"{stem}.csv"))


def read_table(path, label: str | None = None) -> CategoryTable:
    """Parse a category table CSV (module docstring); InputError naming the file and line on bad rows."""
    path = Path(path)
    entries = []
    for line_no, row in _read_rows(path, required=("name",)):
        name = (row.get("name") or "").strip()
        if not name:
            raise InputError(f"line {line_no}: empty name", path=path, kind="taxonomy_table",
                             hint="every row needs a category name")
        synonyms = tuple(s.strip() for s in (row.get("synonyms") or "").split("|") if s.strip())
        entries.append(TableEntry(name, synonyms, _parse_category(row, path, line_no)))
    return CategoryTable(label or f"user:{path.name}", tuple(entries))


def read_keywords(path) -> dict[str, int]:
    """Keyword rules CSV (`keyword`, `category` and/or `category_name`) -> {keyword: class}."""
    path = Path(path)
    keywords = {}
    for line_no, row in _read_rows(path, required=("keyword",)):
        word = (row.get("keyword") or "").strip().lower()
        if not word or " " in word:
            raise InputError(f"line {line_no}: keyword {word!r} must be one word", path=path,
                             kind="taxonomy_table")
        keywords[word] = _parse_category(row, path, line_no)
    return keywords


def _read_rows(path: Path, required: tuple[str, ...]):
    regular_file(path, what="taxonomy table", missing_kind="missing_file")  # a FIFO would block the open
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # Excel writes a BOM before the header
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            missing = [c for c in required if c not in header]
            if missing or not {"category", "category_name"} & set(header):
                raise InputError(f"header {header} lacks {missing or ['category or category_name']}",
                                 path=path, kind="taxonomy_table",
                                 hint="columns: name, category (0-3) or category_name, optional synonyms")
            rows = list(reader)
    except FileNotFoundError:
        raise InputError("taxonomy table not found", path=path, kind="missing_file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"unreadable CSV: {err}", path=path, kind="taxonomy_table") from None
    return [(i + 2, row) for i, row in enumerate(rows)]   # line 1 is the header


def _parse_category(row: dict, path: Path, line_no: int) -> int:
    values = [v.strip() for v in (row.get("category"), row.get("category_name")) if v and v.strip()]
    if not values:
        raise InputError(f"line {line_no}: no category", path=path, kind="taxonomy_table",
                         hint=f"give 0-3 or one of {list(CLASS_NAMES)}")
    classes = {_category_value(v, path, line_no) for v in values}
    if len(classes) > 1:
        raise InputError(f"line {line_no}: category and category_name disagree ({values})", path=path,
                         kind="taxonomy_table")
    return classes.pop()


def _category_value(value: str, path: Path, line_no: int) -> int:
    if value.isdigit() and int(value) < len(CLASS_NAMES):
        return int(value)
    if value.lower() in CLASS_NAMES:
        return CLASS_NAMES.index(value.lower())
    raise InputError(f"line {line_no}: category {value!r} is not 0-3 or one of {list(CLASS_NAMES)}",
                     path=path, kind="taxonomy_table")
