"""export-features takes the images of a layout it knows, not every PNG under a data root, and says what it took."""
import json

import cv2
import h5py
import numpy as np
import pytest

from labelgen.cli import main
from labelgen.errors import InputError
from labelgen.train.image_sets import image_set


def _groups(path) -> set[str]:
    names = set()
    with h5py.File(path) as h5:
        h5.visititems(lambda name, obj: names.add(name) if isinstance(obj, h5py.Group) and "keypoints" in obj else None)
    return names


def test_the_demo_tree_gives_its_six_images_not_its_masks_normals_and_segmentations(demo_tree, tmp_path, capsys):
    root, _ = demo_tree
    assert len([p for p in root.rglob("*.png")]) > 6  # mask.png, normal.png, segmentation PNGs are there
    out = tmp_path / "f.h5"
    assert main(["export-features", "--extractor", "sift", "--images", str(root), "--out", str(out),
                 "--no-progress"]) == 0
    captured = capsys.readouterr()
    expected = {f"phoenix/S6/zl548/MegaDepth_v1/{scene}/dense0/imgs/view00{k}.jpg"
                for scene in ("0001", "0002") for k in range(3)}
    assert _groups(out) == expected and json.loads(captured.out)["written"] == 6
    assert "a MegaDepth tree: the 6 images in 2 phoenix/S6/zl548/MegaDepth_v1/*/dense*/imgs folder(s)" in captured.err


def test_a_manifest_gives_its_samples_images_under_root(demo_tree, tmp_path):
    root, manifest = demo_tree
    moved = tmp_path / "lists" / "m.jsonl"
    moved.parent.mkdir()
    moved.write_text(manifest.read_text())
    found = image_set(moved, root)
    assert len(found.listed) == 6 and found.listed[0][1] == root / found.listed[0][0]
    assert found.listed[0][0].startswith("phoenix/") and "the images of its 6 samples" in found.description
    with pytest.raises(InputError, match="--root resolves a manifest's image paths"):
        image_set(root, root)


def test_a_folder_layout_gives_images_and_a_plain_folder_says_it_took_everything(tmp_path):
    root = tmp_path / "scene"
    for folder in ("images", "depth", "normals"):
        (root / folder).mkdir(parents=True)
        cv2.imwrite(str(root / folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
    found = image_set(root)
    assert [name for name, _, _ in found.listed] == ["images/a.png"]
    assert found.description == "a folder layout: the 1 images in images/"
    plain = image_set(root / "depth")
    assert [name for name, _, _ in plain.listed] == ["a.png"]
    assert "no layout labelgen knows" in plain.description and "1 in 1 folder(s)" in plain.description
    (root / "images" / "a.png").unlink()
    with pytest.raises(InputError, match="no images found"):
        image_set(root)


def test_a_colmap_model_gives_its_registered_images(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    root = tmp_path / "colmap"
    (root / "images").mkdir(parents=True)
    for name in ("a.jpg", "b.jpg", "unregistered.jpg"):
        cv2.imwrite(str(root / "images" / name), np.zeros((12, 16, 3), np.uint8))
    model = pycolmap.Reconstruction()
    model.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=16, height=12,
                                                      params=[20.0, 20.0, 8.0, 6.0], camera_id=1))
    for image_id, name in enumerate(("a.jpg", "b.jpg"), start=1):
        image = pycolmap.Image(name=name, points2D=pycolmap.Point2DList(), camera_id=1, image_id=image_id)
        model.add_image_with_trivial_frame(image, pycolmap.Rigid3d())
    (root / "sparse").mkdir()
    model.write_binary(str(root / "sparse"))
    found = image_set(root)
    assert [name for name, _, _ in found.listed] == ["images/a.jpg", "images/b.jpg"]
    assert found.description == "a COLMAP model: the 2 images of sparse/ in images/"
