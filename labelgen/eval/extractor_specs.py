"""What --extractor accepts, in words (its own module: the command line builds its help without importing the
extractors, which load torch)."""

SPEC_HELP = "sift, orb, a GESS checkpoint PATH.pt, or features:FILE.h5 (export-features output)"
