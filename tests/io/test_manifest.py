import json

import numpy as np
import pytest

from labelgen.errors import InputError
from labelgen.io.manifest import (
    SampleRecord,
    pairs_path,
    problems_path,
    read_manifest,
    read_pairs,
    write_manifest,
    write_pairs,
)

K = [[20.0, 0, 12], [0, 20.0, 8], [0, 0, 1]]


def line(**changes):
    data = {"name": "0001/a", "image": "imgs/a.jpg", "depth": "depths/a.h5", "depth_format": "h5", "K": K,
            "pose": np.eye(4).tolist(), "normals": {"format": "moge", "path": "moge/a"},
            "segmentation": {"format": "semantic", "path": "seg/a.png", "vocabulary": "v.txt", "index_base": 1},
            "source": {"scene_info": "s.npz", "index": 3}}
    data.update(changes)
    return {key: value for key, value in data.items() if value != "DROP"}


def test_round_trip(tmp_path):
    records = [SampleRecord.from_json(line()), SampleRecord.from_json(line(name="0001/b", pose=None, normals=None))]
    write_manifest(tmp_path / "m.jsonl", records)
    assert read_manifest(tmp_path / "m.jsonl") == records
    back = read_manifest(tmp_path / "m.jsonl")[0]
    assert back.K.dtype == np.float64 and back.pose.shape == (4, 4) and back.source["index"] == 3
    write_pairs(pairs_path(tmp_path / "m.jsonl"), [("0001/a", "0001/b", 0.5)])
    assert read_pairs(tmp_path / "m.pairs.jsonl") == [("0001/a", "0001/b", 0.5)]
    assert problems_path(tmp_path / "m.jsonl").name == "m.problems.json"



def test_a_manifest_and_pairs_file_saved_with_a_byte_order_mark_read_the_same(tmp_path):
    records = [SampleRecord.from_json(line()), SampleRecord.from_json(line(name="0001/b"))]
    write_manifest(tmp_path / "m.jsonl", records)
    write_pairs(pairs_path(tmp_path / "m.jsonl"), [("0001/a", "0001/b", 0.5)])
    for path in (tmp_path / "m.jsonl", tmp_path / "m.pairs.jsonl"):   # as Notepad saves "UTF-8"
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert read_manifest(tmp_path / "m.jsonl") == records
    assert read_pairs(tmp_path / "m.pairs.jsonl") == [("0001/a", "0001/b", 0.5)]

def test_optional_keys_may_be_left_out(tmp_path):
    (tmp_path / "m.jsonl").write_text(json.dumps({"name": "a", "image": "a.jpg", "K": K}) + "\n\n")
    (record,) = read_manifest(tmp_path / "m.jsonl")
    assert record.depth is None and record.pose is None and record.source == {}


@pytest.mark.parametrize("bad, kind, words", [
    (line(K="DROP"), "bad_manifest", "missing keys ['K']"),
    (line(K=[[1, 0], [0, 1]]), "bad_intrinsics", "3x3"),
    (line(K=[[0, 0, 1], [0, 1, 1], [0, 0, 1]]), "bad_intrinsics", "fx, fy > 0"),
    (line(pose=[[1, 2]]), "bad_pose", "4x4"),
    (line(colour="red"), "bad_manifest", "unknown keys ['colour']"),
    (line(depth_format="tiff"), "bad_manifest", "depth_format"),
    (line(normals={"format": "moge"}), "bad_manifest", "needs keys ['path']"),
    (line(segmentation={"format": "semantic", "path": "a", "vocabulary": "v", "index_base": 2}), "bad_manifest",
     "index_base"),
    ([1, 2], "bad_manifest", "JSON object"),
])
def test_bad_line_names_file_and_line(tmp_path, bad, kind, words):
    (tmp_path / "m.jsonl").write_text(json.dumps(line(name="ok")) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(InputError) as err:
        read_manifest(tmp_path / "m.jsonl")
    assert err.value.kind == kind
    assert "m.jsonl" in str(err.value) and "line 2" in str(err.value) and words in str(err.value)


def test_invalid_json_and_duplicate_names(tmp_path):
    (tmp_path / "m.jsonl").write_text(json.dumps(line()) + "\n{not json\n")
    with pytest.raises(InputError, match="line 2: not valid JSON"):
        read_manifest(tmp_path / "m.jsonl")
    (tmp_path / "m.jsonl").write_text(json.dumps(line()) + "\n" + json.dumps(line()) + "\n")
    with pytest.raises(InputError, match="line 2: name '0001/a' already used on line 1"):
        read_manifest(tmp_path / "m.jsonl")
    with pytest.raises(InputError) as err:
        read_manifest(tmp_path / "none.jsonl")
    assert err.value.kind == "missing_manifest"


def test_an_npz_scene_index_given_as_a_manifest_says_to_index_it_first(tmp_path):
    """MegaDepth-1500's LoFTR npz passed straight to --manifest read as "cannot read: 'utf-8' codec can't
    decode byte 0xf4"."""
    info = tmp_path / "0015_0.1_0.3.npz"
    np.savez(info, image_paths=np.array(["Undistorted_SfM/0015/images/a.jpg"], dtype=object),
             pair_infos=np.array([((0, 0), 0.5, None)], dtype=object))
    for read in (read_manifest, read_pairs):
        with pytest.raises(InputError) as err:
            read(info)
        assert err.value.kind == "bad_manifest" and "zip archive (an npz scene index?)" in str(err.value)
        assert "labelgen index megadepth --root ROOT --scene-info FILE --trust-pickle" in err.value.hint


def test_loftrs_pickled_scene_info_given_as_a_manifest_says_to_index_it_first(tmp_path):
    from labelgen.testing.loftr_files import write_pickled_scene_info

    info = write_pickled_scene_info(tmp_path / "0015_0.1_0.3.npz", image_paths=["a.jpg"], depth_paths=[None],
                                    intrinsics=[np.eye(3)], poses=[np.eye(4)], pair_infos=[])
    with pytest.raises(InputError) as err:
        read_manifest(info)
    assert err.value.kind == "bad_manifest" and "a pickle (a LoFTR scene_info?)" in str(err.value)
    assert "--trust-pickle" in err.value.hint


def test_bad_pairs_line(tmp_path):
    (tmp_path / "p.jsonl").write_text('{"i": "a", "j": "b", "overlap": 0.1}\n{"i": "a"}\n')
    with pytest.raises(InputError, match="line 2"):
        read_pairs(tmp_path / "p.jsonl")


@pytest.mark.parametrize("overlap", ["NaN", "-0.5", "1.5"])
def test_pair_overlaps_must_be_fractions(tmp_path, overlap):
    (tmp_path / "p.jsonl").write_text(f'{{"i": "a", "j": "b", "overlap": {overlap}}}\n')
    with pytest.raises(InputError, match=r"line 1: overlap .* \[0, 1\]"):
        read_pairs(tmp_path / "p.jsonl")


def test_deeply_nested_manifest_line(tmp_path):
    (tmp_path / "m.jsonl").write_text(json.dumps(line()) + "\n" + "[" * 50_000 + "\n")
    with pytest.raises(InputError, match="line 2: nested too deeply") as err:
        read_manifest(tmp_path / "m.jsonl")
    assert err.value.kind == "bad_manifest"
