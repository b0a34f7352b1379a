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
