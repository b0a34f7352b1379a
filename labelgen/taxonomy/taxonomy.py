"""Category name -> reliability class (0 volatile, 1 stable, 2 dynamic, 3 short_term), docs/labels.md section 5.

Resolution of one name, first hit wins (rule names as reported by `labelgen taxonomy check`):
a name may list alternatives separated by commas ("palm, palm tree"); the *strict* rules are tried on
every alternative in order, then the *loose* rules on every alternative in order.
  strict  name / synonym   the normalised name is a table name or synonym (tables by priority: user
                           tables, then ADE20K-150, then COCO-panoptic-133; in a table names beat synonyms,
                           earlier rows beat later ones)
          suffix           ... after dropping trailing COCO suffixes: "sky-other-merged" -> "sky"
          plural           ... with the last word made singular: "potted plants" -> "potted plant"
  loose   hyphen_head      the part before the first '-' (COCO "head-modifier" style): "wall-concrete" -> "wall"
          head_noun        the last word of a multi-word name (English head noun): "pickup truck" -> "truck"
          keyword          the first word, scanning right to left, found in the keyword rules
                           (tables/keywords.csv): "tree trunk" -> "trunk" -> short_term
A name no rule resolves is unknown: `lookup` gives None, `classify` the caller's fallback.
"""
from __future__ import annotations

import functools
import hashlib
import json
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..spec import CLASS_NAMES, IGNORE_CLASS
from .names import drop_coco_suffixes, normalize_name, singular, singular_key, split_alternatives
from .tables import (
    KEYWORDS_TABLE,
    PACKAGE_TABLES,
    CategoryTable,
    package_table_path,
    read_keywords,
    read_table,
)

RULES_VERSION = 1   # bump when the resolution rules change: it enters Taxonomy.hash()
VALID_CLASSES = tuple(range(len(CLASS_NAMES))) + (IGNORE_CLASS,)


@dataclass(frozen=True)
class Resolution:
    """How one name resolved: `alternative` is the comma-separated part that matched `matched`."""

    name: str
    alternative: str
    category: int
    rule: str        # name | synonym | suffix | plural | hyphen_head | head_noun | keyword
    source: str      # table label, or "keywords"
    matched: str     # the table key or keyword that matched

    @property
    def category_name(self) -> str:
        return CLASS_NAMES[self.category]


@dataclass(frozen=True)
class Hit:
    category: int
    kind: str        # name | synonym
    source: str
    matched: str


@dataclass(frozen=True)
class Conflict:
    """A key two table rows give different classes; `kept` wins by priority."""

    key: str
    kept: Hit
    dropped: Hit


class Taxonomy:
    """Name -> class lookup over category tables (highest priority first) plus keyword rules.

    `unknown` tallies the names `classify` could not resolve in this process (for run reports).
    """

    def __init__(self, tables: Sequence[CategoryTable], keywords: Mapping[str, int]):
        self.tables = tuple(tables)
        self.keywords = dict(keywords)
        self.unknown: Counter[str] = Counter()
        self._index: dict[str, Hit] = {}
        conflicts = []
        for table in self.tables:
            for kind in ("name", "synonym"):
                for entry in table.entries:
                    for text in (entry.name,) if kind == "name" else entry.synonyms:
                        key = normalize_name(text)
                        hit = Hit(entry.category, kind, table.label, key)
                        kept = self._index.setdefault(key, hit)
                        if kept.category != hit.category:
                            conflicts.append(Conflict(key, kept, hit))
        self.conflicts = tuple(conflicts)
        self._memo: dict[str, Resolution | None] = {}

    # --- building -------------------------------------------------------------------------------
    def with_table(self, path) -> Taxonomy:
        """A new taxonomy where the user table at `path` overrides (and extends) this one's tables."""
        return Taxonomy((read_table(path),) + self.tables, self.keywords)

    # --- lookup ---------------------------------------------------------------------------------
    def resolve(self, name: str) -> Resolution | None:
        """The Resolution of `name` (module docstring), or None if no rule resolves it."""
        name = str(name)
        if name not in self._memo:
            self._memo[name] = self._resolve(name)
        return self._memo[name]

    def lookup(self, name: str) -> int | None:
        """Class 0..3 of `name`, None if unknown."""
        resolution = self.resolve(name)
        return None if resolution is None else resolution.category

    def classify(self, name: str, unknown_class: int = IGNORE_CLASS) -> int:
        """Class of `name`; `unknown_class` (0..3 or 255 = ignore, the spec default) if unknown, tallied in
        `self.unknown`."""
        _check_class(unknown_class)
        category = self.lookup(name)
        if category is None:
            self.unknown[str(name)] += 1
            return unknown_class
        return category

    def classify_many(self, names: Iterable[str], unknown_class: int = IGNORE_CLASS) -> np.ndarray:
        """(N,) uint8 classes of `names`, the fallback for unknown ones."""
        return np.array([self.classify(n, unknown_class) for n in names], dtype=np.uint8)

    def hash(self) -> str:
        """sha256 over the rules version, the tables' rows in priority order and the keyword rules.

        Table labels (file names) are left out: the same content loaded from another path hashes equal.
        """
        content = {
            "rules_version": RULES_VERSION,
            "tables": [[[e.name, list(e.synonyms), e.category] for e in t.entries] for t in self.tables],
            "keywords": sorted(self.keywords.items()),
        }
        blob = json.dumps(content, ensure_ascii=False, separators=(",", ":")).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()

    # --- rules ----------------------------------------------------------------------------------
    def _resolve(self, name: str) -> Resolution | None:
        alternatives = split_alternatives(name) or [name]
        for rules in (self._strict, self._loose):
            for alternative in alternatives:
                found = rules(alternative)
                if found is not None:
                    rule, hit = found
                    return Resolution(name, alternative, hit.category, rule, hit.source, hit.matched)
        return None

    def _strict(self, text: str):
        key = normalize_name(text)
        if key in self._index:
            return self._index[key].kind, self._index[key]
        for rule, candidate in (("suffix", drop_coco_suffixes(key)),
                                ("plural", singular_key(drop_coco_suffixes(key)))):
            if candidate in self._index:
                return rule, self._index[candidate]
        return None

    def _loose(self, text: str):
        if "-" in text:
            head = normalize_name(text.split("-", 1)[0])
            for candidate in (head, singular(head)):
                if candidate in self._index:
                    return "hyphen_head", self._index[candidate]
        words = drop_coco_suffixes(normalize_name(text)).split()
        if len(words) > 1:
            for candidate in (words[-1], singular(words[-1])):
                if candidate in self._index:
                    return "head_noun", self._index[candidate]
        for word in reversed(words):
            for candidate in (word, singular(word)):
                if candidate in self.keywords:
                    return "keyword", Hit(self.keywords[candidate], "keyword", KEYWORDS_TABLE, candidate)
        return None


def _check_class(value: int) -> None:
    if value not in VALID_CLASSES:
        raise ConfigError(f"unknown_class={value!r} must be one of {list(VALID_CLASSES)}",
                          hint="0 volatile, 1 stable, 2 dynamic, 3 short_term, 255 ignore")


@functools.lru_cache(maxsize=1)
def default_taxonomy() -> Taxonomy:
    """The packaged tables (ADE20K-150 from SFD2, COCO-panoptic-133) and keyword rules; cached."""
    tables = [read_table(package_table_path(stem), label=stem) for stem in PACKAGE_TABLES]
    return Taxonomy(tables, read_keywords(package_table_path(KEYWORDS_TABLE)))


def load_taxonomy(user_tables: Sequence = ()) -> Taxonomy:
    """The default taxonomy extended by user table CSVs; a later table overrides the earlier ones."""
    taxonomy = default_taxonomy()
    for path in user_tables:
        taxonomy = taxonomy.with_table(path)
    return taxonomy
