import pytest

from labelgen.errors import InputError
from labelgen.taxonomy.tables import read_keywords, read_table


def write(tmp_path, text, name="t.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_read_table_parses_names_synonyms_and_classes(tmp_path):
    table = read_table(write(tmp_path, "name,synonyms,category\nkiosk,stall|booth,stable\nkite,,2\n"))
    assert table.label == "user:t.csv"
    assert [(e.name, e.synonyms, e.category) for e in table.entries] == \
        [("kiosk", ("stall", "booth"), 1), ("kite", (), 2)]


@pytest.mark.parametrize("text, needle", [
    ("label,category\nsky,0\n", "lacks"),
    ("name,synonyms\nsky,\n", "category"),
    ("name,category\nsky,9\n", "line 2"),
    ("name,category\nsky,blue\n", "is not 0-3"),
    ("name,category,category_name\nsky,0,stable\n", "disagree"),
    ("name,category\n,1\n", "empty name"),
    ("name,category\nsky,\n", "no category"),
])
def test_bad_tables_raise_input_error_naming_the_file(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(InputError, match=needle) as err:
        read_table(path)
    assert err.value.path == str(path) and err.value.kind == "taxonomy_table"


def test_missing_table(tmp_path):
    with pytest.raises(InputError) as err:
        read_table(tmp_path / "nope.csv")
    assert err.value.kind == "missing_file"


def test_keywords(tmp_path):
    assert read_keywords(write(tmp_path, "keyword,category_name\nShrub,short_term\n")) == {"shrub": 3}
    with pytest.raises(InputError, match="one word"):
        read_keywords(write(tmp_path, "keyword,category\nshrub land,3\n"))


def test_a_table_saved_by_excel_with_a_byte_order_mark(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes("\ufeffname,category\r\nkiosk,stable\r\n".encode())
    assert [(e.name, e.category) for e in read_table(path).entries] == [("kiosk", 1)]
