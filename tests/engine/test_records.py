"""The shard task's records: stage timings, failures, final errors (markers: tests/engine/stages/test_markers.py)."""
import logging

from labelgen.engine.ownership import Superseded
from labelgen.engine.records import Failure, FinalError, Labelled, StageTimings
from labelgen.errors import InputError, InternalError


def test_stage_timings_add_up_and_an_untimed_stage_counts_zero():
    total = StageTimings(1.0, 2.0, 3.0, 4.0) + StageTimings(load_s=0.5).writing(0.25)
    assert total == StageTimings(load_s=1.5, teacher_s=2.0, label_s=3.0, write_s=4.25)
    assert list(total.to_json()) == ["load_s", "teacher_s", "label_s", "write_s"]
    assert StageTimings.from_json({"load_s": 1.0, "label_s": 2.0, "write_s": 3.0}) == StageTimings(1.0, 0.0, 2.0, 3.0)


def test_a_sample_s_failure_names_its_image_when_the_error_names_no_file():
    failure = Failure.of(InputError("no pixels"), "a", "images/a.jpg", 3)
    assert failure.to_json() == {"kind": "bad_input", "error": "InputError", "message": "no pixels",
                                 "path": "images/a.jpg", "hint": None, "name": "a", "shard": 3}
    assert Failure.from_json(failure.to_json()) == failure
    assert Failure.of(InputError("no pixels", path="depth/a.h5"), "a", "images/a.jpg", 3).path == "depth/a.h5"


def test_an_unexpected_error_is_an_internal_error_whose_traceback_is_logged(caplog):
    try:
        raise MemoryError("cannot allocate")
    except MemoryError as err:
        with caplog.at_level(logging.ERROR, logger="labelgen.engine"):
            failure = Failure.of(err, "a", "images/a.jpg", 0)
    assert (failure.kind, failure.error, failure.message) == ("internal_error", "MemoryError", "cannot allocate")
    assert "run.log" in failure.hint and "Traceback" in caplog.text and "unexpected error on a" in caplog.text


def test_a_shard_is_redone_by_a_rerun_only_after_a_failure_not_of_its_input():
    bad_input = Failure.of(InputError("no pixels"), "a", "a.jpg", 0)
    bug = Failure.of(InternalError("a bug"), "b", "b.jpg", 0)
    assert not Labelled(failures=(bad_input,)).retry and Labelled(failures=(bad_input, bug)).retry


def test_a_final_error_keeps_the_error_s_record():
    final = FinalError.of(Superseded("run a has ended", path="/out", hint="rerun"))
    assert (final.kind, final.error, final.message, final.path, final.hint) == (
        "superseded", "Superseded", "run a has ended", "/out", "rerun")
