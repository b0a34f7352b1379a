"""--resume with changed settings: what changed is said, and each segment of steps keeps its own record."""
import pytest
import yaml

import labelgen
from labelgen.cli import main
from labelgen.train.segments import read_segments, record_settings
from labelgen.train.train_recipe import load_config

from .test_cli import TINY, FakeOutput


@pytest.fixture
def fake_data(monkeypatch):
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)


def _train(run, data, steps, *more):
    return main(["train", "--data", str(data), "--run-dir", str(run), "--steps", str(steps), *TINY,
                 "--set", "train.tensorboard=false", *more])


def test_a_resume_with_changed_settings_says_what_changed_and_keeps_the_earlier_segment(tmp_path, fake_data,
                                                                                          capsys):
    """--resume with another optim.lr, train.seed, data.crop or --data overwrote config.yaml silently: the record
    of how the first steps were trained was lost."""
    run = tmp_path / "run"
    assert _train(run, tmp_path / "out", 2) == 0
    capsys.readouterr()
    assert _train(run, tmp_path / "other", 3, "--resume", "--set", "optim.lr=0.0005", "--set", "train.seed=3",
                  "--set", "data.crop=24") == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "changed settings" in line]
    assert len(lines) == 1
    for change in ("optim.lr: 0.001 -> 0.0005", "train.seed: 0 -> 3", "data.crop: 16 -> 24", "train.steps: 2 -> 3",
                   f"--data: {tmp_path / 'out'} -> {tmp_path / 'other'}", "configs/segment-0000002.yaml"):
        assert change in lines[0], change
    first, second = read_segments(run)
    assert (first["start_step"], first["data"], first["config"]["optim"]["lr"]) == (0, str(tmp_path / "out"), 0.001)
    assert (second["start_step"], second["data"], second["config"]["optim"]["lr"]) == (2, str(tmp_path / "other"),
                                                                                        0.0005)
    assert yaml.safe_load((run / "config.yaml").read_text())["optim"]["lr"] == 0.0005  # the latest


def test_a_resume_with_the_same_settings_continues_the_last_segment(tmp_path, capsys):
    config = load_config().to_dict()
    changed = {**config, "optim": {**config["optim"], "lr": 0.5}}
    record_settings(tmp_path, 0, config, tmp_path / "out", None)
    record_settings(tmp_path, 10, config, tmp_path / "out", config)
    assert [record["start_step"] for record in read_segments(tmp_path)] == [0]
    assert "changed settings" not in capsys.readouterr().err
    # a segment started at step 20 whose run died before its next checkpoint: none of its steps survive, so a
    # resume from step 20 with the earlier settings again drops it
    record_settings(tmp_path, 20, changed, tmp_path / "out", config)
    assert [record["start_step"] for record in read_segments(tmp_path)] == [0, 20]
    record_settings(tmp_path, 20, config, tmp_path / "out", changed)
    assert [record["start_step"] for record in read_segments(tmp_path)] == [0]
    # a new run in the folder (no checkpoint) starts the history afresh
    record_settings(tmp_path, 0, changed, tmp_path / "out", None)
    [only] = read_segments(tmp_path)
    assert only["config"]["optim"]["lr"] == 0.5


def test_a_run_from_before_segment_records_gets_its_checkpoints_settings_as_the_first(tmp_path, capsys):
    config = load_config().to_dict()
    changed = {**config, "train": {**config["train"], "seed": 7}}
    record_settings(tmp_path, 30, changed, tmp_path / "out", config)
    first, second = read_segments(tmp_path)
    assert (first["start_step"], first["data"], first["config"]) == (0, "(not recorded)", config)
    assert second["start_step"] == 30 and "train.seed: 0 -> 7" in capsys.readouterr().err
