"""pack_shard: one shard end to end (load, label, write, marker), resumable, recording failed samples."""
import json

import numpy as np

import labelgen
from labelgen.engine.stages.labels import LabelStageConfig
from labelgen.engine.stages.markers import completed_marker, marker_path
from labelgen.engine.stages.pack import pack_part, pack_shard
from labelgen.engine.stages.task import PackConfig, ShardTask
from labelgen.ops.keypoints import KeypointConfig
from labelgen.shards.index import dataset_meta, write_index
from labelgen.spec import LabelSpec


def _task(manifest, root, out, fingerprint="f0") -> ShardTask:
    records = tuple(json.loads(line) for line in manifest.read_text().splitlines()[:3])
    labels = LabelStageConfig(long_side=64, keypoints=KeypointConfig(num_homographies=2), batch_size=2)
    return ShardTask(shard_no=0, records=records, root=str(root), out_dir=str(out),
                     meta=dataset_meta(LabelSpec(), {}, "tax"), fingerprint=fingerprint, labels=labels,
                     pack=PackConfig())


def test_a_shard_is_written_with_its_marker_and_read_back(demo_tree, tmp_path):
    root, manifest = demo_tree
    task = _task(manifest, root, tmp_path)
    marker = pack_shard(task)
    labelled = marker.labelled
    assert marker.resumed is False and list(labelled.samples) == [r["name"] for r in task.records]
    assert list(labelled.failures) == [] and labelled.retry is False and marker.semantic_pixels > 0
    assert sum(labelled.class_pixels.values()) == 3 * 48 * 64
    assert set(labelled.timings.to_json()) == {"load_s", "teacher_s", "label_s", "write_s"} and labelled.teachers == {}
    assert json.loads(marker_path(tmp_path, 0).read_text())["sha256"] == marker.sha256
    write_index(tmp_path, [marker.index_entry()], [], task.meta)
    sample = labelgen.read_sample(tmp_path, 0)
    assert sample["depth"].shape == (48, 64) and len(sample["keypoints"]) > 0


def test_a_complete_shard_is_resumed_and_a_changed_one_redone(demo_tree, tmp_path):
    root, manifest = demo_tree
    task = _task(manifest, root, tmp_path)
    first = pack_shard(task)
    assert completed_marker(task).sha256 == first.sha256
    assert pack_shard(task).resumed is True
    assert completed_marker(_task(manifest, root, tmp_path, fingerprint="other")) is None
    (tmp_path / first.file).write_bytes(b"truncated")
    assert completed_marker(task) is None and pack_shard(task).resumed is False


def test_a_bad_sample_is_recorded_and_the_shard_completes(demo_copy, tmp_path):
    root, manifest = demo_copy
    task = _task(manifest, root, tmp_path)
    (root / task.records[1]["depth"]).write_bytes(b"\x89HDF\r\n\x1a\n broken")
    marker = pack_shard(task)
    labelled = marker.labelled
    assert [f.name for f in labelled.failures] == [task.records[1]["name"]]
    assert labelled.failures[0].kind != "internal_error" and not labelled.retry
    assert len(labelled.samples) == 2
    assert np.isfinite(labelled.stability_counts).all()


def test_a_task_of_a_run_that_no_longer_owns_the_folder_writes_nothing(demo_tree, tmp_path):
    # the result is final: an ended run's orphaned task is dropped, a live run stops with it (never a retry)
    from dataclasses import replace

    from labelgen.engine.ownership import temp_files
    from labelgen.output_layout import OWNER_FILE, RUN_FILE

    root, manifest = demo_tree
    (tmp_path / RUN_FILE).write_text("{}")
    (tmp_path / OWNER_FILE).write_text("run-b")
    for result in (pack_shard(replace(_task(manifest, root, tmp_path), run_id="run-a")),
                   pack_part(replace(_task(manifest, root, tmp_path), run_id="run-a"), 0, 2)):
        assert result.kind == "superseded" and "run-b" in result.message
    assert completed_marker(_task(manifest, root, tmp_path)) is None and temp_files(tmp_path) == []
    assert sorted(p.name for p in tmp_path.rglob("*.h5")) == []


def test_a_part_finished_after_its_run_ended_removes_its_own_file(demo_tree, tmp_path, monkeypatch):
    # the run ends (its owner file goes, then its sweep of temp files) while the part's file is being written:
    # the detached part is not left behind for nobody to merge or remove
    from dataclasses import replace

    from labelgen.engine.ownership import temp_files
    from labelgen.output_layout import OWNER_FILE, RUN_FILE
    from labelgen.shards.writer import ShardWriter

    root, manifest = demo_tree
    (tmp_path / RUN_FILE).write_text("{}")
    (tmp_path / OWNER_FILE).write_text("run-a")
    detach = ShardWriter.detach

    def detach_while_the_run_ends(writer):
        path = detach(writer)
        (tmp_path / OWNER_FILE).unlink()
        return path
    monkeypatch.setattr(ShardWriter, "detach", detach_while_the_run_ends)
    result = pack_part(replace(_task(manifest, root, tmp_path), run_id="run-a"), 0, 2)
    assert result.kind == "superseded"
    assert temp_files(tmp_path) == [] and list(tmp_path.rglob("*.h5*")) == []
