import pytest

from labelgen.engine.engine_section import EngineConfig, peek_engine
from labelgen.engine.run_recipe import load_run_config


@pytest.mark.parametrize("recipe, sets, extra", [
    ("", [], None),
    ("engine: {scheduler: threads, workers: 3}\n", [], None),
    ("engine: {scheduler: threads}\n", ["engine.scheduler=processes"], {"engine": {"scheduler": "threads"}}),
    ("engine: {workers: 1}\n", [], {"engine": {"workers": 4, "cluster": {"kind": "slurm"}}}),
    ("input: {kind: folder}\n", ["engine.scheduler=tcp://host:8786", "engine.retries=0"], None),
])
def test_the_peek_is_the_engine_the_whole_load_gives(tmp_path, recipe, sets, extra):
    path = tmp_path / "recipe.yaml"
    path.write_text(recipe + "input: {root: data}\n" * ("input:" not in recipe))
    sets = [*sets, "input.root=data"]
    assert peek_engine(path, sets, extra) == load_run_config(path, sets, extra=extra).engine


@pytest.mark.parametrize("recipe, sets", [
    ("engine: [1, 2]\n", []),
    ("engine: {workers: many}\n", []),
    ("engine: {no_such_key: 1}\n", []),
    ("engine: {\n", []),
    ("", ["engine.workers"]),
])
def test_an_engine_that_does_not_build_peeks_as_none(tmp_path, recipe, sets):
    path = tmp_path / "recipe.yaml"
    path.write_text(recipe)
    assert peek_engine(path, sets) is None


def test_no_recipe_peeks_the_defaults():
    assert peek_engine(None) == EngineConfig()
