import pickle

import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.scene_info import load_scene_info, scene_of
from labelgen.testing.loftr_files import write_pickled_scene_info

from .conftest import object_array


def test_d2net_layout(megadepth_root):
    info = load_scene_info(megadepth_root / "scene_info" / "0001.npz", trust_pickle=True)
    assert info.layout == "d2net" and len(info.image_paths) == 4 and info.image_paths[3] is None
    # directed overlaps are combined by min; -1 = none
    assert info.pairs == [(0, 1, 0.4), (0, 2, 0.2)]
    assert load_scene_info(megadepth_root / "scene_info" / "0001.npz", trust_pickle=True, min_overlap=0.3).pairs == [
        (0, 1, 0.4)]


def test_loftr_layout(megadepth_root):
    info = load_scene_info(megadepth_root / "scene_info_0.1_0.7" / "0015_1.npz", trust_pickle=True)
    assert info.layout == "loftr" and info.pairs == [(2, 1, pytest.approx(0.4))]   # as listed
    assert info.depth_paths == [None, None, None]
    assert scene_of("x/0015_0.1_0.3.npz") == "0015" and scene_of("0001.npz") == "0001"


def test_untrusted_pickle_is_refused_with_the_reason(megadepth_root):
    with pytest.raises(InputError) as err:
        load_scene_info(megadepth_root / "scene_info" / "0001.npz")
    assert err.value.kind == "untrusted_pickle"
    assert "arbitrary code" in str(err.value) and "--trust-pickle" in str(err.value)
    assert "without pickle" in err.value.hint


def test_plain_npz_needs_no_pickle_and_bad_layouts(tmp_path):
    arrays = {"image_paths": np.array(["a.jpg"]), "depth_paths": np.array(["a.h5"]),
                  "intrinsics": np.eye(3)[None], "poses": np.eye(4)[None]}
    np.savez(tmp_path / "0003.npz", overlap_matrix=-np.ones((1, 1)), **arrays)
    assert load_scene_info(tmp_path / "0003.npz").image_paths == ["a.jpg"]
    np.savez(tmp_path / "0004.npz", **arrays)
    with pytest.raises(InputError) as err:
        load_scene_info(tmp_path / "0004.npz")
    assert err.value.kind == "bad_scene_info"
    (tmp_path / "0005.npz").write_bytes(b"PK not a zip")
    with pytest.raises(InputError) as err:
        load_scene_info(tmp_path / "0005.npz")
    assert err.value.kind == "unreadable_scene_info"


def test_overlaps_outside_0_1_are_refused(megadepth_root):
    path = megadepth_root / "scene_info" / "0001.npz"
    with np.load(path, allow_pickle=True) as data:
        arrays = {key: data[key] for key in data.files}
    arrays["overlap_matrix"] = np.where(arrays["overlap_matrix"] > 0, 1.5, arrays["overlap_matrix"])
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=r"outside \[0, 1\]") as err:
        load_scene_info(path, trust_pickle=True)
    assert err.value.kind == "bad_scene_info"


def loftr_test_file(path, *, with_pose_gap: bool = True):
    """A scene_info as LoFTR's megadepth_test_1500_scene_info files are: a pickled dict (protocol 4) under a
    .npz name, image paths in Undistorted_SfM, depth paths that the test download lacks, an image without
    pose (None), and pair (0, 1) listed twice, the second time with another overlap."""
    K, paths = np.eye(3), [f"Undistorted_SfM/0015/images/{s}.jpg" for s in "abc"]
    depths = [f"phoenix/S6/zl548/MegaDepth_v1/0015/dense0/depths/{s}.h5" for s in "abc"]
    intrinsics, poses = [K, K, K], [np.eye(4)] * 3
    if with_pose_gap:
        paths, depths, intrinsics, poses = paths + [None], depths + [None], intrinsics + [None], poses + [None]
    pair_infos = [((0, 1), 0.5, np.zeros((3, 2))), ((2, 0), 0.3, np.zeros((0, 2))),
                  ((0, 1), 0.45, np.zeros((3, 2)))]
    return write_pickled_scene_info(path, image_paths=object_array(paths), depth_paths=depths,
                                    intrinsics=object_array(intrinsics), poses=poses, pair_infos=pair_infos)


def test_a_pickled_dict_as_loftr_ships_is_read_with_every_pair_as_listed(tmp_path):
    path = loftr_test_file(tmp_path / "0015_0.1_0.3.npz")
    assert path.read_bytes()[:2] == b"\x80\x04"    # LoFTR's files: pickle protocol 4, not a zip archive
    info = load_scene_info(path, trust_pickle=True)
    assert info.layout == "loftr" and info.image_paths[3] is None and info.poses[3] is None
    assert info.pairs == [(0, 1, 0.5), (2, 0, 0.3), (0, 1, 0.45)]   # order and the repeat kept
    assert load_scene_info(path, trust_pickle=True, min_overlap=0.4).pairs == [(0, 1, 0.5), (0, 1, 0.45)]


def test_a_pickled_dict_needs_trust_pickle_and_says_which_file(tmp_path):
    path = loftr_test_file(tmp_path / "0015_0.1_0.3.npz")
    with pytest.raises(InputError) as err:
        load_scene_info(path)
    assert err.value.kind == "untrusted_pickle" and err.value.path == str(path)
    assert "pickled dict" in err.value.message and "--trust-pickle" in str(err.value)
    assert "input.trust_pickle=true" in err.value.hint


def test_broken_or_foreign_pickles_are_typed_errors(tmp_path):
    path = loftr_test_file(tmp_path / "0015_0.1_0.3.npz")
    path.write_bytes(path.read_bytes()[:60])
    with pytest.raises(InputError, match="cannot unpickle scene_info") as err:
        load_scene_info(path, trust_pickle=True)
    assert err.value.kind == "unreadable_scene_info"
    path.write_bytes(pickle.dumps([1, 2], protocol=4))
    with pytest.raises(InputError, match="a pickled list, not the dict") as err:
        load_scene_info(path, trust_pickle=True)
    assert err.value.kind == "bad_scene_info"
    path.write_bytes(pickle.dumps({"pair_infos": []}, protocol=4))
    with pytest.raises(InputError, match="no 'image_paths'"):
        load_scene_info(path, trust_pickle=True)
    path.write_bytes(pickle.dumps({"image_paths": None, "depth_paths": [], "intrinsics": [], "poses": [],
                                   "pair_infos": []}, protocol=4))
    with pytest.raises(InputError, match="must each be a list or 1-d array") as err:
        load_scene_info(path, trust_pickle=True)
    assert err.value.kind == "bad_scene_info"
    path.write_bytes(b"just text")
    with pytest.raises(InputError, match="neither an npz") as err:
        load_scene_info(path, trust_pickle=True)
    assert err.value.kind == "unreadable_scene_info"
