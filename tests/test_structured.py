import pytest

from labelgen.engine.run_recipe import RunConfig
from labelgen.errors import ConfigError
from labelgen.structured import build, parse_overrides


def test_overrides_nest_and_parse_yaml_values():
    assert parse_overrides(["a.b=1", "a.c=[1, 2]", "d=x"]) == {"a": {"b": 1, "c": [1, 2]}, "d": "x"}
    with pytest.raises(ConfigError, match="bad --set"):
        parse_overrides(["novalue"])


def test_build_checks_types_keys_and_reads_exponent_floats():
    config = build(RunConfig, parse_overrides(["spec.min_support=1e-3", "output.long_side=null"]))
    assert config.spec.min_support == 0.001 and config.output.long_side is None
    with pytest.raises(ConfigError, match="valid keys of spec"):
        build(RunConfig, {"spec": {"epsilon": 0.1}})
    with pytest.raises(ConfigError, match="must be an integer"):
        build(RunConfig, {"output": {"shard_size": "many"}})
    with pytest.raises(ConfigError, match="normalize"):
        build(RunConfig, {"spec": {"normalize": "zscore"}})


def test_keys_the_input_kind_never_reads_are_an_error_naming_the_valid_ones():
    from labelgen.engine.run_recipe import load_run_config

    with pytest.raises(ConfigError, match=r"input\.moge") as err:
        load_run_config(None, ["input.kind=folder", "input.root=/data", "input.moge=moge", "input.seg_index_base=1"])
    assert "seg_index_base" in err.value.hint and "scene_info" not in err.value.hint
    assert load_run_config(None, ["input.kind=demo", "input.demo.n_images=2"]).input.demo.n_images == 2
    with pytest.raises(ConfigError, match="not an input kind") as err:
        load_run_config(None, ["input.kind=nerf"])
    assert "megadepth" in err.value.hint and "colmap" in err.value.hint


def test_input_kind_picks_the_config_class():
    from labelgen.demo.kind import DemoInput
    from labelgen.engine.run_recipe import load_run_config
    from labelgen.io.megadepth import MegaDepthInput

    assert type(load_run_config(None, ["input.root=/d"]).input) is MegaDepthInput
    assert type(load_run_config(None, ["input.kind=demo"]).input) is DemoInput
    with pytest.raises(ConfigError, match="not one of"):
        load_run_config(None, ["input.kind=folder", "input.root=/d", "input.seg_index_base=2"])


@pytest.mark.parametrize("item", ["output.long_side=[", "a.b={x: [1}", "a.b=" + "[" * 5000])
def test_a_set_value_yaml_cannot_parse_is_a_config_error_naming_the_key(item):
    with pytest.raises(ConfigError) as err:
        parse_overrides([item])
    assert item.split("=")[0] in err.value.message and err.value.kind == "bad_value"


def test_recipes_that_are_deep_or_not_files(tmp_path):
    from labelgen.structured import read_yaml

    (tmp_path / "deep.yaml").write_text("a: " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        read_yaml(tmp_path / "deep.yaml")
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(ConfigError, match="regular file"):
        read_yaml(tmp_path / "dir.yaml")
