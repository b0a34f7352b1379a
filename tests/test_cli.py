import errno

import pytest

from labelgen import cli
from labelgen.errors import InputError

from .fresh import loaded_after


@pytest.fixture
def command(monkeypatch):
    """`labelgen inspect` made to raise the given exception."""
    def install(error):
        def fail(args):
            raise error
        import labelgen.engine.cli as engine_cli

        monkeypatch.setattr(engine_cli, "_cmd_inspect", fail)
    return install


@pytest.mark.parametrize("error, words", [
    (InputError("broken", path="/data/x.jpg", kind="unreadable_image"), "/data/x.jpg: broken"),
    (PermissionError(errno.EACCES, "Permission denied", "/out/run.log"), "/out/run.log: Permission denied"),
    (OSError(errno.ENOSPC, "No space left on device"), "No space left on device"),
])
def test_errors_a_user_can_cause_are_one_line(command, capsys, error, words):
    command(error)
    assert cli.main(["inspect", "out"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"labelgen inspect: error: {words}"]


def test_a_refused_atomic_write_names_the_file_it_was_writing_not_its_temp(tmp_path, capsys):
    from labelgen.demo.dataset import make_demo_dataset

    make_demo_dataset(tmp_path / "data", n_scenes=1, n_images=2, size=(24, 32))
    (tmp_path / "md.jsonl").mkdir()   # the manifest's name is taken by a folder: the rename onto it fails
    assert cli.main(["index", "megadepth", "--root", str(tmp_path / "data"), "--scene-info", "scene_info_0.1_0.7",
                     "--trust-pickle", "--out", str(tmp_path / "md.jsonl")]) == 2
    assert capsys.readouterr().err == f"labelgen index: error: {tmp_path / 'md.jsonl'}: Is a directory\n"


def test_a_genuine_bug_still_raises(command):
    command(ZeroDivisionError("a bug"))
    with pytest.raises(ZeroDivisionError):
        cli.main(["inspect", "out"])


def _commands(parser) -> set[str]:
    import argparse

    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(action.choices)


def test_each_module_registers_the_words_it_is_listed_with():
    for words in cli.COMMAND_MODULES.values():
        for word in words:
            assert _commands(cli.build_parser(word)) == set(words)
    every = {word for words in cli.COMMAND_MODULES.values() for word in words}
    assert _commands(cli.build_parser()) == _commands(cli.build_parser("no-such-command")) == every


def test_a_command_imports_its_module_only(tmp_path):
    imports = "from labelgen.cli import build_parser; build_parser('run')"
    assert loaded_after(imports, ('numpy', 'cv2', 'h5py', 'numba', 'distributed', 'labelgen.taxonomy.cli',
                                  'labelgen.io.index_cli'), cwd=tmp_path) == []


def test_options_before_the_command_see_every_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "export-features" in capsys.readouterr().out


def test_at_exit_what_is_still_loaded_is_left_out_of_the_last_collection(tmp_path):
    import subprocess
    import sys

    # registered before main(): runs after main's handler
    code = ("import atexit, gc, os; atexit.register(lambda: os.write(1, str(gc.get_freeze_count() > 0).encode()))\n"
            "from labelgen.cli import main\n"
            "assert gc.get_freeze_count() == 0 and main(['inspect', 'no-such-out']) == main(['inspect', 'x']) == 2")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout == "True"


# which commands print a message of a module, of one function of it or of a module-level constant (module:name),
# that names no command itself; besides these, labelgen/io/KIND.py reaches `labelgen run` and `labelgen index
# KIND`, and labelgen/io/index_cli.py:KIND_HELP `labelgen index KIND` (see _reached_by)
MESSAGES_REACH = {
    "labelgen/structured.py": ("run", "train"),
    "labelgen/device.py": ("run", "train", "export-features", "eval pose", "eval homography"),
    "labelgen/engine/": ("run",),
    "labelgen/eval/": ("eval pose", "eval homography"),
    "labelgen/eval/pose.py": ("eval pose",),
    "labelgen/eval/reconstruction.py": ("eval reconstruction",),
    "labelgen/eval/localization.py": ("eval localization",),
    "labelgen/eval/localization_io.py": ("eval localization",),
    "labelgen/eval/localize.py": ("eval localization",),
    "labelgen/eval/colmap_models.py": ("eval reconstruction", "eval localization"),
    "labelgen/eval/colmap_db.py": ("eval reconstruction", "eval localization"),
    "labelgen/eval/reference_pairs.py": ("eval reconstruction", "eval localization"),
    "labelgen/eval/watch.py": ("eval watch",),
    "labelgen/eval/cli.py:run_watch": ("eval watch",),
    "labelgen/io/": ("run", "index"),
    "labelgen/io/scene_info.py": ("run", "index megadepth"),
    "labelgen/io/index_cli.py": ("index",),
    "labelgen/teachers/": ("run",),
    "labelgen/train/": ("train",),
    "labelgen/train/cli.py:run_train": ("train",),
    "labelgen/train/cli.py:run_export": ("export-features",),
    "labelgen/train/export.py": ("export-features",),
    "labelgen/train/image_sets.py": ("export-features",),
    "labelgen/eval/export_features.py": ("export-features",),
    "labelgen/eval/pose_validation.py": ("train",),
    "labelgen/eval/feature_writer.py": ("export-features",),
    "labelgen/train/export_model.py": ("export-model",),
}
FLAG = r"(?<![\w-])--[a-z][a-z0-9-]*"
# a program named in a message: its flags are checked against it (other programs' flags are not labelgen's)
PROGRAM = r"\b(?:labelgen [a-z-]+(?: [a-z]+)?|moge infer|dask worker|dask scheduler|colmap [a-z_]+|pip install|tensorboard|sbatch)"


def _message_strings(path):
    """(enclosing function or None, text) of every string literal of a module, f-strings with {} for their
    fields; argparse's own definitions, docstrings and single words (another program's arguments) left out."""
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped, found = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") in ("add_argument", "add_parser"):
            skipped.update(id(sub) for sub in ast.walk(node))
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef)) and ast.get_docstring(node):
            skipped.add(id(node.body[0].value))

    def visit(node, function):
        if id(node) in skipped:
            return
        if isinstance(node, ast.JoinedStr):
            text = "".join(part.value if isinstance(part, ast.Constant) else "{}" for part in node.values)
            found.append((function, text))
            return
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            found.append((function, node.value))
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef):
                visit(child, child.name)
            elif isinstance(node, ast.Module) and isinstance(child, ast.Assign) and len(child.targets) == 1:
                visit(child, getattr(child.targets[0], "id", None))   # a module-level constant, by its name
            else:
                visit(child, function)
    visit(tree, None)
    return [(function, text) for function, text in found if any(c.isspace() for c in text.strip())]


def _parsers():
    """'run', 'index megadepth', ... -> the option strings of that (sub)command's parser."""
    return {name: options for name, options, _ in _walk_parsers()}


def _needs_a_subcommand() -> set[str]:
    """Commands that do nothing alone (`labelgen index`): a message naming one speaks of its subcommands."""
    return {name for name, _, required in _walk_parsers() if required}


def _walk_parsers():
    import argparse

    def walk(parser, prefix):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for word, sub in action.choices.items():
                    required = any(isinstance(a, argparse._SubParsersAction) and a.required for a in sub._actions)
                    yield f"{prefix}{word}", {o for a in sub._actions for o in a.option_strings}, required
                    yield from walk(sub, f"{prefix}{word} ")
    return list(walk(cli.build_parser(), ""))


def _reached_by(module: str, function: str | None, parsers: dict):
    """The commands that print a message of `module` (in `function` or the module-level constant of that name)."""
    kind = module.removeprefix("labelgen/io/").removesuffix(".py")
    help_of = (function or "").removesuffix("_HELP").lower()
    if module == "labelgen/io/index_cli.py" and f"index {help_of}" in parsers:
        return (f"index {help_of}",)
    if f"{module}:{function}" in MESSAGES_REACH or module in MESSAGES_REACH:
        return MESSAGES_REACH.get(f"{module}:{function}") or MESSAGES_REACH[module]
    if module.startswith("labelgen/io/") and f"index {kind}" in parsers:
        return ("run", f"index {kind}")
    prefixes = sorted((k for k in MESSAGES_REACH if module.startswith(k)), key=len, reverse=True)
    return MESSAGES_REACH[prefixes[0]] if prefixes else None


def _flags_and_commands(text: str, parsers: dict):
    """(flag, the command a clause of text names before it, "other" for another program, or None)."""
    import re

    for clause in re.split(r"[;()`]|\.\s", text):
        named = None
        for match in re.finditer(f"{PROGRAM}|{FLAG}", clause):
            word = match.group()
            if word.startswith("--"):
                yield word, named
            elif word.startswith("labelgen "):
                command = word.removeprefix("labelgen ")
                command = command if command in parsers else command.rsplit(" ", 1)[0]
                named = command if command in parsers else None
            else:
                named = "other"


def test_every_flag_a_message_names_exists_for_the_command_that_prints_it():
    from pathlib import Path

    parsers, grouping = _parsers(), _needs_a_subcommand()
    package = Path(cli.__file__).parent
    wrong = []
    for path in sorted(package.rglob("*.py")):
        module = f"labelgen/{path.relative_to(package).as_posix()}"
        for function, text in _message_strings(path):
            for flag, named in _flags_and_commands(text, parsers):
                commands = (named,) if named else _reached_by(module, function, parsers)
                if commands is None:
                    wrong.append(f"{module}: {flag} in {text!r}: add the module to MESSAGES_REACH")
                    continue
                for command in [c for c in commands if c != "other"]:
                    subcommands = ([c for c in parsers if c.startswith(f"{command} ")] if command in grouping
                                   else [command])
                    wrong += [f"{module}: {flag} in {text!r}: `labelgen {c}` has no such flag"
                              for c in subcommands if flag not in parsers[c]]
    assert wrong == []


def test_the_flag_walk_finds_a_flag_the_command_lacks():
    parsers = _parsers()
    found = list(_flags_and_commands("pass --trust-pickle; labelgen index megadepth: --trust-pickle; run `moge "
                                     "infer --maps`; (labelgen index: --max-pixels)", parsers))
    assert found == [("--trust-pickle", None), ("--trust-pickle", "index megadepth"), ("--maps", "other"),
                     ("--max-pixels", "index")]
    assert "--trust-pickle" not in parsers["run"] and "--set" in parsers["run"]


@pytest.mark.parametrize("argv, said", [
    (["run", "demo.yaml", "--output", "out"], "unknown option(s): --output (did you mean --out?)"),
    (["index", "megadepth", "--rot", "r", "--out", "m.jsonl"], "unknown option(s): --rot (did you mean --root?)"),
])
def test_a_mistyped_required_option_is_named_beside_the_one_missing(capsys, argv, said):
    """`--output` for `--out` printed the usage and "required: --out" only, never saying --output is unknown."""
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "the following arguments are required" in last and last.endswith(said)


def test_an_abbreviated_option_is_not_called_unknown(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "demo.yaml", "--no-prog"])   # --no-progress, abbreviated; --out is missing
    assert "unknown option" not in capsys.readouterr().err
