import json
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

from labelgen.demo.dataset import make_demo_dataset
from labelgen.io.manifest import read_manifest, read_pairs
from labelgen.io.megadepth import MEGADEPTH1500_TEST_SCENES, index_megadepth
from labelgen.io.moge import read_fov_K, read_moge_depth, read_moge_normals
from labelgen.io.sample import load_sample
from labelgen.io.scene_info import load_scene_info

REPO = Path(__file__).resolve().parents[2]
MOGE_FILES = {"image.jpg", "depth.exr", "points.exr", "mask.png", "normal.png", "fov.json"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return make_demo_dataset(tmp_path_factory.mktemp("demo"), n_scenes=2, n_images=3, size=(48, 64))


def test_layout_is_the_real_one(demo):
    root = demo.root
    assert len(demo.images) == 6
    for item in demo.images:
        assert item.image == f"phoenix/S6/zl548/MegaDepth_v1/{item.scene}/dense0/imgs/{item.stem}.jpg"
        assert item.depth == f"phoenix/S6/zl548/MegaDepth_v1/{item.scene}/dense0/depths/{item.stem}.h5"
        assert {p.name for p in (root / item.moge).iterdir()} == MOGE_FILES
        assert (root / item.segmentation).is_file()
    info = load_scene_info(root / demo.scene_infos["0001"], trust_pickle=True)
    assert info.layout == "loftr" and info.image_paths == [m.image for m in demo.images[:3]]
    panoptic = json.loads((root / demo.segmentation_json["0001"]).read_text())
    assert {a["file_name"] for a in panoptic["annotations"]} == {"view000.png", "view001.png", "view002.png"}


def test_depth_and_normals_are_analytic(demo):
    item = demo.images[0]
    with h5py.File(demo.root / item.depth) as handle:
        depth = handle["depth"][()]
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    points = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(item.K).T * depth[..., None]
    R, t = item.pose[:3, :3], item.pose[:3, 3]
    world = (points - t) @ R  # R^T (P - t)
    ids = cv2.imread(str(demo.root / item.segmentation))[..., ::-1].astype(int) @ [1, 256, 65536]
    segments = json.loads((demo.root / demo.segmentation_json[item.scene]).read_text())
    names = {c["id"]: c["name"] for c in segments["categories"]}
    category = {s["id"]: names[s["category_id"]] for s in segments["annotations"][0]["segments_info"]}
    ground = np.isin(ids, [k for k, name in category.items() if name in ("road", "pavement-merged")])
    sky = np.isin(ids, [k for k, name in category.items() if name == "sky-other-merged"])
    assert ground.mean() > 0.1 and sky.mean() > 0.05
    np.testing.assert_allclose(world[ground][:, 1], 0.0, atol=1e-3)  # on the plane y = 0
    assert (depth[sky] == 0).all() and (depth[~sky] > 0).all()
    normals = read_moge_normals(demo.root / item.moge)
    up_in_camera = R @ [0.0, 1.0, 0.0]
    angle = np.degrees(np.arccos(np.clip(normals[ground] @ up_in_camera, -1, 1)))
    assert angle.max() < 1.0
    valid = depth > 0
    assert ((normals[valid] * points[valid]).sum(-1) < 0).all()  # towards the camera
    np.testing.assert_allclose(read_moge_depth(demo.root / item.moge), depth, rtol=1e-6)
    np.testing.assert_allclose(read_fov_K(demo.root / item.moge, (H, W)), item.K)


def test_views_overlap_and_are_reproducible(demo, tmp_path):
    assert len(demo.pairs) == 6 and all(0.1 < overlap <= 1 for _, _, overlap in demo.pairs)
    again = make_demo_dataset(tmp_path, n_scenes=1, n_images=3, size=(48, 64))
    assert (tmp_path / again.images[1].image).read_bytes() == (demo.root / demo.images[1].image).read_bytes()
    other = make_demo_dataset(tmp_path / "other", n_scenes=1, n_images=3, size=(48, 64), seed=1)
    assert (tmp_path / "other" / other.images[1].image).read_bytes() != (tmp_path / again.images[1].image).read_bytes()


def test_image_has_corners(demo):
    gray = cv2.cvtColor(cv2.imread(str(demo.root / demo.images[0].image)), cv2.COLOR_BGR2GRAY)
    assert len(cv2.goodFeaturesToTrack(gray, 200, 0.01, 3)) > 30


def test_shipped_example_manifest_matches_the_demo(tmp_path):
    manifest = REPO / "data_manifests" / "example" / "demo.jsonl"
    records = read_manifest(manifest)
    pairs = read_pairs(REPO / "data_manifests" / "example" / "demo.pairs.jsonl")
    make_demo_dataset(tmp_path)
    fresh = index_megadepth(tmp_path, scene_info="scene_info_0.1_0.7", trust_pickle=True, moge="moge",
                            segmentation="segmentation")
    assert [r.name for r in records] == [r.name for r in fresh.records]
    for shipped, new in zip(records, fresh.records):
        np.testing.assert_allclose(shipped.K, new.K)
        np.testing.assert_allclose(shipped.pose, new.pose, atol=1e-9)
        assert (shipped.image, shipped.depth, shipped.normals, shipped.segmentation) == (
            new.image, new.depth, new.normals, new.segmentation)
    assert [(i, j) for i, j, _ in pairs] == [(i, j) for i, j, _ in fresh.pairs]
    sample = load_sample(records[0], tmp_path)
    assert sample.classes is not None and set(np.unique(sample.classes)) <= {0, 1, 2, 3}
    assert sample.normals is not None and (sample.depth > 0).any()


def test_test_scene_list_matches_the_code():
    lines = (REPO / "data_manifests" / "megadepth1500_test_scenes.txt").read_text().splitlines()
    assert tuple(line for line in lines if line and not line.startswith("#")) == MEGADEPTH1500_TEST_SCENES
