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


def test_failed_validation_pairs_are_reported_by_labelgen_train_with_the_first_failure(tmp_path, pose_manifest,
                                                                                      capsys):
    """It printed `labelgen eval pose: validation: 3 of 30 pairs failed`: the wrong command and no reason."""
    from labelgen.io.manifest import write_pairs
    from labelgen.train.train_recipe import ValConfig
    from labelgen.train.validation import pose_auc

    manifest, root = pose_manifest
    pairs = tmp_path / "gone.pairs.jsonl"
    write_pairs(pairs, [("0015/view000", "0015/nowhere", 0.5), ("0015/elsewhere", "0015/view001", 0.5)])
    aucs = pose_auc(None, ValConfig(manifest=str(manifest), root=str(root), pairs=str(pairs)))  # no pair reaches it
    assert aucs == {"auc@5": 0.0, "auc@10": 0.0, "auc@20": 0.0}
    err = capsys.readouterr().err.strip()
    assert err == "labelgen train: validation: 2 of 2 pairs failed, the first: [unknown_sample] unknown sample " \
                  "0015/nowhere"
