"""A user teacher's outputs are checked before they are used or cached: whatever breaks the interface (what
predict returns, segment ids that do not fit int32, normals no pixel can use) fails its sample as
bad_teacher_output naming the teacher, never as a labelgen bug (internal_error) and never silently."""
import sys

import numpy as np
import pytest

from labelgen.engine.records import Failure

from .test_stage import raws, stage, teach

BAD_TEACHERS = '''
import numpy as np

class Returns:
    """predict returns what the class attribute OUTPUT makes of the images."""
    def __init__(self, config, checkpoint, device):
        pass
    def predict(self, images):
        return OUTPUT(images)

def normals_of(value):
    return lambda images: [{"normals": np.full((*image.shape[:2], 3), value, np.float32)} for image in images]

def segments_of(ids, names):
    return lambda images: [{"ids": np.full(image.shape[:2], ids[0], np.int64) if len(ids) == 1 else
                            np.resize(np.asarray(ids), image.shape[:2]), "names": names} for image in images]

def raising(images):
    raise RuntimeError("the teacher's own bug\\nwith a second line")

OUTPUT = None
'''


@pytest.fixture
def bad_teacher(tmp_path, monkeypatch):
    """The module of Returns; set its OUTPUT to what predict should return. (The models loaded in this
    process are forgotten: each test's Returns must be of its own import of the module.)"""
    from labelgen.teachers.registry import _load_once

    _load_once.cache_clear()
    (tmp_path / "bad_teachers_mod.py").write_text(BAD_TEACHERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    import bad_teachers_mod

    yield bad_teachers_mod
    sys.modules.pop("bad_teachers_mod", None)


def failures_of(module, role: str, output, tmp_path=None):
    """(kept samples, failures) of 2 samples through a Returns teacher in `role` giving `output`."""
    module.OUTPUT = output
    kept, _report, failures = teach(raws((0, 0)), stage(module.__name__, **{role: "Returns"}, cache=tmp_path))
    return kept, failures


def assert_bad_output(failures, n: int, *words):
    assert len(failures) == n
    for _name, error in failures:
        record = Failure.of(error, "s", "s.jpg", 0)
        assert record.kind == "bad_teacher_output", record
        assert "teachers." in record.message and "bad_teachers_mod:Returns" in record.message
        assert "\n" not in record.message
        for word in words:
            assert word in record.message, record.message


@pytest.mark.parametrize("output, words", [
    (lambda images: None, ["NoneType from predict()"]),
    (lambda images: ({"normals": None} for _ in images), ["generator from predict()"]),
    (lambda images: {"normals": np.zeros((8, 10, 3))}, ["dict from predict()"]),
    (lambda images: [None for _ in images], ["a NoneType for an image"]),
    (lambda images: [{"normals": 1.0} for _ in images], ["not float (8, 10, 3)"]),
    ("raising", ["raised RuntimeError: the teacher's own bug"]),
])
def test_a_user_teacher_breaking_the_interface_is_bad_teacher_output_naming_it(bad_teacher, output, words):
    kept, failures = failures_of(bad_teacher, "normals", bad_teacher.raising if output == "raising" else output)
    assert kept == []
    assert_bad_output(failures, 2, *words)


@pytest.mark.parametrize("ids, names", [
    ([1, 2**32 + 1], {1: "road", 2**32 + 1: "sky"}),     # int64 ids that int32 would alias onto 1
    ([1, 2**32 + 1], {1: "road"}),
    ([-2**31 - 1], {}),
    ([1], {2**40: "road", 1: "sky"}),
])
def test_segment_ids_outside_int32_are_refused_not_aliased(bad_teacher, ids, names):
    kept, failures = failures_of(bad_teacher, "segmentation", bad_teacher.segments_of(ids, names))
    assert kept == []
    assert_bad_output(failures, 2, "outside int32")


def test_segment_ids_at_the_ends_of_int32_are_kept(bad_teacher):
    top = 2**31 - 1
    kept, failures = failures_of(bad_teacher, "segmentation", bad_teacher.segments_of([1, top], {1: "road", top: "sky"}))
    assert failures == [] and len(kept) == 2


def test_segment_names_keyed_by_other_than_integer_ids_are_refused(bad_teacher):
    _, failures = failures_of(bad_teacher, "segmentation", bad_teacher.segments_of([1], {"1": "road"}))
    assert_bad_output(failures, 2, "keys are not all integer")


@pytest.mark.parametrize("value, words", [(np.nan, "80 unusable pixel(s) of 80"), (1e6, "beyond float16's range"),
                                          (1e-6, "shorter than 0.5"), (np.inf, "unusable"), (0.1, "unusable"),
                                          (0.0, "no normal on any pixel"), (1e-9, "no normal on any pixel")])
def test_normals_that_no_pixel_can_use_fail_the_sample_naming_the_teacher(bad_teacher, value, words, tmp_path):
    kept, failures = failures_of(bad_teacher, "normals", bad_teacher.normals_of(value), tmp_path)
    assert kept == []
    assert_bad_output(failures, 2, words)
    assert list(tmp_path.rglob("*.npz")) == []   # nothing unusable is cached


def test_normals_with_some_unusable_pixels_fail_too_and_good_ones_pass(bad_teacher):
    def some_nan(images):
        normals = np.tile(np.float32([0, 0, -1]), (*images.shape[1:3], 1))
        normals[0, 0] = np.nan
        return [{"normals": normals} for _ in images]

    _, failures = failures_of(bad_teacher, "normals", some_nan)
    assert_bad_output(failures, 2, "1 unusable pixel(s)")

    def half_without(images):
        normals = np.tile(np.float32([0, 0, -1]), (*images.shape[1:3], 1))
        normals[: images.shape[1] // 2] = 0.0
        return [{"normals": normals} for _ in images]

    kept, failures = failures_of(bad_teacher, "normals", half_without)
    assert failures == [] and len(kept) == 2


def test_running_out_of_memory_is_not_blamed_on_the_teacher(bad_teacher):
    def out_of_memory(images):
        raise MemoryError("cannot allocate")

    _, failures = failures_of(bad_teacher, "normals", out_of_memory)
    assert [Failure.of(err, "s", "s.jpg", 0).kind for _, err in failures] == ["internal_error"] * 2


def test_a_built_in_teacher_that_raises_is_labelgen_s_error_not_bad_output(moge_checkpoint, monkeypatch):
    from labelgen.teachers.registry import loaded_teacher, resolve_teacher
    from labelgen.teachers.stage import TeacherStage
    from labelgen.teachers.teacher_section import NormalsTeacherConfig

    teacher = resolve_teacher("normals", NormalsTeacherConfig(model="moge", checkpoint=str(moge_checkpoint[0]),
                                                              num_tokens=64), allow_download=False)

    def broken(images, K=None):
        raise RuntimeError("a labelgen bug")

    monkeypatch.setattr(loaded_teacher(teacher, "cpu"), "predict", broken)
    _, _, failures = teach(raws((0, 0)), TeacherStage((teacher,)))
    records = [Failure.of(err, "s", "s.jpg", 0) for _, err in failures]
    assert [(r.kind, r.message) for r in records] == [("internal_error", "a labelgen bug")] * 2
