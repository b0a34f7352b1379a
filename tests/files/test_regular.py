"""regular_file: a path is opened only once it is known to be a regular file (or, asked for, a folder)."""
import socket

import pytest

from labelgen.errors import InputError
from labelgen.files.regular import regular_file

from ..faultdata import fifo


def refused(path, **kwargs) -> InputError:
    with pytest.raises(InputError) as err:
        regular_file(path, what="the image", missing_kind="missing_image", **kwargs)
    return err.value


def test_what_is_not_a_regular_file_is_refused_naming_what_it_is(tmp_path):
    (tmp_path / "a.jpg").write_bytes(b"x")
    assert regular_file(str(tmp_path / "a.jpg"), what="the image", missing_kind="m") == tmp_path / "a.jpg"
    fifo(tmp_path / "pipe.jpg")
    (tmp_path / "folder.jpg").mkdir()
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(tmp_path / "s.jpg"))
        for path, what in (("pipe.jpg", "a FIFO"), ("folder.jpg", "a folder"), ("s.jpg", "a socket")):
            error = refused(tmp_path / path)
            assert (error.kind, error.message) == ("not_a_file", f"the image is {what}, not a regular file")
    assert refused("/dev/null").message == "the image is a character device, not a regular file"
    assert refused(tmp_path / "a.jpg", folder=True).kind == "not_a_file"
    assert regular_file(tmp_path / "folder.jpg", what="d", missing_kind="m", folder=True).is_dir()


def test_a_missing_path_has_the_caller_s_kind_and_hint(tmp_path):
    error = refused(tmp_path / "gone.jpg", hint="index it again")
    assert (error.kind, error.message, error.hint) == ("missing_image", "the image not found", "index it again")
    (tmp_path / "file").write_bytes(b"x")
    assert refused(tmp_path / "file" / "below.jpg").kind == "not_a_file"   # ENOTDIR: cannot be reached
