"""labelgen: GESS pseudo-labels from MegaDepth, MoGe-2 and ODISE-style inputs, sharded HDF5, and a trainer."""
import importlib

from ._version import __version__
from .errors import ConfigError, InputError, LabelgenError, SchemaError, ShapeError
from .spec import LabelSpec

# imported on first use: the label ops pull in numba (and torch for tensors), which the CLI and the run's
# scheduling process do not need (PEP 562)
_LAZY = {"LABEL_KEYS": ".labels", "compute_labels": ".labels", "compute_labels_batch": ".labels",
         "open_dataset": ".shards.reader", "read_sample": ".shards.reader"}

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


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'labelgen' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
