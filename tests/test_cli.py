import errno

import pytest

from labelgen import cli
from labelgen.errors import InputError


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
    import subprocess
    import sys

    code = ("import sys; from labelgen.cli import build_parser; build_parser('run'); "
            "print(sorted(m for m in ('numpy', 'cv2', 'h5py', 'numba', 'distributed', 'labelgen.taxonomy.cli', "
            "'labelgen.io.index_cli') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == "[]"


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
