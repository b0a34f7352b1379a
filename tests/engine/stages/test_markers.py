"""A shard's marker on disk: read as a records.Marker, written back byte for byte as labelgen has written it."""
import json
from dataclasses import replace
from pathlib import Path

import pytest

from labelgen.engine.records import Marker
from labelgen.engine.stages.labels import LabelStageConfig
from labelgen.engine.stages.markers import marker_path, read_marker, write_marker, written_marker
from labelgen.engine.stages.task import PackConfig, ShardTask

# markers labelgen 0.1.0 wrote before its records were typed (stages/pack.py's dicts): a shard labelled whole,
# and one merged from two parts, each with a sample whose depth file was damaged
DATA = Path(__file__).parent / "data"
WRITTEN = ("marker-whole.json", "marker-merged.json")


@pytest.mark.parametrize("name", WRITTEN)
def test_a_marker_written_before_reads_back_and_is_written_byte_for_byte(name, tmp_path):
    marker = read_marker(DATA / name)
    assert marker is not None and marker.parts == (2 if "merged" in name else 1) and not marker.resumed
    assert [failure.kind for failure in marker.labelled.failures] == ["unreadable_depth"]
    assert marker.labelled.retry is False and len(marker.labelled.samples) == 2
    (tmp_path / "shards").mkdir()
    write_marker(tmp_path, marker)
    assert marker_path(tmp_path, 0).read_bytes() == (DATA / name).read_bytes()


def test_absent_damaged_or_foreign_markers_are_none(tmp_path):
    assert read_marker(tmp_path / "absent.json") is None
    document = json.loads((DATA / WRITTEN[0]).read_text())
    (tmp_path / "m.json").write_text('{"shard": 0')   # cut short
    assert read_marker(tmp_path / "m.json") is None
    for foreign in ([], "a marker", {**document, "timings": None}, {**document, "failures": [{"kind": "x"}]},
                    {key: value for key, value in document.items() if key != "fingerprint"}):
        with pytest.raises(ValueError, match="not a shard marker"):
            Marker.from_json(foreign)
        (tmp_path / "m.json").write_text(json.dumps(foreign))
        assert read_marker(tmp_path / "m.json") is None, foreign


def _task(out, marker: Marker, **changes) -> ShardTask:
    records = tuple({"name": name} for name in marker.names)
    task = ShardTask(shard_no=0, records=records, root=str(out), out_dir=str(out), meta={},
                     fingerprint=marker.fingerprint, labels=LabelStageConfig(), pack=PackConfig())
    return replace(task, **changes)


def test_a_written_marker_must_match_the_task_and_its_file(tmp_path):
    marker = read_marker(DATA / WRITTEN[0])
    (tmp_path / "shards").mkdir()
    write_marker(tmp_path, marker)
    shard = tmp_path / marker.file
    shard.write_bytes(b"x" * marker.bytes)
    assert written_marker(_task(tmp_path, marker)) == marker
    assert written_marker(_task(tmp_path, marker, fingerprint="another plan")) is None
    assert written_marker(_task(tmp_path, marker, records=({"name": "someone else"},))) is None
    shard.write_bytes(b"x" * (marker.bytes - 1))
    assert written_marker(_task(tmp_path, marker)) is None
