import pytest

from labelgen.report.timings import phases, worker_stages


@pytest.mark.parametrize("index_s, ready_s", [(5.19, 45.34), (7.0, 4.2)])
def test_the_phases_follow_each_other_and_add_up_to_the_wall_time(index_s, ready_s):
    timings = {"index_s": index_s, "start_up_s": ready_s, "labelling_s": 1.2, "wall_s": max(index_s, ready_s) + 1.3}
    rows = phases(timings)
    *parts, (total_label, total) = rows
    assert total_label.startswith("run wall time") and total == timings["wall_s"]
    assert sum(seconds for _, seconds in parts) == pytest.approx(total)
    assert all(seconds >= 0 for _, seconds in parts)
    assert dict(parts)["waiting for the workers after indexing"] == pytest.approx(max(0.0, ready_s - index_s))


def test_an_older_report_has_no_phases_and_stages_are_named_in_words():
    assert phases({"wall_s": 3.0}) is None
    assert worker_stages({"load_s": 1.0, "write_s": 0.5}) == [("reading the inputs", 1.0),
                                                              ("encoding and writing the shards", 0.5)]
