"""The run's teachers are loaded at each worker's start (the WorkerSetup plugin), once per worker process, not
by the first shard task."""
import os
import sys
from collections import Counter

import yaml

from labelgen.cli import main
from labelgen.engine.worker_setup import LOAD_THREAD

PROBE = '''
import os, threading
import numpy as np

LOG = {log!r}


def note(event):
    with open(LOG, "a") as out:   # one short O_APPEND write per line: whole lines from every process
        out.write(f"{{event}} {{os.getpid()}} {{threading.current_thread().name}}\\n")


class Counting:
    """A user normals teacher noting each load and predict with its process and thread."""
    def __init__(self, config, checkpoint, device):
        note("load")

    def predict(self, images):
        note("predict")
        return [{{"normals": np.tile(np.float32([0, 0, -1]), (*image.shape[:2], 1))}} for image in images]
'''


def test_each_worker_process_loads_the_teacher_once_at_its_start_before_any_shard(demo_tree, tmp_path,
                                                                                 monkeypatch):
    root, manifest = demo_tree
    log = tmp_path / "probe.log"
    (tmp_path / "preload_probe_mod.py").write_text(PROBE.format(log=str(log)))
    monkeypatch.syspath_prepend(str(tmp_path))   # the workers get the parent's sys.path
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(yaml.safe_dump({
        "input": {"kind": "manifest"}, "output": {"shard_size": 1}, "keypoints": {"enabled": False},
        "teachers": {"normals": {"model": "preload_probe_mod:Counting", "batch_size": 1}},
        "engine": {"scheduler": "processes", "workers": 2}}))
    try:
        assert main(["run", str(recipe), "--root", str(root), "--manifest", str(manifest), "--out",
                     str(tmp_path / "out"), "--no-progress"]) == 0
    finally:
        sys.modules.pop("preload_probe_mod", None)
    events = [line.split() for line in log.read_text().splitlines()]
    loads = [(pid, thread) for event, pid, thread in events if event == "load"]
    predicts = [(pid, thread) for event, pid, thread in events if event == "predict"]
    assert len(predicts) == 6
    assert all(thread.startswith(LOAD_THREAD) for _, thread in loads), loads   # in the plugin, not in a task
    assert Counter(pid for pid, _ in loads) == Counter({pid: 1 for pid, _ in loads})   # once per process
    assert {pid for pid, _ in predicts} <= {pid for pid, _ in loads}
    assert str(os.getpid()) not in {pid for pid, _ in loads}   # the worker processes, not the main one
    for pid, _ in predicts:  # each process's load is before its first predict
        assert events.index(["load", pid, next(t for p, t in loads if p == pid)]) < events.index(
            next(e for e in events if e[0] == "predict" and e[1] == pid))
