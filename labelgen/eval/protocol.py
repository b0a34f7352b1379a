"""What every evaluation protocol shares, in the manner of glue-factory's EvalPipeline: load the task, describe
its images through the feature cache, evaluate each extractor, then write results.json, the table and the
figures, all under the output folder's lock. A protocol is a subclass plus its entry in cli.PROTOCOLS. A pair
protocol (pose.py, homography.py) says how its pairs load, what one pair's row holds, how rows sum up and what
it draws; a multi-image protocol (reconstruction.py, localization.py) overrides load, images and
evaluate_extractor instead, since its result is not a sum over independent pairs."""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import ClassVar

from ..errors import ConfigError, InputError
from ..progress import progress_bar
from .estimators import ESTIMATORS, check_estimator
from .extractor_specs import DEFAULT_MAX_KEYPOINTS
from .matching import Matcher
from .results import combined, format_table, write_json

CACHE_DIR = "cache"
FEATURES_DIR = "features"  # --export-features: OUT/features/<extractor>-<settings hash>.h5 and -matches.h5
RESULTS_FILE = "results.json"


class Protocol:
    """One protocol's settings and parts. Subclasses set the class attributes; a pair protocol implements the
    methods that raise NotImplementedError (its pairs carry `items`, the two ImageItems, and `failure`, None or
    a record), a multi-image one add_arguments, from_args, settings, table, write_outputs and overrides load,
    images and evaluate_extractor."""

    name = ""             # labelgen eval NAME
    summary = ""          # its one-line help
    description = ""      # its --help text
    columns: tuple = ()   # (key, title) of the printed table
    default_px: ClassVar[dict[str, float]] = {}  # estimator -> default RANSAC threshold, px
    estimators: tuple = ESTIMATORS  # --estimator choices, the first the default
    unit = "pair"  # what one row of evaluate_extractor is, for messages
    resize: int | None = None  # long side the images are scaled down to (None: as stored)
    default_max_keypoints = DEFAULT_MAX_KEYPOINTS  # --max-keypoints when not given (Aachen's protocol: 10,000)

    def __init__(self, *, estimator: str = "opencv", matcher: str = "mnn", ransac_px: float | None = None,
                 progress: bool = True):
        if estimator not in self.estimators:
            raise ConfigError(f"unknown estimator {estimator!r}", hint=f"use one of {', '.join(self.estimators)}")
        self.estimator = check_estimator(estimator) if estimator in ESTIMATORS else estimator
        self.matcher = Matcher(matcher)
        self.ransac_px = self.default_px[estimator] if ransac_px is None else float(ransac_px)
        if not (math.isfinite(self.ransac_px) and self.ransac_px > 0):
            raise ConfigError(f"--ransac-px {ransac_px}: the RANSAC threshold must be a finite positive number")
        self.progress = progress
        self.command = f"labelgen eval {self.name}"   # who reports the failed pairs (labelgen train validates too)

    @staticmethod
    def add_arguments(parser) -> None:
        """The protocol's own command-line options."""
        raise NotImplementedError

    @classmethod
    def from_args(cls, args) -> Protocol:
        raise NotImplementedError

    def load_pairs(self) -> list:
        raise NotImplementedError

    def load(self):
        """The task every extractor is evaluated on (a pair protocol: its pairs), read before any extraction."""
        return self.load_pairs()

    def images(self, task) -> list:
        """The ImageItems of `task` to describe (a pair protocol: both images of every pair without failure)."""
        return [item for pair in task if pair.failure is None for item in pair.items]

    def matched_pairs(self, task) -> list[tuple]:
        """The (ImageItem, ImageItem) pairs of `task` whose matches --export-features writes (a pair protocol:
        every pair without failure)."""
        return [tuple(pair.items) for pair in task if pair.failure is None]

    def evaluate_extractor(self, task, source, out: Path) -> tuple[dict, list[dict]]:
        """One extractor's results (without config) and the rows whose `failure` records decide the exit code
        (a pair protocol: one per pair); `out` is where a protocol writes what it builds per extractor."""
        rows = self.rows(task, source)
        return self.summarise(task, rows), rows

    def evaluate_pair(self, pair, features0: dict, features1: dict, matches) -> dict:
        """One pair's row from the two images' features and their matches (K,2); failure None."""
        raise NotImplementedError

    def failed_row(self, pair, failure: dict) -> dict:
        """The row of a pair that could not be evaluated (worst scores), with its failure record."""
        raise NotImplementedError

    def summarise(self, pairs: list, rows: list[dict]) -> dict:
        """One extractor's results (without config) from every pair's row."""
        raise NotImplementedError

    def settings(self) -> dict:
        """The protocol's entries of results.json's config ("protocol" first)."""
        raise NotImplementedError

    def table(self, results: dict[str, dict]) -> list[dict]:
        """Printed table rows (keys of `columns`) of every extractor's results."""
        raise NotImplementedError

    def write_outputs(self, out: Path, results: dict[str, dict]) -> list[Path]:
        """Figures and files besides results.json; returns their paths."""
        raise NotImplementedError

    def row(self, pair, source) -> dict:
        if pair.failure is not None:
            return self.failed_row(pair, pair.failure)
        try:
            features0, features1 = (source.get(item) for item in pair.items)
        except InputError as err:
            return self.failed_row(pair, err.to_record())
        matches = self.matcher(features0["descriptors"], features1["descriptors"])
        return self.evaluate_pair(pair, features0, features1, matches)

    def rows(self, pairs: list, source) -> list[dict]:
        """Every pair's row (progress bar); how many failed goes to stderr."""
        name = source.extractor.name
        rows = [self.row(pair, source) for pair in progress_bar(pairs, desc=f"{self.name} {name}", unit="pair",
                                                                disable=not self.progress)]
        failures = [row for row in rows if row["failure"] is not None]
        if failures:
            first = failures[0]["failure"]
            print(f"{self.command}: {name}: {len(failures)} of {len(rows)} pairs failed, the first: "
                  f"[{first['kind']}] {first['message']}", file=sys.stderr)
        return rows

    def evaluate(self, pairs: list, source) -> dict:
        """One extractor's results over `pairs`, its features from `source` (a FeatureSource)."""
        return self.summarise(pairs, self.rows(pairs, source))

    def config(self, extractor, extra: dict) -> dict:
        from .. import __version__

        return {**self.settings(), "extractor": extractor.name,
                "features": extractor.fingerprint(), **extra, "matcher": self.matcher.name,
                "estimator": self.estimator, "ransac_px": self.ransac_px, "labelgen": __version__}

    def run(self, extractors: list, out: Path, extra_config: dict, *, export_layout: str | None = None) -> int:
        """Evaluate every extractor into `out` (holding its lock), print the table and what was written; 1
        when not a single row (pair, image, query) could be evaluated. export_layout (labelgen | hloc): also
        write each extractor's features of the task's images and the matches of its `matched_pairs` to
        OUT/features/ (feature_writer.export_evaluated)."""
        from ..errors import record_line
        from ..files.lock import exclusive
        from .feature_writer import export_evaluated
        from .features import FeatureSource

        with exclusive(out, command="labelgen eval"):
            task = self.load()
            items = self.images(task)
            results, evaluated, first_failure, exported = {}, False, None, []
            for extractor in extractors:
                source = FeatureSource(extractor, items, out / CACHE_DIR, progress=self.progress)
                summary, rows = self.evaluate_extractor(task, source, out)
                evaluated = evaluated or any(row["failure"] is None for row in rows)
                first_failure = first_failure or next((row["failure"] for row in rows if row["failure"]), None)
                results[extractor.name] = {**summary, "config": {
                    **self.config(extractor, extra_config), "images_extracted": source.extracted,
                    "cache_entries_damaged": source.damaged}}
                if export_layout is not None and source.cache is not None:
                    exported += export_evaluated(out / FEATURES_DIR / f"{source.cache.folder.name}.h5", source,
                                                 items, self.matched_pairs(task), export_layout, self.matcher)
            table = self.table(results)
            write_json(out / RESULTS_FILE, combined(results, table))
            written = [out / RESULTS_FILE, *self.write_outputs(out, results), *exported]
        print(format_table(table, self.columns))
        print("wrote " + ", ".join(str(path) for path in written))
        if not evaluated:
            why = f"the first failure: {record_line(first_failure)}" if first_failure else f"there were no {self.unit}s"
            print(f"labelgen eval: no {self.unit} could be evaluated; {why}; every failure is in {written[0]}",
                  file=sys.stderr)
        return 0 if evaluated else 1
