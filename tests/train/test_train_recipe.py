import re

import pytest

from labelgen.errors import ConfigError
from labelgen.train.train_recipe import Config, load_config


def test_defaults_match_the_paper():
    c = load_config()
    assert (c.optim.lr, c.optim.weight_decay, c.train.batch_size) == (1e-3, 1e-4, 8)
    assert (c.loss.det, c.loss.des, c.loss.normal, c.loss.seg, c.loss.sta) == (1, 1, 1, 1, 1)
    assert (c.loss.det_pos_weight, c.loss.des_margin, c.loss.des_temperature) == (200, 1, 15)
    assert (c.model.backbone, c.model.utcf, c.model.sdak, c.model.descriptor_dim) == ("mlsnet", True, True, 128)


def test_shipped_recipe_is_the_defaults():
    from pathlib import Path

    recipe = Path(__file__).resolve().parents[2] / "pipelines" / "train_gess.yaml"
    assert load_config(recipe) == Config()


def test_yaml_then_overrides(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  backbone: plain\n  utcf: false\n  sdak: false\ndata:\n  crop: 320\n")
    c = load_config(path, ["data.crop=256", "loss.seg=0.5", "optim.lr=1e-4", "model.widths=[8, 16, 16, 32]", "train.steps=null"])
    assert (c.model.backbone, c.data.crop, c.loss.seg, c.model.widths, c.train.steps) == (
        "plain", 256, 0.5, [8, 16, 16, 32], None)
    assert c.optim.lr == 1e-4


@pytest.mark.parametrize("override, message", [
    ("data.crops=256", "valid keys of data: crop, grid"),
    ("optimiser.lr=1", "valid sections: model, loss, optim, train, data"),
    ("data.crop=abc", "must be an integer"),
    ("optim.lr=fast", "must be a number"),
    ("model.utcf=1", "true or false"),
    ("data.crop=250", "multiple of 8"),
    ("model.aux_heads=false", "model.aux_heads=true"),
    ("crop", "section.key=value"),
])
def test_bad_settings_name_the_valid_ones(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        load_config(None, [override])


def test_unknown_key_in_the_file_fails_with_its_path(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("loss:\n  det_weight: 2\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(path) in str(err.value) and "det_pos_weight" in str(err.value)


@pytest.mark.parametrize("override, named", [
    ("optim.lr=-1", "optim.lr must be > 0"), ("optim.weight_decay=-1", "optim.weight_decay must be >= 0"),
    ("optim.final_lr_factor=-5", "optim.final_lr_factor must be in [0, 1]"),
    ("optim.grad_clip=-1", "optim.grad_clip"), ("optim.step_gamma=0", "optim.step_gamma"),
    ("optim.schedule=exp", "optim.schedule='exp' is not one of"), ("train.precision=fp8", "train.precision"),
    ("train.num_workers=-1", "train.num_workers"), ("train.log_every=0", "train.log_every must be >= 1"),
    ("train.val.resize=4", "train.val.resize"), ("train.val.extra=1", "valid keys of train.val"),
])
def test_values_outside_their_domain_are_named(override, named):
    with pytest.raises(ConfigError, match=re.escape(named)):
        load_config(None, [override])


def test_validation_settings_that_cannot_work_are_refused():
    with pytest.raises(ConfigError, match="needs a pose manifest"):
        load_config(None, ["train.val.data=out/val"])
    assert load_config(None, ["train.val.data=out/val", "train.val.best=loss"]).train.val.best == "loss"
    with pytest.raises(ConfigError, match="needs train.val.root"):
        load_config(None, ["train.val.manifest=md.jsonl"])
