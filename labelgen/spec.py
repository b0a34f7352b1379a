"""LabelSpec: every constant and option of the label spec (docs/labels.md), defaults = version 2.

Each constant has a checked domain (finite, sign, order, range): a value outside it is a ConfigError naming
the key `spec.<name>`, so a bad `--set` never reaches a label.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Literal, get_args, get_type_hints

from .errors import ConfigError

SPEC_VERSION = 2
CLASS_NAMES = ("volatile", "stable", "dynamic", "short_term")
IGNORE_CLASS = 255
# class index -> report key; 255 is the ignore label
CLASS_KEYS = {**dict(enumerate(CLASS_NAMES)), IGNORE_CLASS: "ignore"}
DEFAULT_CLASS_WEIGHTS = (0.1, 1.0, 0.1, 0.5)

Normalize = Literal["minmax", "log", "none"]
Holes = Literal["ignore", "unstable"]
Unknown = Literal["ignore", "volatile", "stable", "dynamic", "short_term"]


@dataclass(frozen=True)
class LabelSpec:
    """Constants of the label spec. Frozen so a spec travels safely into workers and shards."""

    # section 3: depth stability
    eps: float = 0.2
    gamma: float = 3.0
    alpha_d: float = 2.0
    alpha_l: float = 1.0
    normalize: Normalize = "minmax"
    holes: Holes = "ignore"
    percentile_low: float = 1.0
    percentile_high: float = 99.0
    flat_rel_tol: float = 1e-6         # p99 - p1 <= tol * p99 -> d_n = 0
    gauss_sigma: float = 1.0
    gauss_radius: int = 3
    min_support: float = 1e-3          # G * M below this -> D invalid
    # section 5: semantic weights per class 0..3 (volatile, stable, dynamic, short_term)
    class_weights: tuple[float, float, float, float] = DEFAULT_CLASS_WEIGHTS
    unknown: Unknown = "ignore"        # class for names found in no table
    version: int = field(default=SPEC_VERSION)

    def __post_init__(self):
        hints = get_type_hints(LabelSpec)
        for f in fields(self):
            allowed = get_args(hints[f.name]) if getattr(hints[f.name], "__origin__", None) is Literal else ()
            if allowed and getattr(self, f.name) not in allowed:
                raise ConfigError(f"spec.{f.name}={getattr(self, f.name)!r} is not one of {list(allowed)}",
                                  kind="bad_spec_value")
        if len(self.class_weights) != 4:
            raise ConfigError(f"spec.class_weights needs 4 values (one per class), got {self.class_weights!r}",
                              kind="bad_spec_value")
        object.__setattr__(self, "class_weights", tuple(float(w) for w in self.class_weights))
        for key, ok, domain in _domains(self):
            if not ok:
                raise ConfigError(f"spec.{key}={getattr(self, key)!r} is outside its domain: {domain}",
                                  kind="bad_spec_value", hint="see docs/labels.md for each constant's meaning")
        if self.version != SPEC_VERSION:
            raise ConfigError(f"spec.version={self.version}: this labelgen implements label spec version "
                              f"{SPEC_VERSION}", kind="bad_spec_value")

    @property
    def unknown_class(self) -> int:
        """Class id given to names found in no taxonomy table."""
        return IGNORE_CLASS if self.unknown == "ignore" else CLASS_NAMES.index(self.unknown)


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def _domains(spec: LabelSpec):
    """(key, holds, domain in words) for every numeric constant; checked in this order."""
    s = spec
    return (
        ("eps", _finite(s.eps) and 0.0 <= s.eps < 1.0, "finite, 0 <= eps < 1"),
        ("gamma", _finite(s.gamma) and s.gamma > 0, "finite, > 0"),
        ("alpha_d", _finite(s.alpha_d) and s.alpha_d >= 0, "finite, >= 0"),
        ("alpha_l", _finite(s.alpha_l) and s.alpha_l >= 0, "finite, >= 0"),
        ("percentile_low", _finite(s.percentile_low) and 0 <= s.percentile_low < 100, "finite, in [0, 100)"),
        ("percentile_high", _finite(s.percentile_high) and s.percentile_low < s.percentile_high <= 100,
         "finite, percentile_low < percentile_high <= 100"),
        ("flat_rel_tol", _finite(s.flat_rel_tol) and 0 <= s.flat_rel_tol < 1, "finite, in [0, 1)"),
        ("gauss_sigma", _finite(s.gauss_sigma) and s.gauss_sigma > 0, "finite, > 0"),
        ("gauss_radius", isinstance(s.gauss_radius, int) and 1 <= s.gauss_radius <= 64, "an integer in [1, 64]"),
        ("min_support", _finite(s.min_support) and 0 < s.min_support <= 1, "finite, in (0, 1]"),
        ("class_weights", _finite(*s.class_weights) and all(0 <= w <= 1 for w in s.class_weights),
         "4 finite weights in [0, 1]"),
    )

