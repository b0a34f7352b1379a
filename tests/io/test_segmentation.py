import json

import cv2
import numpy as np
import pytest
from PIL import Image

from labelgen.errors import InputError
from labelgen.io import segmentation as seg_module
from labelgen.io.policy import InputPolicy, applied
from labelgen.io.segmentation import read_segmentation
from labelgen.taxonomy import load_taxonomy

from ..faultdata import bomb_png, deep_json, fifo

# segment ids spread over the R, G and B channels: 300 = 44 + 256 * 1, 70000 = 112 + 256 * 17 + 65536 * 1
IDS = np.array([[0, 1, 1, 2, 2, 2],
                [1, 1, 300, 300, 2, 5],
                [70000, 70000, 300, 300, 5, 5],
                [70000, 70000, 0, 0, 5, 5]], dtype=np.int64)
CATEGORIES = {1: "sky-other-merged", 2: "person", 300: "tree-merged", 70000: "building-other-merged",
              5: "flux capacitor"}
CLASS_OF_ID = {0: 255, 1: 0, 2: 2, 300: 3, 70000: 1, 5: 7}   # 7 stands for the unknown fallback


def expected_classes(ids, unknown_class, class_of=CLASS_OF_ID):
    out = np.vectorize(lambda i: class_of[int(i)])(ids).astype(np.int64)
    return np.where(out == 7, unknown_class, out).astype(np.uint8)


@pytest.fixture
def taxonomy():
    return load_taxonomy()


def write_coco(tmp_path, ids=IDS, segments=None, categories=None, file_name="img.png"):
    rgb = np.stack([ids % 256, ids // 256 % 256, ids // 65536], axis=-1).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "img.png"), rgb[..., ::-1])
    cat_id = {name: 10 + k for k, name in enumerate(CATEGORIES.values())}
    if segments is None:
        segments = [{"id": i, "category_id": cat_id[n], "iscrowd": 0, "area": 1, "bbox": [0, 0, 1, 1]}
                    for i, n in CATEGORIES.items()]
    if categories is None:
        categories = [{"id": c, "name": n, "isthing": 0} for n, c in cat_id.items()]
    data = {"annotations": [{"image_id": 1, "file_name": file_name, "segments_info": segments}],
            "categories": categories}
    (tmp_path / "panoptic.json").write_text(json.dumps(data))
    return {"format": "coco_panoptic", "path": "img.png", "json": "panoptic.json"}


VOCAB = ["sky-other-merged", "person, people", "tree", "building, edifice", "flux capacitor"]


def write_d2(tmp_path, ids=IDS, info=None, vocab=VOCAB, object_array=False):
    if info is None:
        info = [{"id": i, "isthing": False, "category_id": VOCAB.index(v)}
                for i, v in zip(CATEGORIES, VOCAB)]
    (tmp_path / "vocab.txt").write_text("\n".join(vocab) + "\n")
    segments_info = np.array(info, dtype=object) if object_array else json.dumps(info)
    np.savez(tmp_path / "pred.npz", panoptic_seg=ids.astype(np.int32), segments_info=segments_info)
    return {"format": "detectron2", "path": "pred.npz", "vocabulary": "vocab.txt"}


def expect_error(kind, seg, root, image_hw=(4, 6), taxonomy=None, **kw):
    with pytest.raises(InputError) as err:
        read_segmentation(seg, root, image_hw, taxonomy or load_taxonomy(), 255, **kw)
    assert err.value.kind == kind, err.value
    return err.value


# --- COCO panoptic ------------------------------------------------------------------------------------
@pytest.mark.parametrize("unknown_class", [255, 1])
def test_coco_panoptic_round_trip(tmp_path, taxonomy, unknown_class):
    seg = write_coco(tmp_path)
    result = read_segmentation(seg, tmp_path, (4, 6), taxonomy, unknown_class)
    assert result.classes.dtype == np.uint8
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, unknown_class))
    assert result.unmapped == {"flux capacitor": 5}



def test_a_coco_json_with_a_byte_order_mark_reads_the_same(tmp_path, taxonomy):
    seg = write_coco(tmp_path)
    (tmp_path / "panoptic.json").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "panoptic.json").read_bytes())
    result = read_segmentation(seg, tmp_path, (4, 6), taxonomy, 255)
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, 255))

def test_coco_panoptic_resampled_to_image_grid(tmp_path, taxonomy):
    result = read_segmentation(write_coco(tmp_path), tmp_path, (8, 12), taxonomy, 255)
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, 255).repeat(2, 0).repeat(2, 1))
    assert result.unmapped == {"flux capacitor": 20}


def test_coco_json_is_parsed_once_per_file(tmp_path, taxonomy):
    seg = write_coco(tmp_path)
    seg_module._coco_panoptic_json.cache_clear()
    for _ in range(3):
        read_segmentation(seg, tmp_path, (4, 6), taxonomy, 255)
    info = seg_module._coco_panoptic_json.cache_info()
    assert (info.misses, info.hits) == (1, 2)
    write_coco(tmp_path, categories=[{"id": 10 + k, "name": "sky", "isthing": 0} for k in range(5)])
    assert (read_segmentation(seg, tmp_path, (4, 6), taxonomy, 255).classes[0, 1:] == 0).all()   # re-read


def test_coco_panoptic_bad_inputs(tmp_path):
    seg = write_coco(tmp_path)
    expect_error("aspect_mismatch", seg, tmp_path, image_hw=(4, 9))
    expect_error("missing_segmentation", {**seg, "path": "none.png"}, tmp_path)
    expect_error("missing_segmentation", {**seg, "json": "none.json"}, tmp_path)
    expect_error("bad_segmentation_entry", {"format": "coco_panoptic", "path": "img.png"}, tmp_path)
    (tmp_path / "img.png").write_bytes(b"not a png")
    err = expect_error("unreadable_segmentation", seg, tmp_path)
    assert err.path.endswith("img.png")

    seg = write_coco(tmp_path, file_name="other.png")
    expect_error("missing_annotation", seg, tmp_path)
    seg = write_coco(tmp_path, segments=[{"id": 1, "category_id": 10}])
    err = expect_error("unknown_segment", seg, tmp_path)
    assert "[2, 5, 300, 70000]" in err.message
    seg = write_coco(tmp_path, segments=[{"id": i, "category_id": 999} for i in CATEGORIES])
    expect_error("unknown_category", seg, tmp_path)
    (tmp_path / "panoptic.json").write_text("{not json")
    err = expect_error("bad_segmentation_json", seg, tmp_path)
    assert err.path.endswith("panoptic.json")
    (tmp_path / "panoptic.json").write_text(json.dumps({"annotations": []}))
    expect_error("bad_segmentation_json", seg, tmp_path)


def test_a_malformed_annotation_fails_only_the_png_it_names(tmp_path, taxonomy):
    seg = write_coco(tmp_path)
    data = json.loads((tmp_path / "panoptic.json").read_text())
    good = data["annotations"][0]
    data["annotations"] = [{"file_name": "other.png", "segments_info": [{"id": 5, "category_id": "tree?"}]},
                           {"segments_info": []}, good]
    (tmp_path / "panoptic.json").write_text(json.dumps(data))
    assert read_segmentation(seg, tmp_path, (4, 6), taxonomy, 255).classes.shape == (4, 6)
    (tmp_path / "other.png").write_bytes((tmp_path / "img.png").read_bytes())
    err = expect_error("bad_segmentation_json", {**seg, "path": "other.png"}, tmp_path)
    assert "annotations[0].segments_info[0]" in err.message and err.path.endswith("panoptic.json")
    data["annotations"] = data["annotations"][:2]
    (tmp_path / "panoptic.json").write_text(json.dumps(data))
    err = expect_error("missing_annotation", seg, tmp_path)
    assert "no readable file_name, e.g. annotations[1]" in err.message



@pytest.mark.parametrize("bad", [1.5, "2.5", float("nan"), True, None, [3]])
def test_an_id_that_is_not_a_whole_number_is_refused_not_truncated(tmp_path, taxonomy, bad):
    # int(1.5) == 1: a fractional category_id read as another category would label the segment wrongly
    cat_id = {name: 10 + k for k, name in enumerate(CATEGORIES.values())}
    segments = [{"id": i, "category_id": cat_id[n], "iscrowd": 0} for i, n in CATEGORIES.items()]
    segments[0]["category_id"] = bad
    err = expect_error("bad_segmentation_json", write_coco(tmp_path, segments=segments), tmp_path)
    assert "segments_info[0]" in err.message
    info = [{"id": i, "category_id": k} for k, i in enumerate(CATEGORIES)]
    info[0]["category_id"] = bad
    expect_error("unreadable_segmentation", write_d2(tmp_path, info=info), tmp_path)


def test_whole_number_ids_written_as_floats_or_strings_read_as_integers(tmp_path, taxonomy):
    cat_id = {name: 10 + k for k, name in enumerate(CATEGORIES.values())}
    segments = [{"id": float(i), "category_id": str(cat_id[n])} for i, n in CATEGORIES.items()]
    result = read_segmentation(write_coco(tmp_path, segments=segments), tmp_path, (4, 6), taxonomy, 255)
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, 255))

def test_hostile_segmentation_files(tmp_path):
    seg = write_coco(tmp_path)
    (tmp_path / "panoptic.json").write_text(deep_json(100_000))
    err = expect_error("bad_segmentation_json", seg, tmp_path)
    assert "nested too deeply" in err.message and err.path.endswith("panoptic.json")
    bomb_png(tmp_path / "img.png", (10000, 10000))
    expect_error("too_many_pixels", seg, tmp_path)
    sem = {"format": "semantic", "path": "img.png", "vocabulary": "vocab.txt", "index_base": 1}
    (tmp_path / "vocab.txt").write_text("wall\n")
    expect_error("too_many_pixels", sem, tmp_path)
    np.savez(tmp_path / "pred.npz", panoptic_seg=np.zeros((2, 2), np.int32), segments_info="[]")
    d2 = {"format": "detectron2", "path": "pred.npz", "vocabulary": "vocab.txt"}
    with applied(InputPolicy(max_pixels=3)):
        expect_error("too_many_pixels", d2, tmp_path)
    (tmp_path / "vocab.txt").unlink()
    fifo(tmp_path / "vocab.txt")
    expect_error("not_a_file", d2, tmp_path)


# --- detectron2 npz -----------------------------------------------------------------------------------
def test_detectron2_round_trip(tmp_path, taxonomy):
    result = read_segmentation(write_d2(tmp_path), tmp_path, (4, 6), taxonomy, 255)
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, 255))
    assert result.unmapped == {"flux capacitor": 5}


def test_detectron2_object_array_needs_trust(tmp_path, taxonomy):
    seg = write_d2(tmp_path, object_array=True)
    err = expect_error("untrusted_pickle", seg, tmp_path)
    assert err.path.endswith("pred.npz") and "json" in err.hint
    result = read_segmentation(seg, tmp_path, (4, 6), taxonomy, 255, trust_pickle=True)
    np.testing.assert_array_equal(result.classes, expected_classes(IDS, 255))


def test_detectron2_bad_inputs(tmp_path):
    expect_error("unknown_category", write_d2(tmp_path, vocab=VOCAB[:3]), tmp_path)
    expect_error("unknown_segment", write_d2(tmp_path, info=[{"id": 1, "category_id": 0}]), tmp_path)
    expect_error("aspect_mismatch", write_d2(tmp_path), tmp_path, image_hw=(5, 6))
    seg = write_d2(tmp_path)
    np.savez(tmp_path / "pred.npz", panoptic_seg=IDS)
    expect_error("unreadable_segmentation", seg, tmp_path)
    np.savez(tmp_path / "pred.npz", panoptic_seg=IDS.astype(np.float32), segments_info="[]")
    expect_error("bad_shape", seg, tmp_path)
    np.savez(tmp_path / "pred.npz", panoptic_seg=IDS, segments_info="[{\"id\": 1}]")
    expect_error("unreadable_segmentation", seg, tmp_path)
    (tmp_path / "pred.npz").write_bytes(b"\x80\x04garbage")
    expect_error("unreadable_segmentation", seg, tmp_path)
    expect_error("missing_segmentation", {**seg, "vocabulary": "none.txt"}, tmp_path)
    (tmp_path / "vocab.txt").write_text("sky\n\nperson\n")
    expect_error("bad_vocabulary", seg, tmp_path)


# --- semantic index PNG -------------------------------------------------------------------------------
SEMANTIC = np.array([[0, 1, 1, 2], [2, 3, 3, 0], [1, 1, 2, 2]], dtype=np.uint8)


def write_semantic(tmp_path, array, base, vocab=("wall", "sky", "tree"), mode=None):
    (tmp_path / "vocab.txt").write_text("\n".join(vocab) + "\n")
    if mode == "P":
        image = Image.fromarray(array, mode="P")
        image.putpalette([(7 * i) % 256 for i in range(768)])
        image.save(tmp_path / "sem.png")
    else:
        cv2.imwrite(str(tmp_path / "sem.png"), array)
    return {"format": "semantic", "path": "sem.png", "vocabulary": "vocab.txt", "index_base": base}


@pytest.mark.parametrize("mode", [None, "P"])
def test_semantic_index_base_1(tmp_path, taxonomy, mode):
    seg = write_semantic(tmp_path, SEMANTIC, 1, mode=mode)
    result = read_segmentation(seg, tmp_path, (3, 4), taxonomy, 255)
    lut = np.array([255, 1, 0, 3], np.uint8)           # 0 void, 1 wall, 2 sky, 3 tree
    np.testing.assert_array_equal(result.classes, lut[SEMANTIC])
    assert result.unmapped == {}


def test_semantic_index_base_0_sixteen_bit(tmp_path, taxonomy):
    array = np.where(SEMANTIC == 3, 255, SEMANTIC).astype(np.uint16)   # 0 wall, 1 sky, 2 flux, 255 void
    seg = write_semantic(tmp_path, array, 0, vocab=("wall", "sky", "flux capacitor"))
    result = read_segmentation(seg, tmp_path, (6, 8), taxonomy, 2)
    expected = np.select([array == 0, array == 1, array == 2], [1, 0, 2], 255).astype(np.uint8)
    np.testing.assert_array_equal(result.classes, expected.repeat(2, 0).repeat(2, 1))
    assert result.unmapped == {"flux capacitor": 4 * int((array == 2).sum())}


def test_semantic_bad_inputs(tmp_path):
    seg = write_semantic(tmp_path, SEMANTIC, 1, vocab=("wall", "sky"))
    err = expect_error("vocabulary_length", seg, tmp_path, image_hw=(3, 4))
    assert "[3]" in err.message and err.path.endswith("sem.png")
    seg = write_semantic(tmp_path, SEMANTIC, 0, vocab=("wall", "sky", "tree"))
    expect_error("vocabulary_length", seg, tmp_path, image_hw=(3, 4))    # index 3 with base 0
    expect_error("bad_segmentation_entry", {**seg, "index_base": 2}, tmp_path, image_hw=(3, 4))
    colour = np.stack([SEMANTIC, SEMANTIC * 2, SEMANTIC], axis=-1)
    cv2.imwrite(str(tmp_path / "sem.png"), colour)
    expect_error("unreadable_segmentation", seg, tmp_path, image_hw=(3, 4))
    (tmp_path / "sem.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    expect_error("unreadable_segmentation", seg, tmp_path, image_hw=(3, 4))


@pytest.mark.parametrize("blocky", [True, False])
def test_compact_matches_unique(blocky):
    rng = np.random.default_rng(0)
    ids = rng.integers(0, 2**24, (8, 10)).repeat(4, 0).repeat(4, 1) if blocky else rng.integers(-3, 9, (32, 40))
    uniq, index = seg_module._compact(ids)
    expected_uniq, inverse = np.unique(ids, return_inverse=True)
    np.testing.assert_array_equal(uniq, expected_uniq)
    np.testing.assert_array_equal(index, inverse.reshape(ids.shape))
    assert index.dtype == np.int32


def test_unknown_format(tmp_path):
    expect_error("bad_segmentation_entry", {"format": "cityscapes", "path": "x.png"}, tmp_path)
    expect_error("bad_segmentation_entry", None, tmp_path)


def test_reads_the_demo_datasets_panoptic_output(tmp_path, taxonomy):
    from labelgen.demo.dataset import make_demo_dataset

    demo = make_demo_dataset(tmp_path, n_scenes=1, n_images=1, size=(24, 32))
    image = demo.images[0]
    seg = {"format": "coco_panoptic", "path": image.segmentation, "json": demo.segmentation_json[image.scene]}
    result = read_segmentation(seg, tmp_path, (24, 32), taxonomy, 255)
    assert result.classes.shape == (24, 32) and result.unmapped == {}
    assert set(np.unique(result.classes)) <= {0, 1, 2, 3}
