"""Marks for tests of optional parts: they skip, naming the extra to install, where its package is missing,
except where every extra must be installed (LABELGEN_REQUIRE_SERVICES=1, set by .ci/run): there they run."""
import os
from importlib.util import find_spec

import pytest

from .services import REQUIRE_ENV


def needs(module: str, extra: str):
    """skipif the module is not importable, with the pip line that brings it."""
    missing = find_spec(module) is None and os.environ.get(REQUIRE_ENV) != "1"
    return pytest.mark.skipif(missing, reason=f"needs {module}: pip install -e '.[{extra}]'")


POSELIB = needs("poselib", "eval")
