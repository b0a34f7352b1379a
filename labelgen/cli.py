"""The `labelgen` command. Each subcommand lives in its own module exposing `register(subparsers)`."""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import LabelgenError

# module path of each subcommand group; each module defines register(subparsers) that adds its
# parser(s) and sets `func` (args -> exit code) as the default.
COMMAND_MODULES = (
    "labelgen.engine.cli",
    "labelgen.taxonomy.cli",
    "labelgen.train.cli",
    "labelgen.io.index_cli",
    "labelgen.report.cli",
    "labelgen.eval.cli",
)


def build_parser() -> argparse.ArgumentParser:
    from ._version import __version__

    parser = argparse.ArgumentParser(prog="labelgen", description="GESS pseudo-labels: index, run, verify, train.")
    parser.add_argument("--version", action="version", version=f"labelgen {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LabelgenError as err:
        print(f"labelgen {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file system refusal, not a bug: one line naming the path (other errors trace back)
        where = f"{err.filename}: " if err.filename else ""
        print(f"labelgen {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
