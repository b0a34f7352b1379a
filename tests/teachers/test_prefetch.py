"""The next forward's inputs prepared in a background thread while the current forward runs (prefetch.py),
and the shards it gives equal to preparing each forward's inputs in turn."""
import contextlib
import threading

import numpy as np
import pytest
import torch

from labelgen.io.sample import RawSample
from labelgen.taxonomy import default_taxonomy
from labelgen.teachers import stage as stage_module
from labelgen.teachers.prefetch import Prefetch
from labelgen.teachers.registry import resolve_teacher
from labelgen.teachers.stage import TeacherStage, run_teachers
from labelgen.teachers.teacher_section import SegmentationTeacherConfig

from .test_mask2former import scene


def raw(image) -> RawSample:
    return RawSample(name=f"s{id(image)}", image=image, K=np.eye(3), depth=None, sources={"image": "x.jpg"})


def test_the_next_preparation_runs_in_another_thread_while_the_current_forward_runs():
    events, forward_started, prepared_ahead = [], threading.Event(), threading.Event()

    def prepare(images):
        events.append(("prepare", int(images[0, 0, 0, 0]), threading.current_thread().name))
        if int(images[0, 0, 0, 0]) == 1:   # the second forward's inputs: made while the first forward runs
            assert forward_started.wait(5)
            prepared_ahead.set()
        return int(images[0, 0, 0, 0])

    chunks = [[raw(np.full((2, 2, 3), k, np.uint8))] for k in range(3)]
    with Prefetch(prepare, chunks) as prefetch:
        assert prefetch.take(chunks[0]) == 0
        forward_started.set()          # "the forward" of chunk 0 runs here, in this thread
        assert prepared_ahead.wait(5), "the next forward's inputs were not prepared during this one"
        assert [prefetch.take(chunk) for chunk in chunks[1:]] == [1, 2]
    assert {thread for _, _, thread in events} == {"labelgen-teacher-prefetch_0"}


def test_a_chunk_out_of_plan_is_prepared_in_the_calling_thread_and_the_plan_goes_on():
    threads = []

    def prepare(images):
        threads.append(threading.current_thread().name)
        return images.shape[0]

    planned = [[raw(np.zeros((2, 2, 3), np.uint8))] for _ in range(2)]
    with Prefetch(prepare, planned) as prefetch:
        assert prefetch.take([raw(np.zeros((2, 2, 3), np.uint8))]) == 1   # not planned: prepared here
        assert threads[-1] == threading.current_thread().name
        assert prefetch.take(planned[0]) == 1 and prefetch.take(planned[1]) == 1


def test_after_forwards_made_without_it_the_prefetch_goes_on_from_the_next_planned_chunk():
    """A batch that failed as a whole is retried sample by sample without the prefetch: the forwards after it
    are still prepared ahead, in the prefetch's thread (not one by one in the forward's)."""
    threads = {}

    def prepare(images):
        threads.setdefault(int(images[0, 0, 0, 0]), []).append(threading.current_thread().name)
        return int(images[0, 0, 0, 0])

    plan = [[raw(np.full((2, 2, 3), k, np.uint8))] for k in range(5)]
    with Prefetch(prepare, plan) as prefetch:
        assert prefetch.take(plan[0]) == 0          # batch (0, 1) fails in its first forward: 1 is passed over
        assert [prefetch.take(chunk) for chunk in plan[2:]] == [2, 3, 4]
    here = threading.current_thread().name
    assert all(names == ["labelgen-teacher-prefetch_0"] for k, names in threads.items() if k != 1), threads
    assert all(here not in names for names in threads.values())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_on_cuda_the_inputs_are_prepared_on_the_stream_of_the_forwards_thread():
    seen = []

    def prepare(images):
        seen.append(torch.cuda.current_stream())
        return torch.from_numpy(images).cuda(non_blocking=True).float().sum()

    stream, chunks = torch.cuda.Stream(), [[raw(np.full((64, 64, 3), k, np.uint8))] for k in (3, 5)]
    with torch.cuda.stream(stream), Prefetch(prepare, chunks, "cuda") as prefetch:
        assert [prefetch.take(chunk).item() for chunk in chunks] == [k * 64 * 64 * 3 for k in (3, 5)]
    assert len(seen) == 2 and all(s == stream for s in seen)


def test_a_preparation_s_error_is_raised_by_take():
    def prepare(images):
        raise RuntimeError("device lost")

    chunk = [raw(np.zeros((2, 2, 3), np.uint8))]
    with Prefetch(prepare, [chunk]) as prefetch, pytest.raises(RuntimeError, match="device lost"):
        prefetch.take(chunk)


def segmentation(mask2former_checkpoint, images) -> list[np.ndarray]:
    """The class maps run_teachers gives the tiny Mask2Former's segmentation of `images`, in batches of 2."""
    cfg = SegmentationTeacherConfig(model="mask2former", checkpoint=str(mask2former_checkpoint[0]), batch_size=2,
                                    threshold=0.5, overlap_mask_area_threshold=0.0)
    stage = TeacherStage((resolve_teacher("segmentation", cfg, allow_download=False),))
    raws = [raw(image) for image in images]
    done, _ = run_teachers(raws, stage, "cpu", taxonomy=default_taxonomy(), unknown_class=1,
                           fail=lambda err, sample: pytest.fail(str(err)))
    return [sample.classes for sample in done]


def test_segmentation_with_the_prefetch_is_the_one_prepared_forward_by_forward(mask2former_checkpoint, monkeypatch):
    images = [scene(), scene()[::-1].copy(), scene()[:, ::-1].copy(), np.roll(scene(), 7, axis=1)]
    prefetched = segmentation(mask2former_checkpoint, images)
    monkeypatch.setattr(stage_module.Prefetch, "of", staticmethod(lambda *args: contextlib.nullcontext(None)))
    inline = segmentation(mask2former_checkpoint, images)
    assert len(prefetched) == 4 and len({c.tobytes() for c in prefetched}) > 1
    for a, b in zip(prefetched, inline):
        np.testing.assert_array_equal(a, b)
