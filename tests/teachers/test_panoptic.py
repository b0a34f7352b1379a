"""labelgen's panoptic post-processing against transformers' post_process_panoptic_segmentation on the same
query outputs: the same segment map and segments (on the CPU bit for bit), except where panoptic.py says."""
from dataclasses import replace

import numpy as np
import pytest
import torch

from labelgen.teachers.mask2former import Mask2FormerSegmentation
from labelgen.teachers.panoptic import PanopticSettings, panoptic_segments
from labelgen.teachers.teacher_section import SegmentationTeacherConfig

from .test_mask2former import scene

TARGET = (20, 28)


class Outputs:
    """What post_process_panoptic_segmentation reads of a model's output."""

    def __init__(self, class_logits, mask_logits):
        self.class_queries_logits, self.masks_queries_logits = class_logits, mask_logits


def transformers_result(processor, class_logits, mask_logits, target_hw, settings: PanopticSettings):
    """transformers' result per image as (ids int32 with its -1 void as 0, [(segment id, label id)] in order)."""
    results = processor.post_process_panoptic_segmentation(
        Outputs(class_logits.clone(), mask_logits.clone()), threshold=settings.threshold,
        mask_threshold=settings.mask_threshold, overlap_mask_area_threshold=settings.overlap_mask_area_threshold,
        label_ids_to_fuse=set(settings.label_ids_to_fuse), target_sizes=[target_hw] * len(class_logits))
    return [(np.maximum(result["segmentation"].numpy(), 0).astype(np.int32),
             [(s["id"], s["label_id"]) for s in result["segments_info"]]) for result in results]


def assert_same(processor, class_logits, mask_logits, target_hw, settings):
    """Both post-processings agree; returns labelgen's results."""
    ours = panoptic_segments(class_logits, mask_logits, target_hw, settings)
    theirs = transformers_result(processor, class_logits, mask_logits, target_hw, settings)
    for k, (result, (ids, segments)) in enumerate(zip(ours, theirs)):
        np.testing.assert_array_equal(result.ids, ids, err_msg=f"image {k}")
        assert result.ids.dtype == np.int32 and result.ids.shape == tuple(target_hw)
        assert result.segments == dict(segments), f"image {k}"   # a fused entry repeats there, not here
    return ours


@pytest.fixture(scope="module")
def teacher(mask2former_checkpoint):
    config = SegmentationTeacherConfig(model="mask2former")
    return Mask2FormerSegmentation(config, mask2former_checkpoint[0], "cpu")


def model_outputs(teacher, images):
    inputs = teacher.processor(images=list(images), return_tensors="pt")
    with torch.inference_mode():
        outputs = teacher.model(**inputs)
    return outputs.class_queries_logits, outputs.masks_queries_logits


@pytest.mark.parametrize("settings", [PanopticSettings(0.5, 0.5, 0.0), PanopticSettings(0.5, 0.5, 0.8),
                                      PanopticSettings(0.9, 0.5, 0.5), PanopticSettings(0.5, 0.5, 0.8, frozenset({5}))])
def test_the_tiny_model_s_outputs_give_transformers_segments(teacher, settings):
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    images = np.stack([scene(), scene()[::-1], noise, (scene() // 2 + noise // 2)]).astype(np.uint8)
    class_logits, mask_logits = model_outputs(teacher, images)
    ours = assert_same(teacher.processor, class_logits, mask_logits, images.shape[1:3], settings)
    assert sum(len(result.segments) for result in ours) >= 4, "the tiny model found too few segments to compare"


# --- crafted query outputs: 4 queries over 3 classes + "no object", masks 8 x 8 -----------------------------
def crafted(labels, scores, masks):
    """class logits making query k predict labels[k] with softmax score scores[k]; mask logits as given."""
    n_classes = 4
    logits = torch.zeros((1, len(labels), n_classes))
    for k, (label, score) in enumerate(zip(labels, scores)):
        logits[0, k, label] = float(np.log(score / (1 - score) * (n_classes - 1)))
    return logits, torch.stack([torch.as_tensor(m, dtype=torch.float32) for m in masks])[None]


def block(rows, cols, inside=8.0, outside=-8.0):
    mask = np.full((8, 8), outside, np.float32)
    mask[rows, cols] = inside
    return mask


NO_OBJECT = 3


def test_no_kept_query_gives_an_all_void_map(teacher):
    logits, masks = crafted([NO_OBJECT, 1, NO_OBJECT, 2], [0.99, 0.3, 0.99, 0.5],
                            [block(slice(None), slice(None))] * 4)
    settings = PanopticSettings(threshold=0.8)
    [result] = assert_same(teacher.processor, logits, masks, TARGET, settings)
    assert result.segments == {} and not result.ids.any()
    [(theirs, _)] = transformers_result(teacher.processor, logits, masks, TARGET, settings)
    assert not theirs.any()


def test_a_query_that_wins_little_of_its_mask_is_dropped_by_the_overlap_threshold(teacher):
    everywhere_but_a_corner = block(slice(None), slice(None))
    everywhere_but_a_corner[:2, :2] = -8.0
    left_half = block(slice(None), slice(0, 4))
    logits, masks = crafted([0, 1, NO_OBJECT, NO_OBJECT], [0.99, 0.9, 0.99, 0.99],
                            [everywhere_but_a_corner, left_half, left_half, left_half])
    [dropped] = assert_same(teacher.processor, logits, masks, TARGET, PanopticSettings(0.8, 0.5, 0.8))
    assert dropped.segments == {1: 0} and set(np.unique(dropped.ids)) == {0, 1}   # the corner is void
    [kept] = assert_same(teacher.processor, logits, masks, TARGET, PanopticSettings(0.8, 0.5, 0.0))
    assert kept.segments == {1: 0, 2: 1} and (kept.ids == 2).sum() > 0


def test_queries_of_a_fused_stuff_class_share_one_segment(teacher):
    logits, masks = crafted([1, 2, 1, NO_OBJECT], [0.95, 0.95, 0.95, 0.99],
                            [block(slice(0, 3), slice(None)), block(slice(3, 5), slice(None)),
                             block(slice(5, 8), slice(None)), block(slice(None), slice(None))])
    [fused] = assert_same(teacher.processor, logits, masks, TARGET, PanopticSettings(0.8, 0.5, 0.8, frozenset({1})))
    assert fused.segments == {1: 1, 2: 2} and set(np.unique(fused.ids)) == {1, 2}
    assert (fused.ids[0] == 1).all() and (fused.ids[-1] == 1).all()
    [apart] = assert_same(teacher.processor, logits, masks, TARGET, PanopticSettings(0.8, 0.5, 0.8))
    assert apart.segments == {1: 1, 2: 2, 3: 1}


def test_a_new_segment_after_a_fused_one_gets_a_new_id_where_transformers_reuses_one(teacher):
    """transformers sets its id counter back to the fused segment's id, so the next new segment takes an id
    in use (here 2: both the class-2 band and the class-0 band); labelgen counts on (3)."""
    logits, masks = crafted([1, 2, 1, 0], [0.95, 0.95, 0.95, 0.95],
                            [block(slice(0, 2), slice(None)), block(slice(2, 4), slice(None)),
                             block(slice(4, 6), slice(None)), block(slice(6, 8), slice(None))])
    settings = PanopticSettings(0.8, 0.5, 0.8, frozenset({1}))
    [ours] = panoptic_segments(logits, masks, TARGET, settings)
    [(theirs, segments)] = transformers_result(teacher.processor, logits, masks, TARGET, settings)
    assert segments == [(1, 1), (2, 2), (1, 1), (2, 0)]
    assert ours.segments == {1: 1, 2: 2, 3: 0}
    np.testing.assert_array_equal(np.where(ours.ids == 3, 2, ours.ids), theirs)  # the same pixels otherwise


def test_the_teacher_s_settings_reach_the_post_processing(mask2former_checkpoint):
    strict = Mask2FormerSegmentation(replace(SegmentationTeacherConfig(model="mask2former"), threshold=1.0),
                                     mask2former_checkpoint[0], "cpu")
    assert strict.settings == PanopticSettings(1.0, 0.5, 0.8)
    assert all(not out["names"] and not out["ids"].any() for out in strict.predict(np.stack([scene()])))
