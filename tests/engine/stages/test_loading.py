"""label_into: a batch's teachers run while the next batch is read, and the samples come out in order."""
import threading

from labelgen.engine.stages import loading
from labelgen.engine.stages.pack import pack_shard

from ..test_pack import _task

WAIT_S = 2   # far longer than reading one tiny batch; reached only when the read waits for the forward


def test_the_next_batch_is_read_while_the_teachers_run_on_this_one(demo_tree, tmp_path, monkeypatch):
    root, manifest = demo_tree
    task = _task(manifest, root, tmp_path)          # 3 samples in batches of 2: two batches
    read, teach = loading._read_batch, loading._teach_batch
    second_read, seen = threading.Event(), []

    def reading(lines, *args):
        if lines[0] is not task.records[0]:
            second_read.set()
        return read(lines, *args)

    def teaching(future, *args):
        raws = future.result()[0]
        if raws[0].name == task.records[0]["name"]:  # the first batch's "forward" waits for the second read
            seen.append(second_read.wait(WAIT_S))
        return teach(future, *args)

    monkeypatch.setattr(loading, "_read_batch", reading)
    monkeypatch.setattr(loading, "_teach_batch", teaching)
    marker = pack_shard(task)
    assert seen == [True]
    assert list(marker.labelled.samples) == [record["name"] for record in task.records]
