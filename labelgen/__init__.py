"""labelgen: GESS pseudo-labels from MegaDepth, MoGe-2 and ODISE-style inputs, sharded HDF5, and a trainer."""
from ._version import __version__
from .errors import ConfigError, InputError, LabelgenError, SchemaError, ShapeError
from .ops.labels import LABEL_KEYS, compute_labels, compute_labels_batch
from .shards.reader import open_dataset, read_sample
from .spec import LabelSpec

__all__ = [
           "LABEL_KEYS",
           "ConfigError",
           "InputError",
           "LabelSpec",
           "LabelgenError",
           "SchemaError",
           "ShapeError",
           "__version__",
           "compute_labels",
           "compute_labels_batch",
           "open_dataset",
           "read_sample",
]
