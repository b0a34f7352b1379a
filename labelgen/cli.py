"""The `labelgen` command. Each subcommand lives in its own module exposing `register(subparsers)`."""
from __future__ import annotations

import argparse
import atexit
import difflib
import functools
import gc
import importlib
import sys

from .errors import LabelgenError

# module of each subcommand group -> the command words it registers: each module defines register(subparsers)
# that adds those parsers and sets `func` (args -> exit code) as their default. `labelgen WORD ...` imports
# only WORD's module: the others pull in numpy, OpenCV and h5py, which a command that does not use them should
# not wait for, and `labelgen run` starts its worker
# processes' imports as early as it can (engine/cli.py).
COMMAND_MODULES = {
    "labelgen.engine.cli": ("run", "verify", "inspect"),
    "labelgen.taxonomy.cli": ("taxonomy",),
    "labelgen.train.cli": ("train", "export-features", "export-model"),
    "labelgen.io.index_cli": ("index",),
    "labelgen.report.cli": ("preview", "report"),
    "labelgen.eval.cli": ("eval",),
}


class _Parser(argparse.ArgumentParser):
    """argparse's parser whose errors also name the options of the command line it does not know: argparse
    reports a missing required option first, so `--output X` for `--out X` said only "required: --out".
    argv: the command line, handed down to the subcommands' parsers."""

    def __init__(self, *args, argv=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.argv = list(argv)

    def add_subparsers(self, **kwargs):
        kwargs.setdefault("parser_class", functools.partial(_Parser, argv=self.argv))
        return super().add_subparsers(**kwargs)

    def _unknown_options(self) -> list[str]:
        known = [option for option in self._option_string_actions if option.startswith("--")]
        unknown = []
        for token in self.argv:
            name = token.split("=", 1)[0]
            if not name.startswith("--") or name == "--" or any(option.startswith(name) for option in known):
                continue   # an option of this parser, or an abbreviation argparse accepts
            close = difflib.get_close_matches(name, known, n=1)
            unknown.append(f"{name} (did you mean {close[0]}?)" if close else name)
        return unknown

    def error(self, message):
        unknown = self._unknown_options() if message.startswith("the following arguments are required") else []
        if unknown:
            message = f"{message}; unknown option(s): {', '.join(unknown)}"
        super().error(message)


def build_parser(command: str | None = None, argv=()) -> argparse.ArgumentParser:
    """The `labelgen` parser; given a command word, with only the subcommands of its module (all otherwise).
    argv: the command line it will parse, named by its errors (_Parser)."""
    from ._version import __version__

    parser = _Parser(prog="labelgen", description="GESS pseudo-labels: index, run, verify, train.", argv=argv)
    parser.add_argument("--version", action="version", version=f"labelgen {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    modules = [name for name, words in COMMAND_MODULES.items() if command in words] or list(COMMAND_MODULES)
    for module_name in modules:
        importlib.import_module(module_name).register(subparsers)
    return parser


def _skip_the_last_collection() -> None:
    """At exit, leave what is still loaded (dask, numpy, OpenCV: some 10^5 objects) out of the interpreter's
    last garbage collection, which would walk them all after a command's last line. Registered before the libraries' own exit
    handlers, so it runs after them; once per process however often main() runs (tests)."""
    atexit.unregister(gc.freeze)
    atexit.register(gc.freeze)


def main(argv: list[str] | None = None) -> int:
    _skip_the_last_collection()
    argv = sys.argv[1:] if argv is None else argv
    # the command word comes first: the top-level parser takes no option with a value (-h before it: all)
    parser = build_parser(argv[0] if argv else None, argv)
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
