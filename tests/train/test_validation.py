"""Validation while training: held-out losses, pose AUC through `labelgen eval pose`'s protocol, best.pt,
and the TensorBoard event files read back."""
import json

import pytest

import labelgen
from labelgen.cli import main
from labelgen.io.megadepth import index_megadepth
from labelgen.testing.eval_scenes import make_pose_scene
from labelgen.train.log import RowLog

from .test_cli import TINY, FakeOutput

pytest.importorskip("tensorboard", reason="the `train` extra (tensorboard) is not installed")


@pytest.fixture
def pose_manifest(tmp_path):
    scene = make_pose_scene(tmp_path / "pose", hw=(96, 128), n_views=3)
    result = index_megadepth(scene.root, scene_info=scene.scene_info, trust_pickle=True, require_depth=False)
    path = tmp_path / "md.jsonl"
    result.write(path)
    return path, scene.root


def _event_tags(tb_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tb_dir), size_guidance={"scalars": 0, "images": 0})
    events.Reload()
    return events


def test_validation_tensorboard_and_best_checkpoint(tmp_path, monkeypatch, pose_manifest, capsys):
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    manifest, root = pose_manifest
    run = tmp_path / "run"
    args = ["train", "--data", str(tmp_path / "out"), "--run-dir", str(run), "--steps", "3", *TINY,
            "--set", "train.val_every=2", "--set", "train.log_every=2", "--set", f"train.val.data={tmp_path / 'held'}",
            "--set", "train.val.batches=1", "--set", f"train.val.manifest={manifest}",
            "--set", f"train.val.root={root}", "--set", "train.val.resize=null", "--set", "train.val.max_keypoints=256"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "best checkpoint:" in out and "validation log:" in out and "TensorBoard logs:" in out
    rows = RowLog(run, "val").read()
    assert [row["step"] for row in rows] == [2, 3]  # every val_every steps and at the end
    for row in rows:
        assert set(row) >= {"loss/det", "loss/des", "loss/total", "pose/auc@5", "pose/auc@10", "pose/auc@20"}
        assert 0 <= row["pose/auc@5"] <= row["pose/auc@10"] <= row["pose/auc@20"] <= 100
    assert (run / "checkpoints" / "best.pt").is_file()

    events = _event_tags(run / "tb")
    scalars = set(events.Tags()["scalars"])
    assert scalars >= {"train/loss/total", "train/loss/det", "train/loss/sta", "train/lr", "train/grad_norm",
                       "train/samples_per_s", "val/loss/total", "val/pose/auc@10"}
    assert [e.step for e in events.Scalars("train/loss/total")] == [1, 2, 3]
    assert [e.step for e in events.Scalars("val/pose/auc@10")] == [2, 3]
    assert events.Scalars("val/pose/auc@10")[-1].value == pytest.approx(rows[-1]["pose/auc@10"])
    assert "val/maps" in events.Tags()["images"]
    image = events.Images("val/maps")[-1]
    assert (image.width, image.height) == (5 * 16, 16)  # image | reliability pred, label | stability pred, label

    # the validation AUC is `labelgen eval pose` on the same weights
    assert main(["eval", "pose", "--manifest", str(manifest), "--root", str(root), "--extractor",
                 str(run / "checkpoints" / "last.pt"), "--max-keypoints", "256", "--device", "cpu",
                 "--out", str(tmp_path / "eval"), "--no-progress"]) in (0, 1)
    result = json.loads((tmp_path / "eval" / "results.json").read_text())
    evaluated = next(iter(result["results"].values())) if "results" in result else result
    assert evaluated["auc@10"] == pytest.approx(rows[-1]["pose/auc@10"])


def test_best_by_loss_without_a_manifest(tmp_path, monkeypatch):
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    run = tmp_path / "run"
    assert main(["train", "--data", str(tmp_path / "out"), "--run-dir", str(run), "--steps", "2", *TINY,
                 "--set", "train.val_every=1", "--set", f"train.val.data={tmp_path / 'held'}",
                 "--set", "train.val.best=loss", "--set", "train.tensorboard=false"]) == 0
    rows = RowLog(run, "val").read()
    assert [row["step"] for row in rows] == [1, 2] and not any(k.startswith("pose/") for k in rows[0])
    assert (run / "checkpoints" / "best.pt").is_file() and not (run / "tb").exists()


def _pose_args(tmp_path, manifest, root, *more):
    return ["train", "--data", str(tmp_path / "out"), "--run-dir", str(tmp_path / "run"), *TINY,
            "--set", "train.val_every=1", "--set", "train.tensorboard=false", "--set", f"train.val.manifest={manifest}",
            "--set", f"train.val.root={root}", "--set", "train.val.resize=null",
            "--set", "train.val.max_keypoints=64", *more]


@pytest.mark.parametrize("damage, named", [
    ("wrong_root", "images of train.val.manifest are not under train.val.root"),
    ("no_manifest", "train.val.manifest not found"),
    ("not_json", "line 2"),
    ("unknown_sample", "can never be evaluated; the first: [unknown_sample]"),
])
def test_a_broken_validation_manifest_fails_at_start_not_at_the_first_validation(
        tmp_path, monkeypatch, pose_manifest, capsys, damage, named):
    """With val_every 500, a broken manifest was found at step 500, before any checkpoint: 500 steps lost."""
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    manifest, root = pose_manifest
    if damage == "wrong_root":
        root = tmp_path / "elsewhere"
        root.mkdir()
    elif damage == "no_manifest":
        manifest = tmp_path / "gone.jsonl"
    elif damage == "not_json":
        lines = manifest.read_text().splitlines()
        manifest.write_text("\n".join([lines[0], "{not json", *lines[2:]]) + "\n")
    else:
        pairs = manifest.with_name("md.pairs.jsonl")
        pairs.write_text(pairs.read_text() + json.dumps({"i": "nobody", "j": "else", "overlap": 0.5}) + "\n")
    assert main(_pose_args(tmp_path, manifest, root, "--steps", "3")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) <= 2 and err[-1].startswith("labelgen train: error: ") and named in err[-1], err
    assert not (tmp_path / "run" / "losses.jsonl").exists() or not RowLog(tmp_path / "run").read()


def test_a_validation_that_evaluated_nothing_warns_and_never_picks_best(tmp_path, monkeypatch, pose_manifest,
                                                                         capsys):
    """Every image unreadable logged AUC 0.0 at every validation and chose best.pt from the zeros, silently."""
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    manifest, root = pose_manifest
    images = sorted(path for path in root.rglob("*") if path.suffix.lower() in (".jpg", ".png"))
    assert images
    for image in images:
        image.write_bytes(b"not an image")  # still there at start; unreadable at every validation
    assert main(_pose_args(tmp_path, manifest, root, "--steps", "2")) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if "validation evaluated none of the" in line]
    assert len(warnings) == 2 and "best.pt is not chosen" in warnings[0] and str(root) in warnings[0]
    rows = RowLog(tmp_path / "run", "val").read()
    assert [row["pose/pairs_evaluated"] for row in rows] == [0, 0] and "pose/auc@10" not in rows[0]
    assert not (tmp_path / "run" / "checkpoints" / "best.pt").exists()


def test_failed_validation_pairs_are_reported_by_labelgen_train_with_the_first_failure(tmp_path, monkeypatch,
                                                                                      pose_manifest, capsys):
    """It printed `labelgen eval pose: validation: 3 of 30 pairs failed`: the wrong command and no reason."""
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    manifest, root = pose_manifest
    image = min(path for path in root.rglob("*") if path.suffix.lower() in (".jpg", ".png"))
    image.write_bytes(b"not an image")  # there at start, unreadable at the validation: its pairs fail
    assert main(_pose_args(tmp_path, manifest, root, "--steps", "1")) == 0
    err = capsys.readouterr().err
    failed = [line for line in err.splitlines() if "pairs failed, the first: [" in line]
    assert failed and all(line.startswith("labelgen train: validation: ") for line in failed), err
    assert "labelgen eval" not in err
