import json
import os
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import labelgen
from labelgen.cli import main
from labelgen.engine import run as run_module
from labelgen.engine.run import parts_per_shard, run
from labelgen.engine.run_recipe import load_run_config
from labelgen.engine.stages.pack import part_records
from labelgen.errors import ConfigError
from labelgen.shards.verify import verify_dataset

from .conftest import FAST


def config(manifest, root, *extra, scheduler="threads", workers=1):
    return load_run_config(None, [f"input.manifest={manifest}", f"input.root={root}", "input.kind=manifest",
                                  f"engine.scheduler={scheduler}", f"engine.workers={workers}", *FAST, *extra])


def arrays(out):
    ds = labelgen.open_dataset(out)
    return {name: ds[name] for name in ds.names}


def assert_same_dataset(a, b):
    assert list(a) == list(b)
    for name in a:
        for key, value in a[name].items():  # bit for bit, keypoint scores included
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, b[name][key], err_msg=f"{name} {key}")
            else:
                assert value == b[name][key]


def test_run_writes_a_verified_dataset_and_resumes(demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    result = run(config(manifest, root), out, progress=False)
    assert result.complete and result.report["samples_written"] == 6 and result.report["num_shards"] == 3
    assert verify_dataset(out) == []
    index = json.loads((out / "index.json").read_text())
    assert index["num_samples"] == 6 and index["num_pairs"] > 0 and index["taxonomy_hash"]
    assert len(labelgen.open_dataset(out).pairs) == index["num_pairs"]
    assert index["config"]["output"]["shard_size"] == 2 and index["spec"]["eps"] == 0.2
    first = arrays(out)
    sample = next(iter(first.values()))
    assert sample["keypoints"].shape[1] == 2 and (sample["semantic"] != 255).any()
    before = {p.name: p.stat().st_mtime_ns for p in (out / "shards").glob("*.h5")}
    again = run(config(manifest, root), out, progress=False)
    assert again.complete
    assert {p.name: p.stat().st_mtime_ns for p in (out / "shards").glob("*.h5")} == before  # skipped
    assert_same_dataset(first, arrays(out))


def test_different_config_refuses_unless_overwrite(demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    run(config(manifest, root, "engine.limit=2"), out, progress=False)
    with pytest.raises(ConfigError, match="different configuration"):
        run(config(manifest, root, "engine.limit=2", "spec.eps=0.3"), out, progress=False)
    result = run(config(manifest, root, "engine.limit=2", "spec.eps=0.3"), out, overwrite=True, progress=False)
    assert result.complete and labelgen.open_dataset(out).spec.eps == 0.3


def test_bad_files_inside_a_run_are_recorded_and_the_rest_completes(demo_copy, tmp_path):
    root, manifest = demo_copy
    records = [json.loads(line) for line in manifest.read_text().splitlines()]
    depth = root / records[0]["depth"]
    depth.write_bytes(depth.read_bytes()[:600])           # truncated h5
    image = root / records[3]["image"]
    image.write_bytes(image.read_bytes()[: len(image.read_bytes()) // 2])   # truncated jpg
    out = tmp_path / "out"
    result = run(config(manifest, root), out, progress=False)
    failures = {f["name"]: f for f in result.report["failures"]}
    assert set(failures) == {records[0]["name"], records[3]["name"]}
    assert failures[records[0]["name"]]["kind"] == "truncated_h5"
    assert failures[records[3]["name"]]["kind"] == "unreadable_image"
    assert str(depth) in failures[records[0]["name"]]["path"]
    assert result.complete and result.report["samples_written"] == 4
    assert verify_dataset(out) == []


def test_distributed_local_cluster_gives_the_same_arrays(demo_tree, tmp_path):
    from distributed import LocalCluster

    root, manifest = demo_tree
    run(config(manifest, root), tmp_path / "threads", progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"}) as cluster:
        result = run(config(manifest, root, scheduler=cluster.scheduler_address), tmp_path / "tcp", progress=False)
    assert result.complete
    assert_same_dataset(arrays(tmp_path / "threads"), arrays(tmp_path / "tcp"))


def test_kill_9_mid_run_then_rerun_equals_uninterrupted(demo_tree, tmp_path):
    root, manifest = demo_tree
    args = ["run", "pipelines/demo.yaml", "--manifest", str(manifest), "--root", str(root), "--scheduler",
            "processes", "--workers", "1", "--no-progress",
            "--set", "output.shard_size=1", "--set", "keypoints.num_homographies=2"]
    baseline = tmp_path / "baseline"
    assert main(args + ["--out", str(baseline)]) == 0
    killed = tmp_path / "killed"
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    proc = subprocess.Popen([sys.executable, "-m", "labelgen.cli", *args, "--out", str(killed)], cwd=repo,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((killed / "shards").glob("*.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list((killed / "shards").glob("*.json")))
    assert 2 <= done_before < 6 and not (killed / "index.json").exists()
    assert main(args + ["--out", str(killed)]) == 0
    assert verify_dataset(killed) == []
    assert not list((killed / "shards").glob("*.tmp-*"))
    assert_same_dataset(arrays(baseline), arrays(killed))


def test_unknown_config_key_lists_valid_keys(demo_tree):
    root, manifest = demo_tree
    with pytest.raises(ConfigError, match="valid keys of output: long_side"):
        config(manifest, root, "output.longside=3")


def test_cuda_device_without_gpu_is_a_clear_error(demo_tree, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    root, manifest = demo_tree
    with pytest.raises(ConfigError, match="no CUDA GPU"):
        run(config(manifest, root, "engine.device=cuda"), tmp_path / "out", progress=False)


def test_stored_grid_is_scaled_with_K(demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    run(config(manifest, root, "output.long_side=40", "engine.limit=1"), out, progress=False)
    sample = labelgen.read_sample(out, 0)
    native = json.loads(manifest.read_text().splitlines()[0])
    assert sample["depth"].shape == (30, 40)
    fx, _, cx = native["K"][0]
    np.testing.assert_allclose(sample["K"][0], [fx * 0.5, 0.0, (cx + 0.5) * 0.5 - 0.5])  # spec v2 pixel centres
    with h5py.File(out / "shards/shard-00000.h5") as handle:
        assert list(handle["samples/00000"].attrs["native_hw"]) == [60, 80]


def test_killed_workers_cost_only_a_retry(tmp_path):
    import threading

    import psutil

    from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
    from labelgen.io.megadepth import index_megadepth

    root = tmp_path / "data"
    make_demo_dataset(root, n_scenes=1, n_images=6, size=(240, 320))
    index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True).write(root / "m.jsonl")
    out = tmp_path / "out"
    killed = []

    def kill_workers_once_a_shard_is_done():
        deadline = time.time() + 120
        while time.time() < deadline and not list((out / "shards").glob("*.json")):
            time.sleep(0.01)
        for child in psutil.Process().children(recursive=True):
            # worker processes: forked by multiprocessing's fork server, or spawned (the way dask restarts them)
            forked = "forkserver" in " ".join(child.parent().cmdline())
            if forked or "spawn_main" in " ".join(child.cmdline()):
                child.kill()
                killed.append(child.pid)

    killer = threading.Thread(target=kill_workers_once_a_shard_is_done)
    killer.start()
    result = run(config(root / "m.jsonl", root, "output.shard_size=1", "keypoints.num_homographies=16",
                        "engine.retries=3", scheduler="processes", workers=2), out, progress=False)
    killer.join()
    assert killed, "no worker process was found to kill"
    assert result.complete and result.report["samples_written"] == 6
    assert verify_dataset(out) == []


def test_rerun_with_the_runs_own_manifest_keeps_it(demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    run(config(manifest, root, "engine.limit=2"), out, progress=False)
    own = out / "manifest.jsonl"
    own.write_text(manifest.read_text())
    result = run(config(own, root, "engine.limit=2"), out, progress=False)  # resumes: root/manifest not hashed
    assert result.report["samples_resumed"] == 2 and result.report["samples_per_s"] == 0.0
    again = run(config(own, root, "engine.limit=2"), out, overwrite=True, progress=False)
    assert own.is_file() and again.complete and again.report["samples_written"] == 2


def test_second_run_into_the_same_folder_is_refused(demo_tree, tmp_path):
    import fcntl

    root, manifest = demo_tree
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ConfigError, match="another labelgen command"):  # a holder that named nothing
            run(config(manifest, root), out, progress=False)


def test_internal_errors_are_recorded_and_redone_by_a_rerun(demo_tree, tmp_path, monkeypatch):
    from labelgen.engine.stages import loading

    root, manifest = demo_tree
    out = tmp_path / "out"
    real = loading.label_samples
    monkeypatch.setattr(loading, "label_samples", lambda raws, cfg: (_ for _ in ()).throw(MemoryError("boom")))
    first = run(config(manifest, root, "engine.limit=2"), out, progress=False)
    assert {f["kind"] for f in first.report["failures"]} == {"internal_error"}
    monkeypatch.setattr(loading, "label_samples", real)
    second = run(config(manifest, root, "engine.limit=2"), out, progress=False)
    assert second.report["samples_written"] == 2 and not second.report["failures"]


def test_run_exits_nonzero_when_nothing_could_be_labelled(demo_copy, tmp_path):
    root, manifest = demo_copy
    first = json.loads(manifest.read_text().splitlines()[0])
    (root / first["image"]).write_bytes(b"not a jpeg")
    args = ["run", "pipelines/demo.yaml", "--manifest", str(manifest), "--root", str(root), "--out",
            str(tmp_path / "out"), "--scheduler", "threads", "--workers", "1", "--limit", "1", "--no-progress"]
    assert main(args) == 1


def test_a_version_1_output_is_refused_for_resume_saying_why(demo_tree, tmp_path):
    root, manifest = demo_tree
    out = tmp_path / "out"
    run(config(manifest, root, "engine.limit=1"), out, progress=False)
    recorded = json.loads((out / "run.json").read_text())
    recorded["config"]["spec"]["version"] = 1
    (out / "run.json").write_text(json.dumps(recorded))
    with pytest.raises(ConfigError, match="label spec version 1") as err:
        run(config(manifest, root, "engine.limit=1"), out, progress=False)
    assert err.value.kind == "spec_version" and "--overwrite" in err.value.hint
    run(config(manifest, root, "engine.limit=1"), out, overwrite=True, progress=False)
    assert labelgen.open_dataset(out).index["spec_version"] == 2


def test_few_shards_are_labelled_in_parts_and_equal_whole_shards(demo_tree, tmp_path, monkeypatch):
    root, manifest = demo_tree
    two_shards = ("output.shard_size=3", "engine.batch_size=1")
    split = run(config(manifest, root, *two_shards, workers=2), tmp_path / "split", progress=False)
    monkeypatch.setattr(run_module, "TASKS_PER_SLOT", 0)  # one task per shard
    whole = run(config(manifest, root, *two_shards, workers=2), tmp_path / "whole", progress=False)
    markers = [json.loads((tmp_path / "split" / f"shards/shard-0000{k}.json").read_text()) for k in range(2)]
    assert [m["parts"] for m in markers] == [2, 2]
    assert json.loads((tmp_path / "whole/shards/shard-00000.json").read_text())["parts"] == 1
    assert split.complete and verify_dataset(tmp_path / "split") == []
    assert not list((tmp_path / "split/shards").glob("*part*"))   # part files are gone after the merge
    assert_same_dataset(arrays(tmp_path / "whole"), arrays(tmp_path / "split"))
    for key in ("samples_written", "class_pixels", "stability_histogram", "unmapped"):
        assert split.report[key] == whole.report[key]
    again = run(config(manifest, root, *two_shards, workers=2), tmp_path / "split", progress=False)
    assert again.report["samples_resumed"] == 6  # split shards resume like whole ones


def test_parts_cover_a_shard_in_order_and_only_when_shards_are_few():
    records = tuple(range(10))
    for count in (1, 3, 4, 10):
        parts = [part_records(records, k, count) for k in range(count)]
        assert sum(parts, ()) == records and max(map(len, parts)) - min(map(len, parts)) <= 1
    assert parts_per_shard(n_shards=8, slots=4, shard_len=64) == 1
    assert parts_per_shard(n_shards=1, slots=2, shard_len=64) == 4
    assert parts_per_shard(n_shards=1, slots=2, shard_len=3) == 3          # never an empty part
    assert parts_per_shard(n_shards=1, slots=2, shard_len=16, min_part=8) == 2   # whole GPU batches


def test_first_line_and_one_samples_per_s_in_bar_summary_and_report(demo_tree, tmp_path, capsys):
    root, manifest = demo_tree
    out = tmp_path / "out"
    args = ["run", "pipelines/demo.yaml", "--manifest", str(manifest), "--root", str(root), "--out", str(out),
            "--scheduler", "threads", "--workers", "2", "--device", "cpu", "--set", "keypoints.num_homographies=2",
            "--shard-size", "2"]
    assert main(args) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0] == f"labelgen run: starting 6 samples in 3 shard(s) on 2 workers (threads), device cpu -> {out}"
    rate = re.search(r", ([0-9.]+) samples/s over ([0-9.]+) s of labelling", lines[-1])
    report = json.loads((out / "report.json").read_text())
    timings = report["timings"]
    assert report["samples_per_s"] == report["samples_written"] / timings["labelling_s"]
    assert rate.groups() == (f"{report['samples_per_s']:.2f}", f"{timings['labelling_s']:.2f}")
    assert f"{rate[1]} samples/s" in (out / "report.html").read_text()
    last_bar = captured.err.replace("\r", "\n").strip().splitlines()[-1]
    assert "6/6 " in last_bar and last_bar.endswith(f"{rate[1]} samples/s]")
    for start_up in ("index_s", "start_up_s"):   # shown apart from the labelling time
        assert timings[start_up] > 0 and timings[start_up] + timings["labelling_s"] <= timings["wall_s"]
