"""OSErrors met while writing into a folder become one OutputError whose kind says what to do."""
import errno
import os

import pytest

from labelgen.errors import OutputError
from labelgen.files.writing import output_error, writing_into


@pytest.mark.parametrize("code, kind", [(errno.EROFS, "output_not_writable"), (errno.EACCES, "output_not_writable"),
                                        (errno.EDQUOT, "disk_full"), (errno.EIO, "output_error")])
def test_os_errors_become_output_errors_naming_the_file(tmp_path, code, kind):
    with pytest.raises(OutputError) as err, writing_into(tmp_path, "testing"):
        raise OSError(code, os.strerror(code), str(tmp_path / "run.log"))
    assert err.value.kind == kind and err.value.path == str(tmp_path / "run.log")
    assert output_error(OSError(code, "x"), tmp_path, "testing").path == str(tmp_path)  # no file name: the folder


def test_the_hints_name_the_command_s_option_and_how_it_continues(tmp_path):
    full = output_error(OSError(errno.ENOSPC, "No space left on device"), tmp_path, "saving", option="--run-dir",
                        rerun="rerun with --resume", what="the run directory")
    assert full.message == "cannot write the run directory while saving: No space left on device"
    assert full.hint == f"free space on the disk holding {tmp_path}, then rerun with --resume"
    assert "choose another --run-dir" in output_error(OSError(errno.EPERM, "x"), tmp_path, "s", "--run-dir").hint
