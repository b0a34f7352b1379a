"""Run statistics gathered while a shard is written: class pixel counts, unmapped names, the s* histogram."""
from __future__ import annotations

import numba
import numpy as np

from ..spec import CLASS_KEYS

STABILITY_BINS = 20


class ShardStats:
    """Class pixel counts, unmapped names and the stability histogram of the samples written."""

    def __init__(self):
        self.class_pixels = dict.fromkeys(CLASS_KEYS.values(), 0)
        self.unmapped: dict[str, int] = {}
        self.stability = np.zeros(STABILITY_BINS, np.int64)

    def add(self, sample: dict) -> None:
        from ..fields import FIELDS  # the label ops it imports are loaded where samples are made, not here

        counts = np.zeros(256, np.int64)
        _count(np.ascontiguousarray(sample["semantic"]).reshape(-1),
               np.ascontiguousarray(sample["stability"]).reshape(-1),
               np.ascontiguousarray(sample[FIELDS["stability"].valid]).reshape(-1), counts, self.stability)
        for value, key in CLASS_KEYS.items():
            self.class_pixels[key] += int(counts[value])
        for name, pixels in sample["unmapped"].items():
            self.unmapped[name] = self.unmapped.get(name, 0) + int(pixels)

    def merge(self, labelled) -> None:
        """Add the statistics of other samples: a records.Labelled (of another part of the shard, or another
        shard's marker), whose fields to_marker made."""
        for key, pixels in labelled.class_pixels.items():
            self.class_pixels[key] += pixels
        for name, pixels in labelled.unmapped.items():
            self.unmapped[name] = self.unmapped.get(name, 0) + pixels
        self.stability += np.asarray(labelled.stability_counts, np.int64)

    def to_marker(self) -> dict:
        """The statistics fields of a records.Labelled."""
        return {"class_pixels": dict(self.class_pixels), "unmapped": dict(self.unmapped),
                "stability_counts": tuple(self.stability.tolist())}


@numba.njit(cache=True, nogil=True)
def _count(semantic, stability, valid, class_counts, stability_hist):
    """One pass: class pixel counts and the histogram of valid s* over [0, 1] (np.histogram would make several passes and temporaries)."""
    bins = stability_hist.size
    for i in range(semantic.size):
        class_counts[semantic[i]] += 1
        if valid[i]:
            stability_hist[min(max(int(np.float64(stability[i]) * bins), 0), bins - 1)] += 1
