"""The input-kind registry sits above io/ and demo/: neither imports it, and ops/ imports nothing above it."""
import pytest

from labelgen.engine.run_recipe import RunConfig, load_run_config
from labelgen.errors import ConfigError
from labelgen.input_kinds import INPUT_KINDS, default_input, input_config_class, input_kind
from labelgen.io.input_section import InputConfig
from labelgen.structured import build

from .fresh import loaded_after


def test_io_loads_without_the_demo_or_the_registry():
    imports = "import pkgutil, importlib, labelgen.io as io\n" \
              "for m in pkgutil.iter_modules(io.__path__): importlib.import_module('labelgen.io.' + m.name)"
    assert loaded_after(imports, ("labelgen.demo", "labelgen.input_kinds")) == []


def test_ops_is_a_leaf_package():
    imports = "import pkgutil, importlib, labelgen.ops as ops\n" \
              "for m in pkgutil.iter_modules(ops.__path__): importlib.import_module('labelgen.ops.' + m.name)"
    loaded = loaded_after(imports, ("labelgen.",))
    above = [m for m in loaded if not m.startswith("labelgen.ops") and m not in
             ("labelgen._version", "labelgen.errors", "labelgen.spec")]
    assert above == []


def test_default_input_is_the_config_of_input_configs_default_kind():
    assert type(default_input()) is INPUT_KINDS[InputConfig.kind].config
    assert type(build(RunConfig, {}).input) is INPUT_KINDS[InputConfig.kind].config
    assert input_config_class({"kind": "demo"}, "input") is INPUT_KINDS["demo"].config


def test_unknown_kind_lists_the_kinds():
    with pytest.raises(ConfigError, match="not an input kind") as err:
        input_kind("nope")
    assert all(name in err.value.hint for name in INPUT_KINDS)
    with pytest.raises(ConfigError, match="mapping"):
        build(RunConfig, {"input": 3})


def test_a_kind_that_reads_a_manifest_needs_one():
    assert [k.name for k in INPUT_KINDS.values() if k.reads_manifest] == ["manifest"]
    with pytest.raises(ConfigError, match="input.kind=manifest needs input.manifest"):
        load_run_config(overrides=["input.kind=manifest"])
