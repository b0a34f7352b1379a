import shutil

import pytest
import torch

from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
from labelgen.io.megadepth import index_megadepth

from .services import slurm, slurm_clean  # noqa: F401 - the real services' fixtures, for every test


def pytest_addoption(parser):
    parser.addoption("--device", default="cpu", help="torch device the label tests run on (cpu or cuda)")


@pytest.fixture(scope="session")
def device(request):
    name = request.config.getoption("--device")
    if name.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("--device cuda asked for but no CUDA device is present")
    return torch.device(name)


@pytest.fixture(scope="session")
def demo_tree(tmp_path_factory):
    """A 2-scene x 3-image demo tree (60x80) and its manifest, built once per session."""
    root = tmp_path_factory.mktemp("demo")
    make_demo_dataset(root, n_scenes=2, n_images=3, size=(60, 80))
    result = index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True, moge="moge",
                             segmentation="segmentation")
    manifest = root / "manifest.jsonl"
    result.write(manifest)
    return root, manifest


@pytest.fixture
def demo_copy(demo_tree, tmp_path):
    """A private copy of the demo tree that a test may corrupt."""
    root, manifest = demo_tree
    copy = tmp_path / "data"
    shutil.copytree(root, copy)
    return copy, copy / manifest.name


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """A GESS training checkpoint of a tiny model (16-d descriptors) after one step on synthetic pairs."""
    from labelgen.testing.train_batches import synthetic_batches
    from labelgen.train.loop import checkpoint_path, train
    from labelgen.train.model import GESS
    from labelgen.train.train_recipe import Config, ModelConfig

    run = tmp_path_factory.mktemp("tiny_run")
    config = Config()
    config.model = ModelConfig(widths=[8, 16, 16, 32], depths=[1, 1, 1], fused=16, descriptor_dim=16)
    config.train.steps = 1
    torch.manual_seed(0)  # the same weights whatever ran before in this process
    train(GESS(config.model), synthetic_batches(1, 1, hw=(16, 16)), config, run, progress=False)
    return checkpoint_path(run)


def pytest_collection_modifyitems(config, items):
    """The tests of the single-node SLURM (one munge and one controller per machine) go to one pytest-xdist
    worker."""
    for item in items:
        if {"slurm", "slurm_clean"} & set(item.fixturenames):
            item.add_marker(pytest.mark.xdist_group("slurm"))
