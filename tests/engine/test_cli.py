import multiprocessing.forkserver
from pathlib import Path

import pytest

from labelgen.cli import main
from labelgen.engine import config as engine_config
from labelgen.errors import ConfigError

RECIPE = Path(__file__).resolve().parents[2] / "pipelines" / "demo.yaml"  # engine.scheduler: processes


@pytest.fixture
def started(monkeypatch):
    """What `labelgen run` does up to loading its recipe, in order: "fork server", "recipe" (then it stops)."""
    events = []
    monkeypatch.setattr(multiprocessing.forkserver, "ensure_running", lambda: events.append("fork server"))

    def load(*args, **kwargs):
        events.append("recipe")
        raise ConfigError("stop here")
    monkeypatch.setattr(engine_config, "load_run_config", load)
    return events


def test_a_run_of_worker_processes_starts_their_fork_server_before_its_recipe_loads(started, tmp_path):
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out")]) == 2
    assert started == ["fork server", "recipe"]


@pytest.mark.parametrize("flags", [
    ["--scheduler", "threads"],
    ["--set", "engine.scheduler=threads"],
    ["--scheduler", "tcp://127.0.0.1:8786"],
    ["--cluster", "slurm"],
    ["--set", "engine.workers=many"],  # an engine that does not build: the recipe's load reports it
])
def test_a_run_without_local_worker_processes_starts_no_fork_server(started, tmp_path, flags):
    assert main(["run", str(RECIPE), "--out", str(tmp_path / "out"), *flags]) == 2
    assert started == ["recipe"]


def test_a_recipe_without_processes_starts_no_fork_server(started, tmp_path):
    recipe = tmp_path / "threads.yaml"
    recipe.write_text(RECIPE.read_text().replace("scheduler: processes", "scheduler: threads"))
    assert main(["run", str(recipe), "--out", str(tmp_path / "out")]) == 2
    assert started == ["recipe"]
