import json
import os

import cv2
import numpy as np
import pytest

from labelgen.errors import ConfigError
from labelgen.io.exr import write_exr
from labelgen.io.folder import index_folder
from labelgen.io.moge import encode_moge_normal_png, fov_to_K
from labelgen.io.policy import InputPolicy

from .conftest import K_for, write_h5, write_jpg

HW = (16, 24)


@pytest.fixture
def folder_root(tmp_path):
    for stem in "acd":
        write_jpg(tmp_path / "images" / f"{stem}.jpg", HW)
    cv2.imwrite(str(tmp_path / "images" / "b.png"), np.zeros((*HW, 3), np.uint8))
    write_h5(tmp_path / "depth" / "a.h5", np.ones(HW))
    np.save(tmp_path / "depth" / "b.npy", np.ones(HW, np.float32))
    moge = tmp_path / "moge" / "c"
    moge.mkdir(parents=True)
    write_exr(moge / "depth.exr", np.ones(HW, np.float32))
    encode_moge_normal_png(moge / "normal.png", np.tile([0.0, 0.0, -1.0], (*HW, 1)))
    (moge / "fov.json").write_text(json.dumps({"fov_x": 60.0, "fov_y": 45.0}))
    (tmp_path / "normals").mkdir()
    encode_moge_normal_png(tmp_path / "normals" / "a.png", np.tile([0.0, 0.0, -1.0], (*HW, 1)))
    K = K_for(HW).tolist()
    (tmp_path / "cameras.json").write_text(json.dumps({"a": {"K": K}, "b": {"K": K, "pose": np.eye(4).tolist()}}))
    (tmp_path / "segmentation").mkdir()
    cv2.imwrite(str(tmp_path / "segmentation" / "a.png"), np.zeros((8, 12, 3), np.uint8))
    (tmp_path / "segmentation" / "panoptic.json").write_text(json.dumps({"annotations": [], "categories": []}))
    (tmp_path / "pairs.txt").write_text("# stem_i stem_j overlap\na b 0.5\nb d\n")
    return tmp_path


def test_folder_index(folder_root):
    result = index_folder(folder_root)
    by_name = {r.name: r for r in result.records}
    assert sorted(by_name) == ["a", "b", "c"]
    assert (by_name["a"].depth, by_name["a"].depth_format) == ("depth/a.h5", "h5")
    assert by_name["a"].normals == {"format": "png", "path": "normals/a.png"}
    assert by_name["a"].segmentation == {"format": "coco_panoptic", "path": "segmentation/a.png",
                                         "json": "segmentation/panoptic.json"}
    assert by_name["b"].depth_format == "npy" and by_name["b"].pose.shape == (4, 4)
    assert (by_name["c"].depth, by_name["c"].depth_format) == ("moge/c", "moge")
    assert by_name["c"].normals == {"format": "moge", "path": "moge/c"}
    np.testing.assert_allclose(by_name["c"].K, fov_to_K(60.0, 45.0, HW))
    assert by_name["a"].source["K"] == "cameras.json" and by_name["c"].source["K"] == "moge/c/fov.json"
    assert [(p["name"], p["kind"]) for p in result.problems] == [("d", "missing_depth")]
    assert result.pairs == [("a", "b", 0.5)]


def test_semantic_pngs_need_an_index_base(folder_root):
    (folder_root / "segmentation" / "panoptic.json").unlink()
    (folder_root / "segmentation" / "vocabulary.txt").write_text("wall\nsky\n")
    with pytest.raises(ConfigError, match="--seg-index-base"):
        index_folder(folder_root)
    result = index_folder(folder_root, seg_index_base=1)
    assert result.records[0].segmentation["index_base"] == 1


def test_bad_camera_and_no_images(folder_root, tmp_path_factory):
    (folder_root / "cameras.json").write_text(json.dumps({"a": {"K": [[1, 0], [0, 1]]}}))
    result = index_folder(folder_root)
    assert {p["name"]: p["kind"] for p in result.problems}["a"] == "bad_intrinsics"
    assert {p["name"]: p["kind"] for p in result.problems}["b"] == "no_intrinsics"
    with pytest.raises(ConfigError):
        index_folder(tmp_path_factory.mktemp("empty"))


def test_a_bad_camera_entry_costs_only_its_sample(folder_root):
    (folder_root / "cameras.json").write_text(json.dumps({"a": {"pose": np.eye(4).tolist()}, "b": [1, 2]}))
    problems = {p["name"]: p for p in index_folder(folder_root).problems}
    assert problems["a"]["kind"] == "no_intrinsics" and "a" in problems["a"]["message"]
    assert problems["b"]["kind"] == "bad_intrinsics" and "'b'" in problems["b"]["message"]
    (folder_root / "cameras.json").write_text("[" * 100_000)
    with pytest.raises(ConfigError, match="nested too deeply") as err:
        index_folder(folder_root)
    assert err.value.path.endswith("cameras.json")



def test_a_pairs_txt_and_cameras_json_saved_with_a_byte_order_mark_read_the_same(folder_root):
    expected = index_folder(folder_root)
    for name in ("pairs.txt", "cameras.json"):   # as Notepad saves "UTF-8"
        (folder_root / name).write_bytes(b"\xef\xbb\xbf" + (folder_root / name).read_bytes())
    result = index_folder(folder_root)
    assert result.pairs == [("a", "b", 0.5)] and result.records == expected.records

def test_pairs_txt_quoted_names_and_bad_overlaps(folder_root):
    (folder_root / "pairs.txt").write_text('"a" b 0.5\na c nan\nb c 1.5\nc a -0.1\n"unclosed b\n')
    result = index_folder(folder_root)
    assert result.pairs == [("a", "b", 0.5)]
    assert sorted(p["message"].split(" has ")[0] for p in result.problems if p["kind"] == "bad_pair") == \
        ["pair a - c", "pair b - c", "pair c - a"]
    (folder_root / "pairs.txt").write_text("a b c d\n")
    with pytest.raises(ConfigError, match="line 1") as err:
        index_folder(folder_root)
    assert "double quotes" in err.value.hint


def test_fifos_and_outside_links_are_problems_of_their_sample(folder_root, tmp_path_factory):
    outside = tmp_path_factory.mktemp("outside")
    write_jpg(outside / "x.jpg", HW)
    (folder_root / "images" / "e.jpg").symlink_to(outside / "x.jpg")
    os.mkfifo(folder_root / "images" / "f.jpg")
    kinds = {p["name"]: p["kind"] for p in index_folder(folder_root).problems}
    assert kinds["e"] == "outside_root" and kinds["f"] == "not_a_file"
    allowed = {p["name"]: p["kind"] for p in index_folder(folder_root, policy=InputPolicy(allow_outside_root=True))
               .problems}
    assert allowed["e"] == "missing_depth"  # read now; it has no depth map
