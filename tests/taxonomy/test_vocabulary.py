import pytest

from labelgen.errors import InputError
from labelgen.taxonomy import read_vocabulary


def test_entries_keep_line_order_and_drop_id_prefixes(tmp_path):
    path = tmp_path / "v.txt"
    path.write_text("0:wall\n1:building, edifice\nsky\n\n\n")
    assert read_vocabulary(path) == ["wall", "building, edifice", "sky"]


@pytest.mark.parametrize("text, kind", [("wall\n\nsky\n", "bad_vocabulary"), ("\n\n", "bad_vocabulary"),
                                        (b"\xff\xfe\x00", "bad_vocabulary")])
def test_bad_vocabularies(tmp_path, text, kind):
    path = tmp_path / "v.txt"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(InputError) as err:
        read_vocabulary(path)
    assert err.value.kind == kind and err.value.path == str(path)


def test_missing_vocabulary(tmp_path):
    with pytest.raises(InputError) as err:
        read_vocabulary(tmp_path / "none.txt")
    assert err.value.kind == "missing_file"


def test_a_byte_order_mark_is_not_part_of_the_first_entry(tmp_path):
    path = tmp_path / "v.txt"
    path.write_bytes("\ufeffperson\r\nsky\r\n".encode())
    assert read_vocabulary(path) == ["person", "sky"]
