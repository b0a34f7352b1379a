"""`labelgen eval watch RUN_DIR`: each checkpoint of a run evaluated once, verified by its checksum, best.pt by the
metric named, TensorBoard eval/* scalars, and a restart that evaluates nothing again."""
import json
import shutil

from labelgen.cli import main
from labelgen.eval.pose import PoseProtocol
from labelgen.eval.watch import Watcher
from labelgen.testing.train_batches import synthetic_batches
from labelgen.train.checkpoint import load_checkpoint
from labelgen.train.loop import train
from labelgen.train.model import GESS

from ..train.test_checkpoint import _flip_bytes_in_a_tensor
from ..train.test_loop import tiny_config


def _train(run, steps, resume=False):
    """A tiny run keeping a step-NNNNNNN.pt of every step."""
    config = tiny_config(steps, checkpoint_every=1, keep_last=10)
    train(GESS(config.model), synthetic_batches(1, 2, hw=(16, 16)), config, run, resume=resume, progress=False)


def _watch(run, pose_manifest, pose_scene, *extra):
    return main(["eval", "watch", str(run), "--pose", str(pose_manifest), "--root", str(pose_scene.root),
                 "--resize", "160", "--max-keypoints", "256", "--no-progress", *extra])


def _scalars(run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    return {tag: [e.step for e in events.Scalars(tag)] for tag in events.Tags()["scalars"] if tag.startswith("eval/")}


def test_every_checkpoint_is_evaluated_once_and_the_best_kept(tmp_path, pose_manifest, pose_scene, capsys):
    run = tmp_path / "run"
    _train(run, 3)
    assert _watch(run, pose_manifest, pose_scene) == 0  # stops by itself: step 3 is the config's last
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["evaluated_steps"] == [1, 2, 3]
    records = {step: json.loads((run / "eval" / f"step-{step:07d}" / "metrics.json").read_text())
               for step in (1, 2, 3)}
    for step, record in records.items():
        assert record["evaluated"] and set(record["metrics"]) == {"pose/auc@5", "pose/auc@10", "pose/auc@20"}
        results = json.loads((run / "eval" / f"step-{step:07d}" / "pose" / "results.json").read_text())
        assert results["auc@10"] == record["metrics"]["pose/auc@10"] and results["pairs"] == 5
        assert record["checkpoint_sha256"] == load_checkpoint(run / "checkpoints" / f"step-{step:07d}.pt")[
            "checksum"]["sha256"]
        assert not (run / "eval" / f"step-{step:07d}" / "pose" / "cache").exists()
        assert not (run / "eval" / f"step-{step:07d}" / f"step-{step:07d}.pt").exists()  # the copy: best or gone
    best = json.loads((run / "eval" / "best.json").read_text())
    top = max(records.values(), key=lambda r: (r["metrics"]["pose/auc@10"], -r["step"]))
    assert (best["step"], best["metric"], best["value"]) == (top["step"], "pose/auc@10", top["metrics"]["pose/auc@10"])
    assert load_checkpoint(run / "eval" / "best.pt")["step"] == best["step"]
    assert _scalars(run) == {f"eval/pose/auc@{t}": [1, 2, 3] for t in (5, 10, 20)}

    before = {step: (run / "eval" / f"step-{step:07d}" / "metrics.json").stat().st_mtime_ns for step in records}
    assert _watch(run, pose_manifest, pose_scene) == 0  # a restart evaluates nothing twice, and stops: step 3 is done
    assert "3 step(s) already evaluated" in capsys.readouterr().err
    assert before == {step: (run / "eval" / f"step-{step:07d}" / "metrics.json").stat().st_mtime_ns
                      for step in records}
    assert _scalars(run) == {f"eval/pose/auc@{t}": [1, 2, 3] for t in (5, 10, 20)}


def test_new_checkpoints_are_followed_and_damaged_or_partial_ones_never_evaluated(tmp_path, pose_manifest,
                                                                                  pose_scene, capsys):
    run = tmp_path / "run"
    _train(run, 1)
    protocol = PoseProtocol(pose_manifest, pose_scene.root, resize=160, progress=False)
    watcher = Watcher(run, [protocol], best="pose/auc@5",
                      extractor_options={"max_keypoints": 256, "nms": 4, "device": "cpu", "batch_size": 8})
    (run / "eval").mkdir()
    assert watcher.poll() == 1 and sorted(watcher.done) == [1]
    assert watcher.poll() == 0  # nothing new
    _train(run, 2, resume=True)  # training goes on: step 2 appears
    checkpoints = run / "checkpoints"
    shutil.move(_flip_bytes_in_a_tensor(checkpoints / "step-0000002.pt", tmp_path), checkpoints / "step-0000009.pt")
    (checkpoints / "step-0000010.pt").write_bytes((checkpoints / "step-0000002.pt").read_bytes()[:5000])
    capsys.readouterr()
    assert watcher.poll() == 1 and sorted(watcher.done) == [1, 2]
    err = capsys.readouterr().err
    assert "step-0000009.pt: checkpoint damaged" in err and "step-0000010.pt: cannot read checkpoint" in err
    assert not any((run / "eval").glob("step-000001*")) and not any((run / "eval").glob(".incoming-*"))
    assert watcher.poll() == 0 and capsys.readouterr().err == ""  # a damaged file is reported once


def test_bad_requests_are_one_line(tmp_path, pose_manifest, pose_scene, capsys):
    run = tmp_path / "run"
    run.mkdir()
    assert _watch(run, pose_manifest, pose_scene, "--best", "pose/auc@7") == 2
    assert "--best pose/auc@7: not a metric" in capsys.readouterr().err
    assert main(["eval", "watch", str(run)]) == 2
    assert "needs --pose MANIFEST and/or --homography ROOT" in capsys.readouterr().err
    assert _watch(tmp_path / "missing", pose_manifest, pose_scene) == 2
    assert "no such training run directory" in capsys.readouterr().err


def test_a_missing_manifest_fails_before_any_checkpoint(tmp_path, pose_scene, capsys):
    run = tmp_path / "run"
    run.mkdir()
    assert main(["eval", "watch", str(run), "--pose", str(tmp_path / "none.jsonl"), "--root",
                 str(pose_scene.root), "--once"]) == 2
    assert "none.jsonl" in capsys.readouterr().err
