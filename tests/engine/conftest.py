import pytest

from labelgen.demo.dataset import SCENE_INFO_DIR, make_demo_dataset
from labelgen.io.megadepth import index_megadepth

from .runs import RECIPE, stop_started, write_many

FAST = ["keypoints.num_homographies=2", "output.shard_size=2", "engine.batch_size=2"]


@pytest.fixture(autouse=True)
def stop_started_runs():
    yield
    stop_started()


@pytest.fixture(scope="session")
def tree(tmp_path_factory):
    """12 demo views of 240 x 320, their manifest (and many.jsonl: 10 copies of it) and a recipe for them."""
    root = tmp_path_factory.mktemp("cluster_tree")
    (root / "recipe.yaml").write_text(RECIPE)
    make_demo_dataset(root, n_scenes=2, n_images=6, size=(240, 320))
    index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True, moge="moge",
                    segmentation="segmentation").write(root / "manifest.jsonl")
    write_many(root)
    return root
