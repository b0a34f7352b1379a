import pytest

from labelgen.eval.atomic import write_atomic


def test_the_file_is_replaced_whole_and_a_failed_write_leaves_the_old_one(tmp_path):
    target = tmp_path / "results.json"
    write_atomic(target, lambda handle: handle.write(b"old"))

    def fails(handle):
        handle.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(target, fails)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["results.json"]
    write_atomic(target, lambda handle: handle.write(b"new"))
    assert target.read_bytes() == b"new"
