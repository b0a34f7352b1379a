import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from labelgen.errors import ConfigError
from labelgen.io.segmentation import classify_label_map, read_segmentation
from labelgen.taxonomy import default_taxonomy
from labelgen.teachers.mask2former import Mask2FormerSegmentation, load_mask2former
from labelgen.teachers.registry import loaded_teacher, resolve_teacher
from labelgen.teachers.teacher_section import SegmentationTeacherConfig

from .tiny import CATEGORY_NAMES

# random weights give overlapping masks: no overlap threshold, so their segments survive
CONFIG = SegmentationTeacherConfig(model="mask2former", threshold=0.5, overlap_mask_area_threshold=0.0)


def scene(hw=(48, 64)):
    """Two flat halves (sky-blue above, grey below) with a red block: structure a panoptic model splits."""
    image = np.zeros((*hw, 3), np.uint8)
    image[: hw[0] // 2] = (120, 170, 230)
    image[hw[0] // 2:] = (90, 90, 90)
    image[hw[0] // 2:, hw[1] // 4: hw[1] // 2] = (200, 30, 30)
    return image


def test_the_checkpoint_loads_through_the_registry_and_predicts_segments(mask2former_checkpoint):
    folder, _model = mask2former_checkpoint
    teacher = resolve_teacher("segmentation", replace(CONFIG, checkpoint=str(folder)), allow_download=False)
    loaded = loaded_teacher(teacher, "cpu")
    assert loaded.id2label == dict(enumerate(CATEGORY_NAMES))
    out = loaded.predict(np.stack([scene(), scene()[::-1].copy()]))
    assert len(out) == 2 and out[0]["ids"].shape == (48, 64)
    assert set(np.unique(out[0]["ids"])) - {0} <= set(out[0]["names"]) and out[0]["names"]
    assert set(out[0]["names"].values()) <= set(CATEGORY_NAMES)


def test_panoptic_output_written_as_coco_panoptic_reads_back_as_the_same_class_map(mask2former_checkpoint, tmp_path):
    """The segmenter's result as a COCO-panoptic PNG (id = R + 256 G + 256^2 B) + JSON (category_id = the
    contiguous label_id, categories = id2label) read by labelgen's reader = the in-run classes."""
    folder, _ = mask2former_checkpoint
    teacher = Mask2FormerSegmentation(CONFIG, folder, "cpu")
    image = scene()
    result = teacher.panoptic(image[None])[0]
    assert result.segments, "the tiny model found no segment"
    ids = result.ids.astype(np.int64)
    rgb = np.stack([ids % 256, ids // 256 % 256, ids // 65536], axis=-1).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "img.png"), rgb[..., ::-1])
    (tmp_path / "panoptic.json").write_text(json.dumps({
        "categories": [{"id": k, "name": name} for k, name in teacher.id2label.items()],
        "annotations": [{"file_name": "img.png", "segments_info": [
            {"id": segment, "category_id": label} for segment, label in result.segments.items()]}]}))
    taxonomy = default_taxonomy()
    from_files = read_segmentation({"format": "coco_panoptic", "path": "img.png", "json": "panoptic.json"},
                                   tmp_path, image.shape[:2], taxonomy, 1)
    in_run = teacher.predict(image[None])[0]
    classes = classify_label_map(in_run["ids"], in_run["names"], image.shape[:2], taxonomy, 1, path="img.jpg")
    np.testing.assert_array_equal(from_files.classes, classes.classes)
    assert from_files.unmapped == classes.unmapped
    assert len(np.unique(classes.classes)) > 1


def test_missing_and_unexpected_weights_are_errors_naming_them(mask2former_checkpoint, tmp_path):
    from safetensors.torch import load_file, save_file

    folder, _ = mask2former_checkpoint
    bad = tmp_path / "bad"
    bad.mkdir()
    for member in folder.iterdir():
        (bad / member.name).write_bytes(member.read_bytes())
    weights = load_file(bad / "model.safetensors")
    dropped = next(k for k in weights if k.startswith("class_predictor"))
    del weights[dropped]
    weights["surplus.weight"] = weights[next(iter(weights))].clone()
    save_file(weights, bad / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(ConfigError, match="missing key") as err:
        load_mask2former(bad, "cpu")
    assert dropped in err.value.message and "surplus.weight" in err.value.message
    assert err.value.kind == "checkpoint_mismatch"


def test_a_folder_that_is_no_checkpoint_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not a Mask2Former checkpoint"):
        load_mask2former(tmp_path, "cpu")
    with pytest.raises(ConfigError, match="needs teachers.segmentation.checkpoint"):
        Mask2FormerSegmentation(CONFIG, None, "cpu")
