import os
from importlib.util import find_spec

import pytest

from .tiny import register_tiny_backbone, save_tiny_mask2former, save_tiny_moge

TEACHER_PACKAGES = ("moge", "transformers", "huggingface_hub")
MISSING = [name for name in TEACHER_PACKAGES if find_spec(name) is None]


def pytest_collection_modifyitems(config, items):
    """Without the teachers extra the teacher tests skip, except in CI (.ci/run installs it): there they fail."""
    if not MISSING or os.environ.get("CI"):
        return
    skip = pytest.mark.skip(reason=f"needs pip install 'labelgen[teachers]' (missing {', '.join(MISSING)})")
    here = os.path.dirname(__file__)
    for item in items:
        if str(item.fspath).startswith(here):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def moge_checkpoint(tmp_path_factory):
    """A tiny MoGe-2 model.pt (random weights, real architecture) and its model, backbone registered."""
    path = tmp_path_factory.mktemp("moge") / "model.pt"
    model = save_tiny_moge(path)
    return path, model


@pytest.fixture(autouse=True)
def tiny_backbone():
    if find_spec("moge") is not None:
        register_tiny_backbone()


@pytest.fixture(scope="session")
def mask2former_checkpoint(tmp_path_factory):
    """A tiny Mask2Former checkpoint folder (save_pretrained of model + image processor) and its model."""
    folder = tmp_path_factory.mktemp("mask2former")
    model = save_tiny_mask2former(folder)
    return folder, model
