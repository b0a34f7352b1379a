import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.scene_info import load_scene_info, scene_of


def test_d2net_layout(megadepth_root):
    info = load_scene_info(megadepth_root / "scene_info" / "0001.npz", trust_pickle=True)
    assert info.layout == "d2net" and len(info.image_paths) == 4 and info.image_paths[3] is None
    # directed overlaps are combined by min; -1 = none
    assert info.pairs == [(0, 1, 0.4), (0, 2, 0.2)]
    assert load_scene_info(megadepth_root / "scene_info" / "0001.npz", trust_pickle=True, min_overlap=0.3).pairs == [
        (0, 1, 0.4)]


def test_loftr_layout(megadepth_root):
    info = load_scene_info(megadepth_root / "scene_info_0.1_0.7" / "0015_1.npz", trust_pickle=True)
    assert info.layout == "loftr" and info.pairs == [(1, 2, pytest.approx(0.4))]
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
