from labelgen.engine.records import Labelled, Marker
from labelgen.engine.stages.finalize import build_report, misplaced_shards


def marker(shard, size, names=("a",)):
    return Marker(shard=shard, file=f"shards/shard-{shard:05d}.h5", sha256="", bytes=size, names=tuple(names),
                  fingerprint="", labelled=Labelled(samples=tuple(names), stability_counts=(0,) * 20), parts=1,
                  semantic_pixels=None, device="cpu", resumed=True)


def test_shards_not_where_the_index_would_say_are_errors(tmp_path):
    (tmp_path / "shards").mkdir()
    (tmp_path / "shards" / "shard-00000.h5").write_bytes(b"12345")
    (tmp_path / "shards" / "shard-00001.h5").write_bytes(b"123")
    errors = misplaced_shards(tmp_path, [marker(0, 5), marker(1, 5), marker(2, 5)])
    assert [(e.shard, e.kind) for e in errors] == [(1, "shard_missing"), (2, "shard_missing")]
    assert "3 bytes, not 5" in errors[0].message and "absent" in errors[1].message


def test_samples_left_out_at_indexing_count_in_the_totals():
    problems = [{"name": "c", "kind": "missing_depth"}, {"name": None, "kind": "bad_pair"}]
    report = build_report([marker(0, 5, ("a", "b"))], problems, samples_total=2, timings={},
                          meta={"config": {}, "spec": {}}, scheduler="threads", shard_errors=[])
    assert (report["samples_total"], report["samples_written"], report["samples_failed"],
            report["samples_left_out"]) == (3, 2, 1, 1)
