"""A run's timings (report.json "timings") in words: the wall-clock phases, which add up to the run's wall time,
and the shard stages' worker time, which overlaps them."""
from __future__ import annotations

# report.json key -> what the shard stage timed (worker time)
WORKER_STAGES = (("load_s", "reading the inputs"), ("label_s", "computing the labels"),
                 ("write_s", "encoding and writing the shards"))


def phases(timings: dict) -> list[tuple[str, float]] | None:
    """The run's wall time cut into phases that follow each other and add up to wall_s: indexing (the workers
    start meanwhile), waiting for the workers after it, labelling, and the rest (building the shard tasks,
    checking the shards written). None when a timing is missing (an older run)."""
    try:
        index_s, ready_s, labelling_s, wall_s = (float(timings[key]) for key in
                                                 ("index_s", "start_up_s", "labelling_s", "wall_s"))
    except (KeyError, TypeError, ValueError):
        return None
    started = max(index_s, ready_s)
    return [("indexing the input (the workers start meanwhile)", index_s),
            ("waiting for the workers after indexing", started - index_s),
            ("labelling: first shard task submitted to last result", labelling_s),
            ("the rest: building the shard tasks, checking the shards written",
             max(0.0, wall_s - started - labelling_s)),
            ("run wall time (before index.json and the report)", wall_s)]


def worker_stages(timings: dict) -> list[tuple[str, float]]:
    """(label, seconds) of the shard stages, summed over the shards this run built: worker time, several
    workers at once and overlapping each other (the next batch is read while one is labelled)."""
    return [(label, float(timings[key])) for key, label in WORKER_STAGES if key in timings]
