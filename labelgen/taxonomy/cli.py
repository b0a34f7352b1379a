"""`labelgen taxonomy check VOCAB.txt` and `labelgen taxonomy show`."""
from __future__ import annotations

from collections import Counter
from typing import get_args

from ..spec import CLASS_NAMES, LabelSpec, Unknown
from .taxonomy import load_taxonomy
from .vocabulary import read_vocabulary


def register(subparsers) -> None:
    parser = subparsers.add_parser("taxonomy", help="map category names to reliability classes")
    commands = parser.add_subparsers(dest="taxonomy_command", required=True)

    check = commands.add_parser("check", help="show the class and rule of every entry of a vocabulary file")
    check.add_argument("vocabulary", help="text file, one category a line, synonyms comma-separated")
    _add_table_option(check)
    check.set_defaults(func=run_check)

    show = commands.add_parser("show", help="summarise the tables, conflicts and hash")
    _add_table_option(show)
    show.set_defaults(func=run_show)


def _add_table_option(parser) -> None:
    parser.add_argument("--table", action="append", default=[], metavar="CSV",
                        help="user table (name, category, optional synonyms) overriding the packaged ones; "
                             "repeatable, later ones win")


def run_check(args) -> int:
    taxonomy = load_taxonomy(args.table)
    entries = read_vocabulary(args.vocabulary)
    width = min(max(len(e) for e in entries), 40)
    unmapped = []
    print(f"{'#':>4}  {'entry':<{width}}  {'class':<10}  {'rule':<11}  matched")
    for index, entry in enumerate(entries):
        found = taxonomy.resolve(entry)
        if found is None:
            unmapped.append((index, entry))
            print(f"{index:>4}  {entry:<{width}}  {'-':<10}  {'unmapped':<11}  -")
        else:
            matched = f"{found.matched!r} ({found.source})"
            if found.alternative != entry:
                matched += f" via {found.alternative!r}"
            print(f"{index:>4}  {entry:<{width}}  {found.category_name:<10}  {found.rule:<11}  {matched}")
    print(f"{len(entries)} entries, {len(entries) - len(unmapped)} mapped, {len(unmapped)} unmapped")
    if unmapped:
        default = LabelSpec().unknown
        print(f"unmapped (these get the class spec.unknown names, default {default}; labelgen run: "
              f"--set spec.unknown={'|'.join(get_args(Unknown))}):")
        for index, entry in unmapped:
            print(f"{index:>4}  {entry}")
    return 0


def run_show(args) -> int:
    taxonomy = load_taxonomy(args.table)
    print(f"{'table':<24} {'rows':>5}  " + "  ".join(f"{name:>10}" for name in CLASS_NAMES))
    for table in taxonomy.tables:
        counts = Counter(entry.category for entry in table.entries)
        print(f"{table.label:<24} {len(table.entries):>5}  "
              + "  ".join(f"{counts[c]:>10}" for c in range(len(CLASS_NAMES))))
    print(f"keyword rules: {len(taxonomy.keywords)}")
    for conflict in taxonomy.conflicts:
        kept, dropped = conflict.kept, conflict.dropped
        print(f"conflict {conflict.key!r}: {CLASS_NAMES[kept.category]} ({kept.source}) kept over "
              f"{CLASS_NAMES[dropped.category]} ({dropped.source})")
    print(f"hash: {taxonomy.hash()}")
    return 0
