from pathlib import Path

import pytest

from labelgen.engine.run_recipe import fingerprinted, load_run_config
from labelgen.errors import ConfigError
from labelgen.teachers.registry import resolve_teacher
from labelgen.teachers.stage import teacher_stage
from labelgen.teachers.teacher_section import SegmentationTeacherConfig, settings

RECIPE = Path(__file__).resolve().parents[2] / "pipelines" / "megadepth_teachers.yaml"


def test_teacher_config_keys_and_values_are_checked():
    with pytest.raises(ConfigError, match="valid keys of teachers.normals: model, checkpoint, batch_size"):
        load_run_config(None, ["teachers.normals.modle=moge"])
    with pytest.raises(ConfigError, match="teachers.segmentation.threshold must be in"):
        load_run_config(None, ["teachers.segmentation.model=mask2former", "teachers.segmentation.threshold=2.0"])
    with pytest.raises(ConfigError, match="batch_size must be >= 1"):
        load_run_config(None, ["teachers.normals.model=moge", "teachers.normals.batch_size=0"])
    with pytest.raises(ConfigError, match="is not one of"):
        load_run_config(None, ["teachers.normals.precision=fp8"])
    with pytest.raises(ConfigError, match="'segformer' is not a teacher"):
        resolve_teacher("segmentation", SegmentationTeacherConfig(model="segformer"), allow_download=False)


def test_the_recipe_builds_and_its_hub_checkpoints_must_be_in_the_local_cache(tmp_path, monkeypatch):
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(tmp_path / "empty_hub"))
    config = load_run_config(RECIPE, ["input.root=/data/megadepth"])
    assert sorted(config.teachers.roles()) == ["normals", "segmentation"]
    assert config.teachers.normals.checkpoint == "Ruicheng/moge-2-vitl-normal"
    with pytest.raises(ConfigError, match="'Ruicheng/moge-2-vitl-normal' is not in the local Hugging Face cache"):
        teacher_stage(config.teachers, tmp_path / "out")


def test_no_teacher_leaves_the_run_fingerprint_as_before_and_the_cache_folder_out_of_it():
    plain = load_run_config(None, ["input.root=/data"])
    cached = load_run_config(None, ["input.root=/data", "teachers.cache=/elsewhere"])
    assert fingerprinted(plain.to_dict(), {}) == fingerprinted(cached.to_dict(), {})
    assert "teachers" not in fingerprinted(plain.to_dict(), {})
    assert teacher_stage(plain.teachers, "/out").teachers == ()


def test_settings_are_what_changes_outputs():
    cfg = SegmentationTeacherConfig(model="mask2former", checkpoint="/a", batch_size=3)
    assert "checkpoint" not in settings(cfg) and "batch_size" not in settings(cfg)
    assert settings(cfg)["threshold"] == 0.8


def test_teachers_depth_needs_moge_normals_and_moge_normals_give_depth_only_where_asked(moge_checkpoint, tmp_path):
    with pytest.raises(ConfigError, match="teachers.depth='moge' takes MoGe-2's depth, which needs "
                                          "teachers.normals.model=moge"):
        load_run_config(None, ["input.root=/data", "teachers.depth=moge"])
    with pytest.raises(ConfigError, match="is not one of"):
        load_run_config(None, ["input.root=/data", "teachers.normals.model=moge", "teachers.depth=mvs"])
    base = ["input.root=/data", "teachers.normals.model=moge", f"teachers.normals.checkpoint={moge_checkpoint[0]}"]
    every = teacher_stage(load_run_config(None, [*base, "teachers.depth=moge"]).teachers, tmp_path)
    missing = teacher_stage(load_run_config(None, base).teachers, tmp_path)
    assert (every.depth, missing.depth) == ("every", "missing")
    assert every.provenance()["depth"] != missing.provenance()["depth"]   # another depth source refuses resume
    user = load_run_config(None, ["input.root=/data", "teachers.normals.model=my_pkg.mod:Teacher"]).teachers
    assert teacher_stage(user, tmp_path).depth is None
