"""FOLDER/.lock: one labelgen command at a time writes into a folder; a folder that is a file is refused."""
import os

import pytest

from labelgen.errors import ConfigError, OutputError
from labelgen.files.lock import LOCK_FILE, exclusive


def test_a_second_holder_is_refused_naming_the_first_until_it_lets_go(tmp_path):
    out = tmp_path / "out"
    with exclusive(out, command="labelgen eval", option="--out"):
        assert (out / LOCK_FILE).read_text() == f"labelgen eval (pid {os.getpid()})\n"
        with pytest.raises(ConfigError) as err, exclusive(out, command="labelgen train", option="--run-dir"):
            pass
        assert err.value.message == f"another labelgen eval (pid {os.getpid()}) is writing into this folder"
        assert err.value.hint == "wait for it to finish, or choose another --run-dir"
    with exclusive(out, command="labelgen train"):
        assert (out / LOCK_FILE).read_text().startswith("labelgen train (pid ")


def test_an_unwritable_lock_is_an_output_error(tmp_path):
    (tmp_path / "out" / ".lock").mkdir(parents=True)
    with pytest.raises(OutputError, match="creating it and its lock file"), exclusive(tmp_path / "out"):
        pass


def test_an_output_folder_that_is_a_file_says_so(tmp_path):
    """It said `cannot write the output folder while creating it and its lock file: File exists`."""
    (tmp_path / "out").write_text("a file, not a folder")
    with pytest.raises(OutputError) as err, exclusive(tmp_path / "out", option="--run-dir"):
        pass
    assert err.value.kind == "output_not_a_folder" and err.value.path == str(tmp_path / "out")
    assert err.value.message == "the output folder is a file, not a folder" and "give --run-dir a folder" in err.value.hint
    with pytest.raises(OutputError, match=f"lies under {tmp_path / 'out'}, which is a file"), \
            exclusive(tmp_path / "out" / "sub"):
        pass
