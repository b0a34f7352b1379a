import pytest

from labelgen.errors import ConfigError, InputError
from labelgen.io.jsonfile import parse_json, read_json

from ..faultdata import deep_json, fifo


@pytest.mark.parametrize("text, words", [
    (deep_json(200_000), "nested too deeply"),
    ("{not json", "not valid JSON"),
    ("1" * 5000, "not valid JSON"),   # more digits than Python converts to int
])
def test_unparsable_json_is_a_typed_error_naming_the_file(tmp_path, text, words):
    path = tmp_path / "cameras.json"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_json(path, what="cameras.json", kind="bad_cameras", missing_kind="missing")
    assert err.value.kind == "bad_cameras" and words in err.value.message and err.value.path == str(path)


def test_where_error_class_and_file_problems(tmp_path):
    with pytest.raises(ConfigError, match="line 3: not valid JSON"):
        parse_json("[", path="m.jsonl", kind="bad", where="line 3", error=ConfigError)
    assert parse_json('{"a": [1, 2]}', path="x", kind="bad") == {"a": [1, 2]}
    (tmp_path / "latin1.json").write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(InputError, match="cannot read"):
        read_json(tmp_path / "latin1.json", what="x.json", kind="bad", missing_kind="missing")
    fifo(tmp_path / "pipe.json")
    for name, kind in (("pipe.json", "not_a_file"), ("none.json", "missing")):
        with pytest.raises(InputError) as err:
            read_json(tmp_path / name, what=name, kind="bad", missing_kind="missing")
        assert err.value.kind == kind
