"""What --extractor accepts, in words, and ExtractorSpec: one --extractor value with the settings every
protocol's extractors obey (its own module: the command line builds its help without importing the extractors,
which load torch)."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError

SPEC_HELP = ("sift, orb, a GESS checkpoint PATH.pt, features:FILE.h5 (export-features output, labelgen's or "
             "hloc's layout, detected) or hloc:FILE.h5 (hloc's layout, said outright)")
DEFAULT_MAX_KEYPOINTS = 2048
FILE_PREFIXES = ("features:", "hloc:")


@dataclass(frozen=True)
class ExtractorSpec:
    """An extractor by its --extractor text and the settings it runs with. max_keypoints caps every kind, the
    precomputed ones included (the best by score are kept), so a protocol that builds its extractors from specs
    (e.g. Aachen's 10,000) gets the cap without plumbing of its own; long_side is the protocol's resize."""

    text: str
    max_keypoints: int = DEFAULT_MAX_KEYPOINTS
    long_side: int | None = None
    nms: int = 4
    device: str = "auto"
    batch_size: int = 8

    def __post_init__(self):
        if self.max_keypoints < 1 or self.batch_size < 1 or self.nms < 0:
            raise ConfigError(f"extractor {self.text!r}: --max-keypoints and --batch-size must be >= 1, --nms >= 0 "
                              f"(got {self.max_keypoints}, {self.batch_size}, {self.nms})")
        self.kind  # noqa: B018 - an unknown extractor fails when named, before any is built (loads a checkpoint)

    @property
    def kind(self) -> str:
        """sift | orb | gess | features | hloc; ConfigError for a text no extractor answers to."""
        if self.text in ("sift", "orb"):
            return self.text
        for prefix in FILE_PREFIXES:
            if self.text.startswith(prefix):
                return prefix[:-1]
        if self.text.endswith((".pt", ".pth")):
            return "gess"
        raise ConfigError(f"unknown extractor {self.text!r}", hint=f"use {SPEC_HELP}")

    @property
    def file(self) -> str:
        """The path part of features:FILE / hloc:FILE, or the checkpoint path."""
        for prefix in FILE_PREFIXES:
            if self.text.startswith(prefix):
                return self.text.removeprefix(prefix)
        return self.text
