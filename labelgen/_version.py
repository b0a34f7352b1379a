"""The package version (one place; shards and the index record it)."""
__version__ = "0.1.0"
