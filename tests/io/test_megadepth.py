import shutil

import numpy as np
import pytest

from labelgen.errors import ConfigError, InputError
from labelgen.io.megadepth import index_megadepth

from .conftest import MEGADEPTH, write_h5


def kinds(result):
    return {p["name"]: p["kind"] for p in result.problems}


def test_d2net_index_maps_undistorted_paths_and_finds_bare_depths(megadepth_root):
    result = index_megadepth(megadepth_root, scene_info="scene_info", trust_pickle=True)
    assert [r.name for r in result.records] == ["0001/a", "0001/b"]
    a, b = result.records
    assert a.image == f"{MEGADEPTH.as_posix()}/0001/dense0/imgs/a.jpg"
    assert b.depth == f"{MEGADEPTH.as_posix()}/0001/dense0/depths/b.h5"  # depth_paths entry was None
    assert a.source == {"scene_info": "scene_info/0001.npz", "layout": "d2net", "index": 0}
    np.testing.assert_array_equal(a.pose, np.eye(4))
    assert kinds(result) == {"0001/c": "missing_depth"}
    assert result.pairs == [("0001/a", "0001/b", 0.4)]  # the pair with c is dropped with c


def test_loftr_index_merges_files_of_a_scene(megadepth_root):
    result = index_megadepth(megadepth_root, scene_info="scene_info_0.1_0.7", trust_pickle=True)
    assert [r.name for r in result.records] == ["0015/a", "0015/b", "0015/c"]
    assert result.pairs == [("0015/a", "0015/b", 0.3), ("0015/c", "0015/b", pytest.approx(0.4))]  # as listed
    assert result.problems == []
    assert index_megadepth(megadepth_root, scene_info="scene_info_0.1_0.7", trust_pickle=True,
                           exclude_test=True).records == []
    assert len(index_megadepth(megadepth_root, scene_info="scene_info_0.1_0.7", trust_pickle=True,
                               scenes=["0015"]).records) == 3


def test_both_layouts_in_one_folder(megadepth_root):
    both = megadepth_root / "indices"
    both.mkdir()
    for path in [*(megadepth_root / "scene_info").glob("*.npz"), *(megadepth_root / "scene_info_0.1_0.7").glob("*")]:
        shutil.copy(path, both)
    result = index_megadepth(megadepth_root, scene_info="indices", trust_pickle=True)
    assert len(result.records) == 5 and len(result.pairs) == 3
    assert {r.source["layout"] for r in result.records} == {"d2net", "loftr"}


def test_bad_files_are_problems_and_the_index_goes_on(megadepth_root):
    depths = megadepth_root / MEGADEPTH / "0015" / "dense0" / "depths"
    data = (depths / "b.h5").read_bytes()
    (depths / "b.h5").write_bytes(data[: len(data) // 2])
    write_h5(depths / "c.h5", np.ones((16, 20)))
    (megadepth_root / MEGADEPTH / "0015" / "dense0" / "imgs" / "a.jpg").unlink()
    result = index_megadepth(megadepth_root, scene_info="scene_info_0.1_0.7", trust_pickle=True)
    assert result.records == [] and result.pairs == []
    assert kinds(result) == {"0015/a": "missing_image", "0015/b": "truncated_h5", "0015/c": "aspect_mismatch"}
    assert all(p["path"] and p["message"] for p in result.problems)


def test_truncated_jpg_found_at_index_time(megadepth_root):
    image = megadepth_root / MEGADEPTH / "0015" / "dense0" / "imgs" / "a.jpg"
    image.write_bytes(image.read_bytes()[:100])  # header gone too: index time sees it
    result = index_megadepth(megadepth_root, scene_info="scene_info_0.1_0.7", trust_pickle=True)
    assert kinds(result) == {"0015/a": "unreadable_image"}


def test_untrusted_pickle_stops_the_index(megadepth_root):
    with pytest.raises(InputError) as err:
        index_megadepth(megadepth_root, scene_info="scene_info")
    assert err.value.kind == "untrusted_pickle"


def test_walk_without_scene_info_reports_missing_intrinsics(megadepth_root):
    result = index_megadepth(megadepth_root)
    assert result.records == []
    assert kinds(result) == {**{f"{s}/{x}": "no_intrinsics" for s in ("0001", "0015") for x in "abc"},
                             "0001/c": "missing_depth"}
    with pytest.raises(ConfigError):
        index_megadepth(megadepth_root / "phoenix")


def test_allow_missing_depth_keeps_images_of_an_evaluation_download(tmp_path):
    from labelgen.testing.eval_scenes import make_pose_scene

    scene = make_pose_scene(tmp_path, n_views=3, hw=(60, 80))  # LoFTR test layout: images, no depth maps
    strict = index_megadepth(tmp_path, scene_info=scene.scene_info, trust_pickle=True)
    assert not strict.records and {p["kind"] for p in strict.problems} == {"missing_depth"}
    loose = index_megadepth(tmp_path, scene_info=scene.scene_info, trust_pickle=True, require_depth=False)
    assert not loose.problems and len(loose.records) == 3 and len(loose.pairs) == 3
    assert all(r.depth is None and r.depth_format is None and r.pose is not None for r in loose.records)


def test_undistorted_paths_find_dense_images_by_their_own_suffix(megadepth_root):
    imgs = megadepth_root / MEGADEPTH / "0001" / "dense0" / "imgs"
    (imgs / "b.jpg").rename(imgs / "b.JPG")
    with np.load(megadepth_root / "scene_info" / "0001.npz", allow_pickle=True) as data:
        info = {key: data[key] for key in data.files}
    info["image_paths"][1] = "Undistorted_SfM/0001/images/b.JPG"
    np.savez(megadepth_root / "scene_info" / "0001.npz", **info)
    result = index_megadepth(megadepth_root, scene_info="scene_info", trust_pickle=True)
    assert [r.image for r in result.records] == [f"{MEGADEPTH.as_posix()}/0001/dense0/imgs/{s}" for s in
                                                  ("a.jpg", "b.JPG")]


@pytest.mark.parametrize("key", ["moge", "segmentation"])
def test_a_moge_or_segmentation_folder_that_is_not_there_stops_the_index(megadepth_root, key):
    (megadepth_root / "a_file").write_text("")
    for folder in ("odise", "a_file"):
        with pytest.raises(ConfigError) as err:
            index_megadepth(megadepth_root, scene_info="scene_info", trust_pickle=True, **{key: folder})
        assert f"input.{key} '{folder}' is not a folder" in str(err.value) and f"--{key} DIR" in str(err.value)
