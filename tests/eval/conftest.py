import pytest

from labelgen.io.megadepth import index_megadepth
from labelgen.testing.eval_scenes import make_colmap_scene, make_hpatches, make_pose_scene

HPATCHES_NAMES = ("i_lamp", "i_wall", "v_bird", "v_yard", "v_talent", "i_dc")  # the last two are excluded


@pytest.fixture(scope="session")
def pose_scene(tmp_path_factory):
    return make_pose_scene(tmp_path_factory.mktemp("pose") / "root")


@pytest.fixture(scope="session")
def pose_manifest(pose_scene):
    """The scene indexed as MegaDepth-1500 is: LoFTR scene_info, images without depth."""
    result = index_megadepth(pose_scene.root, scene_info=pose_scene.scene_info, trust_pickle=True,
                             require_depth=False)
    assert not result.problems
    path = pose_scene.root.parent / "md1500.jsonl"
    result.write(path)
    return path


@pytest.fixture(scope="session")
def hpatches(tmp_path_factory):
    root = tmp_path_factory.mktemp("hpatches") / "hpatches-sequences-release"
    make_hpatches(root, HPATCHES_NAMES)
    return root


@pytest.fixture(scope="session")
def small_hpatches(tmp_path_factory):
    """Two short sequences of small images, for the (slower) GESS runs."""
    root = tmp_path_factory.mktemp("small_hpatches") / "hpatches"
    make_hpatches(root, ("i_lamp", "v_bird"), hw=(96, 128))
    return root


@pytest.fixture(scope="session")
def colmap_scene(tmp_path_factory):
    """Six posed views of the folded surface as images/ and a COLMAP model sparse/ (no points)."""
    return make_colmap_scene(tmp_path_factory.mktemp("colmap") / "scene")
